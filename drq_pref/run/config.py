"""Range checks on the run's settings, all in one place (Hydra checks keys and types against drq_pref/run/settings.py).

`CHECKS` holds one check per key. Each runs twice: on a command-line override as typed, before Hydra composes
(so that a wrong value is this one line rather than Hydra's report, and `compile=1` is not read as true), and on
the composed config, where values from the task and method files and the rules between keys (`RULES`) are checked
too. Mistakes stop a run before anything is written.
"""
from __future__ import annotations

import math
from typing import Any, Callable

from omegaconf import DictConfig, ListConfig, OmegaConf

from drq_pref.foundations.errors import DrqPrefError, is_number, require_int

Check = Callable[[str, Any], None]


def positive_int(key: str, value: Any) -> None:
    require_int(key, value)


def non_negative_int(key: str, value: Any) -> None:
    require_int(key, value, minimum=0)


def switch(key: str, value: Any) -> None:
    if not isinstance(value, bool):  # a string such as 'maybe', or 1, would otherwise read as true
        raise DrqPrefError(f"{key} must be true or false, got {value!r}")


def positive_number(key: str, value: Any) -> None:
    """Finite too: a learning rate, bound or rate of NaN or inf passes every comparison with 0 and makes what it
    touches NaN."""
    if not is_number(value) or not 0 < value < math.inf:
        raise DrqPrefError(f"{key} must be a positive number, got {value!r}")


def finite_number(key: str, value: Any) -> None:
    """Any sign (a threshold on Q values: cer.beta0=-1000 resets at every session), but a number a comparison
    can use."""
    if not is_number(value) or not math.isfinite(value):
        raise DrqPrefError(f"{key} must be a finite number, got {value!r}")


def one_of(*names: str) -> Check:
    def check(key: str, value: Any) -> None:
        if value not in names:
            raise DrqPrefError(f"unknown {key} {value!r}: choose one of {', '.join(names)}")
    return check


def both(*checks: Check) -> Check:
    def check(key: str, value: Any) -> None:
        for part in checks:
            part(key, value)
    return check


def or_null(part: Check) -> Check:
    """null (the setting's automatic choice) or what `part` accepts."""
    def check(key: str, value: Any) -> None:
        if value is not None:
            part(key, value)
    return check


def value_check(function: Callable[[Any], Any]) -> Check:
    """A module's own check of a name (a task, a device, a sampler): it raises its own one line."""
    return lambda key, value: function(value)


IMAGE_MAX = 1024  # DrQ-v2's frames are 84 px; past this a frame stack of one step is tens of MB


def _image_size(key: str, value: Any) -> None:
    if not 16 <= value <= IMAGE_MAX:
        raise DrqPrefError(f"image_size must be 16 (for the conv encoder) to {IMAGE_MAX} pixels, got {value}")


def _up_to_one(key: str, value: Any) -> None:
    """A discount or a soft-update rate: past 1 the critic's target grows without bound."""
    if not 0 < value <= 1:
        raise DrqPrefError(f"{key} must lie in (0, 1], got {value}")


SEED_MAX = 2**31 - 1  # numpy's RandomState (dm_control's tasks) takes 0 .. 2**32 - 1; offsets are added to a seed


def _seed(key: str, value: Any) -> None:
    require_int("seed", value, minimum=0)
    if value > SEED_MAX:
        raise DrqPrefError(f"seed must be at most {SEED_MAX}, got {value}")


def _unit_interval(key: str, value: Any) -> None:
    if not is_number(value) or not 0.0 <= value <= 1.0:
        raise DrqPrefError(f"{key} must be in [0, 1], got {value}")


def _stop_accuracy(key: str, value: Any) -> None:
    if value is not None and not (is_number(value) and 0 < value <= 1):
        raise DrqPrefError(f"reward.stop_accuracy must be a number in (0, 1] or null, got {value!r}")


def _alpha(key: str, value: Any) -> None:
    if not is_number(value) or not 0 <= value < math.inf:
        raise DrqPrefError(f"sampler.alpha must be non-negative, got {value}")


