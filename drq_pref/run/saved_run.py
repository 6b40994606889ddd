"""A run read back from its directory: its recorded settings and its newest checkpoint, and from them the
environment, the agent and the reward ensemble, built as the trainer built them. What `drq-pref-eval` plays and
what `drq_pref.load(run_dir)` hands to a notebook.

The run may be a stranger's: a task its run_info.json names that would import a module (`module:callable`,
`gym:module:ID`) is built only when the caller names the same task (`task=`) or trusts the run's code outright
(`trust_code=True`, which says what it imports). Nothing else the settings name (its parts) is imported here."""
from __future__ import annotations

from functools import cached_property
from pathlib import Path
from typing import Any, Callable

from drq_pref.envs.trust import check_named_task
from drq_pref.foundations.errors import DrqPrefError
from drq_pref.run.build import build_agent, build_env
from drq_pref.run.saved_state import SavedState

ALLOW = ("name the task yourself (drq-pref-eval RUN_DIR --task <task>, drq_pref.load(run_dir, task=<task>)) or "
         "pass --trust-code (trust_code=True)")


class SavedRun(SavedState):
    """A run read back and built: `run_dir` (its run_info.json and newest checkpoint, or `checkpoint_path`), on
    `device` (None: the run's own setting). `task` names the run's task yourself and `trust_code` trusts what it
    imports (see the module's docstring). `.env()`, `.agent`, `.reward_ensemble` build as the trainer did.
    Raises DrqPrefError for a directory that is not a readable run, a task that is not the run's, a task that
    would import code neither named nor trusted, or a checkpoint that does not fit its settings."""

    def __init__(self, run_dir: str | Path, checkpoint_path: str | Path | None = None, device: str | None = None,
                 task: str | None = None, trust_code: bool = False):
        super().__init__(run_dir, checkpoint_path)
        from drq_pref.rl.agent import resolve_device

        if task is not None and task != self.config.task_name:
            raise DrqPrefError(f"{self.run_dir} trains task {self.config.task_name!r}, not {task!r}")
        check_named_task(self.config.task_name, f"{self.run_dir / 'run_info.json'}", ALLOW, task, trust_code,
                         self.config.env_kwargs)
        self.config.compile = False  # playing a policy back needs no compilation, whatever the run chose
        self.device = resolve_device(device or self.config.device)
        if self.config.num_threads:
            import os

            import torch

            torch.set_num_threads(max(1, min(int(self.config.num_threads), os.cpu_count() or 1)))

    def env(self, seed: int | None = None) -> Any:
        """The run's environment (its task, image size, action repeat), seeded as the run was unless `seed`."""
        cfg = self.config.copy()
        if seed is not None:
            cfg.seed = seed
        return build_env(cfg)

    @cached_property
    def _spec_env(self) -> Any:
        """An environment of the run's, kept for the shapes the networks are built from."""
        return self.env()

    @cached_property
    def agent(self) -> Any:
        """The DrQ-v2 agent with the checkpoint's weights: `agent.act(obs, step, eval_mode=True)`."""
        build = lambda device: build_agent(self.config, self._spec_env, device)  # noqa: E731
        self._fits(build, self.state.get("agent"), "the agent")
        agent = build(self.device)
        self._load(agent, self.state["agent"], "the agent")
        return agent

    @cached_property
    def reward_ensemble(self) -> Any:
        """The learned reward ensemble (`predict(obs, action)`), or None for a run on the environment's reward."""
        if not self.config.reward.learned:
            return None
        from drq_pref.preference.reward import RewardEnsemble

        env, rw = self._spec_env, self.config.reward
        build = lambda device: RewardEnsemble.from_settings(  # noqa: E731
            rw, env.observation_spec().shape, env.action_spec().shape[0], device, self.config.precision,
            self.config.channels_last)
        self._fits(build, self.feedback_state.get("ensemble"), "the reward ensemble")
        ensemble = build(self.device)
        self._load(ensemble, self.feedback_state["ensemble"], "the reward ensemble")
        return ensemble

    def _fits(self, build: Callable[[Any], Any], state: Any, what: str) -> None:
        """The part the settings describe, built on torch's meta device (no memory behind it) and held against
        the checkpoint's tensors, whose sizes were checked against the file: settings that would build a network
        other than the one saved, a larger one above all, are one line before anything is allocated."""
        import torch

        with torch.device("meta"):
            wanted = tensor_shapes(build(torch.device("meta")).state_dict())
        saved = tensor_shapes(state)
        differ = next((k for k in wanted if saved.get(k) != wanted[k]), None)
        if differ is not None:
            raise DrqPrefError(f"checkpoint {self.checkpoint} does not fit {self.run_dir}'s settings: {what}'s "
                               f"{differ} is {list(saved[differ]) if differ in saved else 'missing'} there, the "
                               f"settings make it {list(wanted[differ])}")

    def _load(self, part: Any, state: Any, what: str) -> None:
        """The checkpoint's state into `part`, whose own `load_state_dict` checks every tensor's dtype, shape and
        values first (`foundations/weights.check_weights`)."""
        try:
            part.load_state_dict(state)
        except DrqPrefError as exc:
            raise DrqPrefError(f"checkpoint {self.checkpoint}: {exc}") from None
        except (KeyError, TypeError, RuntimeError, ValueError) as exc:
            raise DrqPrefError(f"checkpoint {self.checkpoint} does not fit {self.run_dir}'s settings: {what} "
                               f"({type(exc).__name__}: {str(exc).splitlines()[0][:200]})") from None


def flat_tensors(state: Any, at: str = "") -> dict[str, Any]:
    """Every tensor in a nested state dict by its dotted key."""
    import torch

    if isinstance(state, torch.Tensor):
        return {at: state}
    if not isinstance(state, dict):
        return {}
    out: dict[str, Any] = {}
    for key, value in state.items():
        out.update(flat_tensors(value, f"{at}.{key}" if at else str(key)))
    return out


def tensor_shapes(state: Any) -> dict[str, tuple[int, ...]]:
    return {key: tuple(value.shape) for key, value in flat_tensors(state).items()}
