"""The DrQ-v2 agent's and the replay buffer's settings (paper Table 8; the defaults are DrQ-v2's own for DMC,
which a task file changes)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.machine import PRECISIONS
from drq_pref.foundations.settings import NON_NEGATIVE_INT, POSITIVE, POSITIVE_INT, SWITCH, Check, FRACTION, \
    interval, one_of, setting

STORAGE = ("auto", "host", "device")  # where the replay's batch columns live
UNTIL = ("feedback_end", "run_end")  # when a learned-reward run's replay mixing stops
UP_TO_ONE = interval(0, 1, "(]")  # a discount or a soft-update rate: past 1 the critic's target grows unbounded


def _stddev_schedule(key: str, value: Any) -> None:
    """The actor's exploration std, where it starts and where it ends: positive and finite (0 gives the policy an
    entropy of -inf, NaN makes every action NaN), over a duration the schedule can divide by."""
    from drq_pref.rl.networks import schedule_value

    stds = [schedule_value(value, step) for step in (0, 2**62)]  # a bad format or duration raises its own line
    if not all(0 < std < math.inf for std in stds):
        raise DrqPrefError(f"stddev_schedule must be a positive number or linear(init,final,duration) with positive "
                           f"stds and duration, got {value!r}")


STDDEV_SCHEDULE = Check(_stddev_schedule, "linear(1.0,0.0,100)", "a positive std or linear(init,final,duration)")


@dataclass
class AgentSettings:
    batch_size: int = setting(256, "transitions an agent update trains on", POSITIVE_INT)
    nstep: int = setting(3, "n of the n-step return", POSITIVE_INT)
    discount: float = setting(0.99, "gamma: the discount of future rewards", UP_TO_ONE)
    lr: float = setting(1e-4, "Adam's learning rate for encoder, actor and critic", POSITIVE)
    feature_dim: int = setting(50, "width of the trunk, the layer between the encoder and the actor's and critic's MLPs", POSITIVE_INT)
    hidden_dim: int = setting(1024, "width of the actor's and critic's MLPs", POSITIVE_INT)
    num_filters: int = setting(32, "the conv encoder's channels (DrQ-v2's 32; fewer is not the paper's network, "
                               "for quick runs)", POSITIVE_INT)
    critic_target_tau: float = setting(0.01, "soft-update rate of the target critic", UP_TO_ONE)
    num_expl_steps: int = setting(2000, "agent steps of uniform random actions at the start", NON_NEGATIVE_INT)
    update_every_steps: int = setting(2, "agent steps between updates", POSITIVE_INT)
    stddev_schedule: str = setting("linear(1.0,0.1,500000)", "the actor's exploration noise (its std) by frame",
                                   STDDEV_SCHEDULE)
    stddev_clip: float = setting(0.3, "clip of the target policy's noise", POSITIVE)
    precision: str = setting("auto", "auto = fp32 everywhere, as the official code (no autocast) | fp32 | bf16 "
                             "(opt-in speed: autocast; slow where emulated)", one_of(*PRECISIONS))
    channels_last: bool = setting(True, "NHWC convolutions (faster on GPUs and oneDNN)", SWITCH)
    compile: bool = setting(False, "torch.compile the encoder, actor and critics (the first updates take a minute)",
                            SWITCH)


@dataclass
class ReplaySettings:
    replay_buffer_size: int = setting(1_000_000, "transitions the replay buffer holds", POSITIVE_INT)
    replay_device: str = setting("auto", "auto: mirror the columns a batch reads on a GPU when they fit in half its "
                                 "free memory | host | device", one_of(*STORAGE))


@dataclass
class ReplayMixingSettings:
    """QPA's hybrid experience replay."""

    recent_ratio: float = setting(0.0, "QPA's omega: each sample comes from the most recent episodes with this "
                                  "probability", FRACTION)
    recent_episodes: int = setting(10, "how many episodes count as recent", POSITIVE_INT)
    until: str = setting("feedback_end", "feedback_end: uniform replay once the last session has passed (official "
                         "QPA) | run_end", one_of(*UNTIL))


@dataclass
class UnsupervisedSettings:
    """PEBBLE's unsupervised pre-training (`rl/unsupervised.py`), which `num_unsup_frames` > 0 turns on."""

    top_k: int = setting(5, "k: the intrinsic reward is the distance to the k-th nearest recorded frame (the "
                         "official topK)", POSITIVE_INT)
    normalize: bool = setting(True, "divide the intrinsic reward by its running std (the official "
                              "normalize_state_entropy)", SWITCH)
    feature_dim: int = setting(50, "width of the frozen random encoder's features the distances are taken in",
                               POSITIVE_INT)
