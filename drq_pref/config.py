"""Checks on a resolved run config, so that mistakes stop the run before anything is written."""
from __future__ import annotations

from typing import Any

from omegaconf import OmegaConf

from drq_pref.agent import PRECISIONS, resolve_device
from drq_pref.cer import CER, check_rho
from drq_pref.envs import resolve_task
from drq_pref.envs.rendering import check_render_quality
from drq_pref.errors import DrqPrefError, is_number, require_int
from drq_pref.feedback import check_feedback_config
from drq_pref.guards import check_guard_config
from drq_pref.networks import parse_schedule
from drq_pref.replay_mixing import UNTIL as MIXING_UNTIL

POSITIVE_INTS = ("num_train_frames", "action_repeat", "frame_stack", "image_size", "batch_size", "nstep",
                 "replay_buffer_size", "eval_every_frames", "checkpoint_every_frames", "update_every_steps",
                 "feature_dim", "hidden_dim")
NON_NEGATIVE_INTS = ("num_seed_frames", "num_eval_episodes", "num_expl_steps")
SWITCHES = ("channels_last", "compile", "deterministic", "tune_malloc", "resume", "use_tb", "save_video",
            "progress_bar", "reward.learned", "cer.enabled", "reward.semi_supervised.enabled",
            "teacher.human.serve", "feedback.first_session.reset_critic")


def validate(cfg: Any) -> None:
    for key in POSITIVE_INTS:
        require_int(key, cfg[key])
    for key in NON_NEGATIVE_INTS:
        require_int(key, cfg[key], minimum=0)
    for key in SWITCHES:  # a string such as 'maybe' would otherwise read as true
        value = OmegaConf.select(cfg, key)
        if not isinstance(value, bool):
            raise DrqPrefError(f"{key} must be true or false, got {value!r}")
    if cfg.image_size < 16:
        raise DrqPrefError(f"image_size must be at least 16 for the conv encoder, got {cfg.image_size}")
    if cfg.precision not in PRECISIONS:
        raise DrqPrefError(f"unknown precision {cfg.precision!r}: choose one of {', '.join(PRECISIONS)}")
    for key in ("lr", "critic_target_tau", "stddev_clip", "discount"):
        if not isinstance(cfg[key], (int, float)) or cfg[key] <= 0:
            raise DrqPrefError(f"{key} must be a positive number, got {cfg[key]!r}")
    if not 0 < cfg.discount <= 1:
        raise DrqPrefError(f"discount must lie in (0, 1], got {cfg.discount}")
    require_int("seed", cfg.seed, minimum=-(2**63))
    check_render_quality(cfg.render_quality)
    check_guard_config(cfg)
    parse_schedule(cfg.stddev_schedule)
    resolve_task(cfg.task_name)
    resolve_device(cfg.device)
    check_feedback_config(cfg)  # for drqv2 too: a misspelt sampler or teacher is an error, not silently unused
    if not 0.0 <= cfg.replay_mixing.recent_ratio <= 1.0:
        raise DrqPrefError(f"replay_mixing.recent_ratio must be in [0, 1], got {cfg.replay_mixing.recent_ratio}")
    if cfg.replay_mixing.until not in MIXING_UNTIL:
        raise DrqPrefError(f"unknown replay_mixing.until {cfg.replay_mixing.until!r}: choose one of "
                           f"{', '.join(MIXING_UNTIL)}")
    check_rho(cfg.cer.rho)
    delta = cfg.cer.delta
    if delta is not None and not (is_number(delta) and delta > 0):
        raise DrqPrefError(f"cer.delta must be a positive number (or null for delta_numerator / |A|), got {delta!r}")
    if cfg.cer.enabled:
        if cfg.cer.scope not in CER.SCOPES:
            raise DrqPrefError(f"unknown cer.scope {cfg.cer.scope!r}: choose one of {', '.join(CER.SCOPES)}")
        if cfg.cer.order not in CER.ORDERS:
            raise DrqPrefError(f"unknown cer.order {cfg.cer.order!r}: choose one of {', '.join(CER.ORDERS)}")
