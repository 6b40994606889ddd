"""The rules between settings: what no one key's range can say, checked on the composed config after every key's
own (`run/settings.validate`)."""
from __future__ import annotations

from typing import Any, Callable

from drq_pref.foundations.errors import DrqPrefError
from drq_pref.run.methods import METHODS


def time_crop(cfg: Any) -> None:
    """A crop can reach no further than the window's margin, and leaves some of the segment."""
    rw, segment = cfg.reward, cfg.feedback.segment
    if not rw.time_crop <= rw.time_shift or rw.time_crop >= segment:
        raise DrqPrefError(f"need 0 <= reward.time_crop <= reward.time_shift and time_crop < segment, "
                           f"got crop {rw.time_crop}, shift {rw.time_shift}, segment {segment}")


def disagreement(cfg: Any) -> None:
    if cfg.sampler.name == "disagreement" and cfg.reward.ensemble_size < 2:
        raise DrqPrefError(f"sampler.name=disagreement needs reward.ensemble_size >= 2 (members to disagree), got "
                           f"{cfg.reward.ensemble_size}")


def parts_fit(cfg: Any) -> None:
    """The parts a learned-reward run builds at its seams, built here once from their sections and checked
    against their Protocols, so that your own part that does not fit stops the run before anything is written.
    `cer.rule` matters only with `cer.enabled` (a null cer.delta is still null here)."""
    from drq_pref.preference.parts import load_part, release

    def checked(seam: str, name: str, settings: Any) -> None:  # built to be checked: let go of what it holds
        release(load_part(seam, name, settings, cfg.seed))

    if cfg.cer.enabled:
        checked("rule", cfg.cer.rule, cfg.cer)
    if not cfg.reward.learned:
        return
    checked("sampler", cfg.sampler.name, cfg.sampler)
    checked("learner", cfg.reward.learner, cfg.reward)
    if cfg.teacher.name != "human":
        checked("teacher", cfg.teacher.name, cfg.teacher)


def reward_reuse(cfg: Any) -> None:
    rw = cfg.reward
    if rw.init_mode == "frozen" and not rw.init_from:
        raise DrqPrefError("reward.init_mode=frozen keeps another run's reward model: set reward.init_from=RUN_DIR")
    if rw.init_mode == "frozen" and rw.pretrain_from:
        raise DrqPrefError("reward.init_mode=frozen keeps reward.init_from's model as it is, and reward.pretrain_from "
                           "would train it: drop one of the two")
    given = [k for k in ("init_from", "pretrain_from") if rw.get(k)]
    if given and not rw.learned:
        learning = ", ".join(m for m in METHODS if m != "drqv2")
        raise DrqPrefError(f"reward.{given[0]} gives a reward model to a method that learns none "
                           f"(method={cfg.method.name}): choose one of {learning}")


def unsupervised(cfg: Any) -> None:
    """Pre-training comes before the first feedback session: a run on the environment's reward has none."""
    if cfg.num_unsup_frames and not cfg.reward.learned:
        learning = ", ".join(m for m in METHODS if m != "drqv2")
        raise DrqPrefError(f"num_unsup_frames={cfg.num_unsup_frames} pre-trains before the first feedback session, "
                           f"and method={cfg.method.name} has none: choose one of {learning}, or "
                           f"num_unsup_frames=0")


RULES: tuple[Callable[[Any], None], ...] = (reward_reuse, unsupervised, time_crop, disagreement, parts_fit)
