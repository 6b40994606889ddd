"""drq_pref from Python (a notebook, a script of your own): the config `drq-pref-train` would compose from the same
words, checked the same way, trained in this process.

    import drq_pref
    result = drq_pref.train(task="cartpole_balance", method="pebble", num_train_frames=20000,
                            feedback={"max_feedback": 50}, run_dir="runs/notebook")
    run = drq_pref.load(result.run_dir)
    action = run.act(observation)                      # the policy, deterministic as in an evaluation
    rewards = run.predict_reward(observations, actions)  # the learned reward (None for drqv2)

Keyword arguments are the command line's keys; a nested dict stands for dotted keys (`feedback={"segment": 10}` is
`feedback.segment=10`), except `env_kwargs`, which is one mapping handed to your environment.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from drq_pref.foundations.errors import DrqPrefError


class TrainResult(NamedTuple):
    run_dir: Path
    final: dict[str, Any]  # the final evaluation: frame, episode_return, success (None where the task has none)


def hydra_value(value: Any) -> str:
    """A Python value as Hydra's override grammar writes it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return "'" + value.replace("\\", "\\\\").replace("'", "\\'") + "'"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(hydra_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ",".join(f"{k}:{hydra_value(v)}" for k, v in value.items()) + "}"
    raise DrqPrefError(f"cannot pass a {type(value).__name__} as a setting ({value!r})")


def overrides(task: str | None, method: str | None, settings: dict[str, Any], prefix: str = "") -> list[str]:
    """The command line these arguments stand for (before `drq-pref-train`'s rewrites)."""
    for name, value in (("task", task), ("method", method)):
        if value is not None and not isinstance(value, str):
            raise DrqPrefError(f"{name} must be a name, e.g. {name}='{'walker_walk' if name == 'task' else 'policer'}'"
                               f", got the {type(value).__name__} {value!r:.80}")
    out = [f"task={task}"] if task is not None else []
    out += [f"method={method}"] if method is not None else []
    for key, value in settings.items():
        if isinstance(value, dict) and key != "env_kwargs":
            out += overrides(None, None, value, f"{prefix}{key}.")
        else:
            out.append(f"{prefix}{key}={hydra_value(value)}")
    return out


def compose(task: str | None = None, method: str | None = None, **settings: Any) -> Any:
    """The run's config, as `drq-pref-train task=... method=... key=value ...` composes it, every key and the
    rules between them checked (`drq_pref/run/compose.py`).

    `task`: a task file's name, any DMC or Meta-World v3 name, `gym:ID` or `module.path:factory` (None: the
    default, walker_walk); `method`: drqv2, pebble, surf, qpa or policer (None: drqv2); `settings`: the command
    line's keys as keyword arguments, a nested dict standing for dotted keys. Returns the composed OmegaConf
    config. Raises DrqPrefError (one line) for an unknown key, method or task, or a value outside its range."""
    from drq_pref.run.compose import compose as compose_overrides

    return compose_overrides(overrides(task, method, settings))


def train(task: str = "walker_walk", method: str = "drqv2", **settings: Any) -> TrainResult:
    """One run, trained to its budget (or to a stop signal: then `resume=True` carries on).

    Arguments as `compose`'s. Returns a `TrainResult`: the run directory and the final evaluation (frame,
    episode_return, success). Raises DrqPrefError for settings `compose` refuses or a run directory that holds
    another run (without `resume=True`), and RunStopped when a signal stopped it (its checkpoint written)."""
    from drq_pref.run.trainer import Trainer

    cfg = compose(task, method, **settings)
    final = Trainer(cfg).train()
    return TrainResult(Path(cfg.run_dir), final)


class LoadedRun:
    """A run's policy and learned reward, from its newest checkpoint (`SavedRun` underneath, as `.saved`)."""

    def __init__(self, run_dir: str | Path, device: str | None = None, task: str | None = None,
                 trust_code: bool = False):
        from drq_pref.run.saved_run import SavedRun

        self.saved = SavedRun(run_dir, device=device, task=task, trust_code=trust_code)
        self.config = self.saved.config
        self.agent = self.saved.agent
        self.reward = self.saved.reward_ensemble

    def env(self, seed: int | None = None) -> Any:
        """A fresh environment of the run's task, as the agent sees it (frames stacked at the run's image size)."""
        return self.saved.env(seed)

    def act(self, observation: np.ndarray) -> np.ndarray:
        """The policy's mean action for one stacked observation (uint8, (3 * frame_stack, H, W))."""
        return self.agent.act(np.asarray(observation), self.saved.meta.get("step", 0), eval_mode=True)

    def predict_reward(self, observations: np.ndarray, actions: np.ndarray) -> np.ndarray | None:
        """The ensemble's mean reward per (observation, action) pair, on its tanh scale; None for a run that
        learned from the environment's reward."""
        return None if self.reward is None else self.reward.predict(np.asarray(observations), np.asarray(actions))


def load(run_dir: str | Path, device: str | None = None, task: str | None = None,
         trust_code: bool = False) -> LoadedRun:
    """The run in `run_dir` read back (its settings and newest checkpoint): `.act`, `.predict_reward`, `.env()`.

    A run may be someone else's, so a task its settings name that would import a module (`module.path:callable`,
    `gym:module:ID`) is refused (DrqPrefError) unless `task` names the same task or `trust_code` is true (which
    prints what it imports). Raises DrqPrefError for a directory that is not a readable run."""
    return LoadedRun(run_dir, device, task, trust_code)
