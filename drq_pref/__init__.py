"""drq_pref: preference-based RL from pixels (DrQ-v2 backbone, PEBBLE, SURF, QPA, PoLiCER)."""
from drq_pref.envs import rendering as _rendering  # noqa: F401  (MUJOCO_GL=egl before mujoco loads)
from drq_pref.agent import DrQV2Agent
from drq_pref.cer import cer_threshold, selective_reset
from drq_pref.envs import TimeStep, make_env
from drq_pref.errors import DrqPrefError
from drq_pref.pls import pls_probabilities
from drq_pref.replay import ReplayBuffer
from drq_pref.teachers import ScriptedTeacher

__version__ = "0.1.0"
__all__ = ["make_env", "TimeStep", "ReplayBuffer", "DrQV2Agent", "DrqPrefError", "ScriptedTeacher",
           "pls_probabilities", "cer_threshold", "selective_reset", "__version__"]
