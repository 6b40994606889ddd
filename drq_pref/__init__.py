"""drq_pref: preference-based RL from pixels (DrQ-v2 backbone, PEBBLE, SURF, QPA, PoLiCER)."""
from drq_pref.envs import rendering as _rendering  # noqa: F401  (MUJOCO_GL=egl before mujoco loads)
from drq_pref.agent import DrQV2Agent
from drq_pref.envs import TimeStep, make_env
from drq_pref.errors import DrqPrefError
from drq_pref.replay import ReplayBuffer

__version__ = "0.1.0"
__all__ = ["make_env", "TimeStep", "ReplayBuffer", "DrQV2Agent", "DrqPrefError", "__version__"]
