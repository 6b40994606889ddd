"""The training episode under way, as a run-state part: the train env's RNG as the episode began, and its running
stats. A checkpoint written mid-episode holds both, so a resume carries on with that very episode where it stood
(its stored actions replayed from the same start), not with a new one."""
from __future__ import annotations

import sys
from typing import Any

import numpy as np

from drq_pref.envs import TimeStep
from drq_pref.foundations.timing import PhaseTimer
from drq_pref.run.logs import EpisodeStats


class EpisodeUnderWay:
    def __init__(self, env: Any, replay: Any, timer: PhaseTimer):
        self.env, self.replay, self.timer = env, replay, timer
        self.start_rng: Any = None
        self.stats = EpisodeStats()
        self._held: dict[str, Any] | None = None  # what a checkpoint held, until the loop carries on with it

    def begin(self) -> TimeStep:
        with self.timer.phase("env"):
            self.start_rng = self.env.get_rng_state()
            time_step = self.env.reset()
            self.replay.add(time_step)
        self.stats = EpisodeStats()
        return time_step

    def carry_on_or_begin(self, frame: int) -> TimeStep:
        """After a resume or a rollback: the episode the checkpoint was written in, exactly where it stood."""
        held, self._held = self._held, None
        if held is None:
            return self.begin()
        replay = self.replay
        start, last = replay.episode_starts[-1], replay.total - 1
        why = None
        if not getattr(self.env, "exact_resume", True):
            why = "this environment cannot be put back where it stood (it keeps no simulator state)"
        elif start < replay.oldest:  # a buffer smaller than an episode: its actions are gone
            why = "it is no longer held in the replay buffer"
        if why is not None:  # the steps already stored stay, as an episode cut short (their rewards are predicted
            # with the next episode's, see Feedback.finish_episode)
            print(f"drq-pref-train: warning: the episode under way at frame {frame} is not carried on: {why}; "
                  f"a new one begins (this resume is not exact)", file=sys.stderr, flush=True)
            return self.begin()
        with self.timer.phase("env"):
            (actions,) = replay.window(start, last - start, "action")
            self.start_rng = held["start_rng"]
            time_step = self.env.replay_episode(self.start_rng, actions, replay.observations(np.array(last)))
        self.stats = EpisodeStats()
        self.stats.load_state_dict(held["stats"])
        return time_step

    def state_dict(self) -> dict[str, Any] | None:
        return {"start_rng": self.start_rng, "stats": self.stats.state_dict()} if self.replay.episode_open else None

    def load_state_dict(self, state: dict[str, Any] | None) -> None:
        self._held = state
