"""drq_pref: preference-based RL from pixels (DrQ-v2 backbone, PEBBLE, SURF, QPA, PoLiCER).

The public names load on first use, so that `import drq_pref.cli.train` is quick: the entry point listens for a
stop signal before torch and the simulators are even imported.
"""
from importlib import import_module
from typing import Any

from drq_pref.envs import rendering as _rendering  # noqa: F401  (MUJOCO_GL=egl before mujoco loads)

__version__ = "0.1.0"
_WHERE = {"train": "drq_pref.cli.api", "load": "drq_pref.cli.api", "compose": "drq_pref.cli.api", "make_env": "drq_pref.envs", "TimeStep": "drq_pref.envs", "ReplayBuffer": "drq_pref.rl.replay",
          "DrQV2Agent": "drq_pref.rl.agent", "DrqPrefError": "drq_pref.foundations.errors", "ScriptedTeacher": "drq_pref.preference.teachers",
          "pls_probabilities": "drq_pref.preference.pls", "cer_threshold": "drq_pref.preference.cer", "selective_reset": "drq_pref.preference.cer"}
__all__ = [*_WHERE, "__version__"]


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(import_module(_WHERE[name]), name)
    raise AttributeError(f"module 'drq_pref' has no attribute {name!r}")
