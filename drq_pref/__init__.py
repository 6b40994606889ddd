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


def _register_config_layer() -> None:
    """The settings schema Hydra validates against, and `${cer_delta:30,walker_walk}` = 30 / |A|, so that
    `--cfg job --resolve` shows the δ a run will use."""
    try:
        from omegaconf import OmegaConf
    except ImportError:  # the package without its config layer (e.g. a bare `pip install --no-deps`)
        return

    def cer_delta(numerator: float, task_name: str, env_kwargs: Any = None) -> float:
        from drq_pref.envs import action_dim

        kwargs = OmegaConf.to_container(env_kwargs) if env_kwargs is not None and not isinstance(env_kwargs, dict) \
            else env_kwargs
        return float(numerator) / (action_dim(str(task_name), kwargs) if kwargs else action_dim(str(task_name)))

    OmegaConf.register_new_resolver("cer_delta", cer_delta, replace=True)
    from drq_pref.run.settings import register

    register()


_register_config_layer()


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(import_module(_WHERE[name]), name)
    raise AttributeError(f"module 'drq_pref' has no attribute {name!r}")
