"""A run read back from its directory: its recorded settings and its newest checkpoint, and from them the
environment, the agent and the reward ensemble, built as the trainer built them. What `drq-pref-eval` plays and
what `drq_pref.load(run_dir)` hands to a notebook."""
from __future__ import annotations

from functools import cached_property
from pathlib import Path
from typing import Any

from drq_pref.foundations.errors import DrqPrefError
from drq_pref.run.build import build_agent, build_env
from drq_pref.run.saved_state import SavedState


class SavedRun(SavedState):
    def __init__(self, run_dir: str | Path, checkpoint_path: str | Path | None = None, device: str | None = None):
        super().__init__(run_dir, checkpoint_path)
        from drq_pref.rl.agent import resolve_device

        self.device = resolve_device(device or self.config.device)
        if self.config.num_threads:
            import torch

            torch.set_num_threads(int(self.config.num_threads))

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
        agent = build_agent(self.config, self._spec_env, self.device)
        self._load(agent, self.state["agent"], "the agent")
        return agent

    @cached_property
    def reward_ensemble(self) -> Any:
        """The learned reward ensemble (`predict(obs, action)`), or None for a run on the environment's reward."""
        if not self.config.reward.learned:
            return None
        from drq_pref.preference.reward import RewardEnsemble

        env, rw = self._spec_env, self.config.reward
        ensemble = RewardEnsemble.from_settings(rw, env.observation_spec().shape, env.action_spec().shape[0],
                                                self.device, self.config.precision, self.config.channels_last)
        self._load(ensemble, self.feedback_state["ensemble"], "the reward ensemble")
        return ensemble

    def _load(self, part: Any, state: Any, what: str) -> None:
        try:
            part.load_state_dict(state)
        except (KeyError, TypeError, RuntimeError, ValueError) as exc:
            raise DrqPrefError(f"checkpoint {self.checkpoint} does not fit {self.run_dir}'s settings: {what} "
                               f"({type(exc).__name__}: {str(exc).splitlines()[0][:200]})") from None

