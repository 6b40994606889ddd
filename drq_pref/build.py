"""Builds a run's reward source from its settings: the only place the trainer's parts and preference learning meet."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from drq_pref.replay import ReplayBuffer
from drq_pref.replay_mixing import HybridReplay
from drq_pref.reward_source import RewardSource
from drq_pref.timing import PhaseTimer


def check_reward_source(cfg: Any, episode_length: int) -> None:
    """What the settings alone cannot tell: checked before the run directory is touched."""
    if cfg.reward.learned:
        from drq_pref.preference_reward import check_segment_fits

        check_segment_fits(cfg, episode_length)


def build_reward_source(cfg: Any, replay: ReplayBuffer, agent: Any, timer: PhaseTimer, run_dir: Path) -> RewardSource:
    mixing = HybridReplay(cfg.replay_mixing.recent_ratio, cfg.replay_mixing.recent_episodes, cfg.replay_mixing.until)
    if not cfg.reward.learned:
        return RewardSource(replay, mixing)
    from drq_pref.preference_reward import PreferenceReward

    return PreferenceReward(cfg, replay, mixing, agent, timer, run_dir)