def _pool_scale(key: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise DrqPrefError(f"sampler.pool_scale must be an integer >= 1 (candidates = pool_scale x queries), "
                           f"got {value!r}: a session cannot ask for more queries than it has candidates")


def _query_buffer(key: str, value: Any) -> None:
    if not is_number(value) or value < 1:
        raise DrqPrefError(f"sampler.query_buffer_episodes must be >= 1, got {value}")


def _cer_delta(key: str, value: Any) -> None:
    if value is not None and not (is_number(value) and 0 < value < math.inf):
        raise DrqPrefError(f"cer.delta must be a positive number (or null for delta_numerator / |A|), got {value!r}")


def _stddev_schedule(key: str, value: Any) -> None:
    """The actor's exploration std, where it starts and where it ends: positive and finite (0 gives the policy an
    entropy of -inf, NaN makes every action NaN), over a duration the schedule can divide by."""
    from drq_pref.rl.networks import schedule_value

    stds = [schedule_value(value, step) for step in (0, 2**62)]  # a bad format or duration raises its own line
    if not all(0 < std < math.inf for std in stds):
        raise DrqPrefError(f"stddev_schedule must be a positive number or linear(init,final,duration) with positive "
                           f"stds and duration, got {value!r}")


def _head_layers() -> int:
    """The Linear layers CER's selective reset can re-initialise: the fewer of a Q head's and a reward head's,
    counted on the networks themselves (a few tiny layers, built here)."""
    from torch import nn

    from drq_pref.preference.reward import RewardMember
    from drq_pref.rl.networks import mlp

    count = lambda module: sum(isinstance(m, nn.Linear) for m in module.modules())  # noqa: E731
    return min(count(mlp(1, 1, 1)), count(RewardMember((3, 16, 16), 1, 1, 1).head))


def _reset_layers(key: str, value: Any) -> None:
    require_int(key, value)
    most = _head_layers()
    if value > most:
        raise DrqPrefError(f"cer.reset_layers must be at most {most}: a Q head and a reward head have {most} Linear "
                           f"layers to reset, got {value}")


def _hours(key: str, value: Any) -> None:
    """paper_wallclock_hours: method -> hours, which drq-pref-wallclock divides by."""
    if not isinstance(value, (dict, DictConfig)):
        raise DrqPrefError(f"{key} must be a mapping of method to hours, e.g. {{drqv2:3.5}}, got {value!r}")
    for method, hours in value.items():
        positive_number(f"{key}.{method}", hours)


def part(kind: str) -> Check:
    """A built-in's name or your own part's `module.path:Name` at one of preference learning's seams (the module
    is imported here): an unknown name, a module that does not import, a missing name stop here, in one line."""
    def check(key: str, value: Any) -> None:
        from drq_pref.preference.parts import factory

        factory(kind, value)
    return check


def _teacher(key: str, value: Any) -> None:
    if value != "human":  # people: built by the run, not by the parts' loader
        part("teacher")(key, value)


def _port(key: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 65535:
        raise DrqPrefError(f"teacher.human.port must be an integer in 0..65535, got {value!r}")


def _clip_size(key: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 32:
        raise DrqPrefError(f"teacher.human.clip_size must be an integer of at least 32 pixels, got {value!r}")


def _criteria(key: str, value: Any) -> None:
    if not isinstance(value, (list, tuple, ListConfig)) or not all(isinstance(c, str) for c in value):
        raise DrqPrefError("teacher.human.criteria must be a list of sentences")


def _env_kwargs(key: str, value: Any) -> None:
    if not isinstance(value, (dict, DictConfig)):
        raise DrqPrefError(f"env_kwargs must be a mapping of keyword arguments, e.g. env_kwargs={{reset_noise_scale:0.1}}, "
                           f"got {value!r}")


def _names() -> dict[str, Check]:
    """The checks that need a module's list of names (imported here, not at import time of this module)."""
    from drq_pref.rl.agent import resolve_device
    from drq_pref.foundations.machine import PRECISIONS
    from drq_pref.preference.cer import CER, check_rho
    from drq_pref.envs import resolve_task
    from drq_pref.envs.rendering import check_render_quality
    from drq_pref.run.guards import POLICIES
    from drq_pref.rl.replay_device import STORAGE
    from drq_pref.rl.replay_mixing import UNTIL
    from drq_pref.preference.reward_learning import check_optimizer_step

    return {
        "precision": one_of(*PRECISIONS), "device": value_check(resolve_device), "task_name": value_check(resolve_task),
        "render_quality": value_check(check_render_quality), "on_divergence": one_of(*POLICIES),
        "cer.rho": value_check(check_rho), "cer.scope": one_of(*CER.SCOPES), "cer.order": one_of(*CER.ORDERS),
        "replay_mixing.until": one_of(*UNTIL),
        "reward.optimizer_step": value_check(check_optimizer_step), "sampler.name": part("sampler"),
        "teacher.human.render_quality": value_check(check_render_quality), "replay_device": one_of(*STORAGE),
        "reward.learner": part("learner"),
    }


CHECKS: dict[str, Check] = {
    **dict.fromkeys(("num_train_frames", "action_repeat", "frame_stack", "batch_size", "nstep", "replay_buffer_size",
                     "eval_every_frames", "update_every_steps", "feature_dim", "hidden_dim", "num_filters",
                     "feedback.max_feedback", "feedback.queries_per_session", "feedback.every_frames",
                     "feedback.segment", "reward.ensemble_size", "reward.batch_size", "reward.epochs",
                     "reward.num_filters", "reward.aug_ratio", "guard.reward_patience", "reward.hidden_dim",
                     "cer.max_replay_ratio", "replay_mixing.recent_episodes"), positive_int),
    **dict.fromkeys(("num_seed_frames", "num_eval_episodes", "num_expl_steps", "checkpoint_every_frames",
                     "reward.image_shift", "feedback.first_session.updates", "guard.max_rollbacks"), non_negative_int),
    **dict.fromkeys(("allow_software_rendering", "tf32", "channels_last", "compile", "deterministic", "tune_malloc",
                     "resume", "use_tb", "use_wandb", "save_video", "progress_bar", "reward.learned", "cer.enabled",
                     "reward.semi_supervised.enabled", "teacher.human.serve", "feedback.first_session.reset_critic"),
                    switch),
    **dict.fromkeys(("lr", "reward.lr", "stddev_clip", "guard.q_margin", "teacher.human.fps",
                     "teacher.human.poll_seconds", "cer.delta_numerator"), positive_number),
    **dict.fromkeys(("discount", "critic_target_tau"), both(positive_number, _up_to_one)),
    **dict.fromkeys(("cer.beta0", "cer.threshold_cap"), finite_number),
    "image_size": both(positive_int, _image_size), "seed": _seed, "num_threads": or_null(positive_int),
    "guard.min_reward_acc": _unit_interval, "cer.reset_layers": _reset_layers, "stddev_schedule": _stddev_schedule,
    "paper_wallclock_hours": _hours,
    "replay_mixing.recent_ratio": _unit_interval, "reward.stop_accuracy": _stop_accuracy, "sampler.alpha": _alpha,
    "sampler.pool_scale": _pool_scale, "sampler.query_buffer_episodes": _query_buffer, "cer.delta": _cer_delta,
    "teacher.name": _teacher, "teacher.human.port": _port, "teacher.human.clip_size": _clip_size,
    "teacher.human.criteria": _criteria, "metrics_every_updates": or_null(positive_int),
    "wandb.mode": one_of("auto", "online", "offline", "disabled"), "reward_bound": or_null(positive_number),
    "reward.init_mode": one_of("fine_tune", "frozen"), "teacher.human.labels_per_pair": positive_int,
    "env_kwargs": _env_kwargs,
}
_LAZY = ("precision", "device", "task_name", "render_quality", "on_divergence", "cer.rho",
         "cer.scope", "cer.order", "replay_mixing.until", "reward.optimizer_step", "sampler.name",
         "teacher.human.render_quality", "replay_device", "reward.learner")


def check(key: str, value: Any) -> None:
    """The check of one key, if it has one."""
    if key in CHECKS:
        CHECKS[key](key, value)
    elif key in _LAZY:
        _names()[key](key, value)


def _time_crop(cfg: Any) -> None:
    rw, segment = cfg.reward, cfg.feedback.segment
    if not 0 <= rw.time_crop <= rw.time_shift or rw.time_crop >= segment:
        raise DrqPrefError(f"need 0 <= reward.time_crop <= reward.time_shift and time_crop < segment, "
                           f"got crop {rw.time_crop}, shift {rw.time_shift}, segment {segment}")


def _semi_supervised(cfg: Any) -> None:
    ss = cfg.reward.semi_supervised
    whole = lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 1  # noqa: E731
    if ss.enabled and (not whole(ss.ratio) or not whole(ss.batch_ratio) or not 0.5 <= ss.threshold <= 1
                       or not 0 <= ss.weight < math.inf):
        raise DrqPrefError(f"reward.semi_supervised needs ratio >= 1, batch_ratio >= 1, threshold in [0.5, 1], "
                           f"weight >= 0; got ratio {ss.ratio}, batch_ratio {ss.batch_ratio}, threshold "
                           f"{ss.threshold}, weight {ss.weight}")


def _disagreement(cfg: Any) -> None:
    if cfg.sampler.name == "disagreement" and cfg.reward.ensemble_size < 2:
        raise DrqPrefError(f"sampler.name=disagreement needs reward.ensemble_size >= 2 (members to disagree), got "
                           f"{cfg.reward.ensemble_size}")


def _parts(cfg: Any) -> None:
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


def _reuse(cfg: Any) -> None:
    rw = cfg.reward
    if rw.init_mode == "frozen" and not rw.init_from:
        raise DrqPrefError("reward.init_mode=frozen keeps another run's reward model: set reward.init_from=RUN_DIR")
    if rw.init_mode == "frozen" and rw.pretrain_from:
        raise DrqPrefError("reward.init_mode=frozen keeps reward.init_from's model as it is, and reward.pretrain_from "
                           "would train it: drop one of the two")
    given = [k for k in ("init_from", "pretrain_from") if rw.get(k)]
    if given and not rw.learned:
        raise DrqPrefError(f"reward.{given[0]} gives a reward model to a method that learns none "
                           f"(method={cfg.method.name}): choose pebble, surf, qpa or policer")


RULES: tuple[Callable[[Any], None], ...] = (_reuse, _time_crop, _semi_supervised, _disagreement, _parts)


def resolved(cfg: Any, key: str) -> Any:
    """A key's value; an interpolation whose resolver refused (e.g. cer.delta, which builds the task's env to read
    |A|) gives the resolver's own one line, not OmegaConf's report around it."""
    from omegaconf.errors import InterpolationResolutionError

    try:
        return OmegaConf.select(cfg, key)
    except InterpolationResolutionError as exc:
        cause = exc.__cause__ or exc.__context__
        while cause is not None and not isinstance(cause, DrqPrefError):
            cause = cause.__cause__ or cause.__context__
        if cause is None:
            raise
        raise cause from None


def validate(cfg: Any) -> None:
    """Every key's check on the composed config (for drqv2 too: a misspelt sampler or teacher is an error, not
    silently unused), then the rules between keys."""
    for key in (*CHECKS, *_LAZY):
        check(key, resolved(cfg, key))
    for rule in RULES:
        rule(cfg)


NAMES_CODE = ("task_name", "sampler.name", "reward.learner", "teacher.name", "device")  # import or probe on check


def check_saved(settings: dict[str, Any], where: str) -> DictConfig:
    """A run's recorded settings (`where` names the file) as a config, typed by the schema and range-checked key
    by key as a run's own are, before anything is built from them: a stranger's run directory is data. The keys
    whose check would import a module (a task's factory, a part) or probe the machine (a device) are left to
    the reader that builds them (`envs/trust.py`); the rules between keys are the run's, not a reader's."""
    from omegaconf.errors import OmegaConfBaseException

    from drq_pref.run.settings import Settings

    try:
        cfg = OmegaConf.merge(OmegaConf.structured(Settings), settings)
        missing = sorted(OmegaConf.missing_keys(cfg))
    except OmegaConfBaseException as exc:
        raise DrqPrefError(f"{where} does not hold settings this version reads ({type(exc).__name__}: "
                           f"{str(exc).splitlines()[0][:160]})") from None
    if missing:
        raise DrqPrefError(f"{where} lacks the settings {', '.join(missing[:5])}: not a run's whole config")
    try:
        for key in (*CHECKS, *_LAZY):
            if key not in NAMES_CODE:
                check(key, resolved(cfg, key))
    except DrqPrefError as exc:
        raise DrqPrefError(f"{where}: {exc}") from None
    return cfg


def check_overrides(overrides: list[str]) -> None:
    """The checks of the keys a command line sets, on the values as typed."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
    except HydraException as exc:
        raise DrqPrefError(f"bad override: {str(exc).strip().splitlines()[0]}") from None
    for override in parsed:
        if override.is_sweep_override() or override.is_delete() or override.package:
            continue
        value = override.value()
        if isinstance(value, str) and "${" in value:
            continue  # an interpolation: its resolved value is checked once composed
        check(override.key_or_group, value)
