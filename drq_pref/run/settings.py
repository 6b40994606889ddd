"""The run's settings: each part's section (`envs/`, `rl/`, `preference/`, `human/` each keep theirs in a
`settings.py`), the run's own (schedule, guard, runtime), and the checks of all of them.

`Settings` is the schema Hydra composes `configs/` onto: the defaults, types, ranges and meanings are the
sections' fields, and the YAML files hold only what a task or a method changes. `check` runs a key's range on
a value as typed (before Hydra composes, so that a wrong value is one line and `compile=1` is not read as
true); `validate` runs every key's on the composed config and then the rules between keys (`run/rules.py`).
Mistakes stop a run before anything is written. `drq-pref-train --help-settings` prints them all (`settings_help.describe`).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Dict, Optional

from omegaconf import DictConfig, OmegaConf

from drq_pref.envs.settings import EnvSettings
from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.settings import NON_NEGATIVE_INT, POSITIVE, POSITIVE_INT, SWITCH, Key, interval, keys, \
    mapping, named, one_of, or_null, section, sections, setting, whole
from drq_pref.human.settings import TeacherSettings
from drq_pref.preference.settings import CERSettings, FeedbackSettings, RewardSettings, SamplerSettings
from drq_pref.rl.settings import AgentSettings, ReplayMixingSettings, ReplaySettings, UnsupervisedSettings

SCHEMA = "settings_schema"  # the name config.yaml's defaults list gives the schema
POLICIES = ("train_on", "stop", "rollback")  # what a divergence does
SEED_MAX = 2**31 - 1  # numpy's RandomState (dm_control's tasks) takes 0 .. 2**32 - 1; offsets are added to a seed


def _resolve_device() -> Any:
    from drq_pref.rl.agent import resolve_device

    return resolve_device


@dataclass
class MethodSettings:
    name: str = setting("drqv2", "the method (its file configs/method/<name>.yaml sets it)",
                        any_value="a label for the run's paths and reports, written by the method's file")


@dataclass
class GuardSettings:
    """Guarded training (`run/guards.py`)."""

    q_margin: float = setting(1.5, "|Q| may reach q_margin * max step reward / (1 - discount)", POSITIVE)
    max_rollbacks: int = setting(3, "on_divergence=rollback: at most this many", NON_NEGATIVE_INT)
    min_reward_acc: float = setting(0.5, "a session's reward accuracy on its own labels at or below this is poor",
                                    interval(0, 1, "[]"))
    reward_patience: int = setting(3, "this many poor sessions in a row is divergence", POSITIVE_INT)


@dataclass
class ScheduleSettings:
    num_train_frames: int = setting(1_000_000, "the run's budget in environment frames", POSITIVE_INT)
    num_seed_frames: int = setting(4000, "frames of random actions before the first update", NON_NEGATIVE_INT)
    num_unsup_frames: int = setting(0, "frames of unsupervised pre-training after the seed frames, before the first "
                                    "feedback session (PEBBLE's; 0: none, as every published pixel run)",
                                    NON_NEGATIVE_INT)
    eval_every_frames: int = setting(10000, "frames between evaluations", POSITIVE_INT)
    num_eval_episodes: int = setting(10, "episodes an evaluation plays (0: none)", NON_NEGATIVE_INT)
    checkpoint_every_frames: int = setting(50000, "frames between checkpoints (0: none at all, not even at the end "
                                           "or on a stop; for benchmarks)", NON_NEGATIVE_INT)


@dataclass
class WandBSettings:
    project: str = setting("drq_pref", "the W&B project", any_value="W&B's own name")
    entity: Optional[str] = setting(None, "the W&B entity (null: your default)", any_value="W&B's own name")
    mode: str = setting("auto", "auto: online with an API key and W&B reachable, else offline (RUN_DIR/wandb) | "
                        "online | offline | disabled", one_of("auto", "online", "offline", "disabled"))


@dataclass
class RuntimeSettings:
    seed: int = setting(1, "seeds torch, numpy, the environments and the teacher", whole(0, SEED_MAX))
    device: str = setting("auto", "auto (cuda when present) | cpu | cuda | cuda:N",
                          named(_resolve_device, "tpu", "auto | cpu | cuda | cuda:N"), imports=True)
    tf32: bool = setting(True, "CUDA: TF32 in fp32 matmuls and cuDNN convolutions, torch 1.11's defaults, under "
                         "which the official code ran (false: strict fp32)", SWITCH)
    num_threads: Optional[int] = setting(None, "torch CPU threads", or_null(POSITIVE_INT, "torch's default"))
    deterministic: bool = setting(False, "torch's deterministic algorithms, so a resumed run repeats an unbroken "
                                  "one", SWITCH)
    metrics_every_updates: Optional[int] = setting(None, "read an update's losses and Q values every N updates (on a GPU each read waits for the device)",
                                                  or_null(POSITIVE_INT, "1 on a CPU, 32 on a GPU"))
    warm_up: bool = setting(False, "pay the one-time costs (cuDNN autotuning, lazy kernels, a first frame) on "
                            "throwaway work before the clock starts; the run trains the same", SWITCH)
    tune_malloc: bool = setting(True, "keep freed memory in the process instead of returning it to the system after each update (faster "
                                "CPU updates)",
                                SWITCH)
    run_dir: str = setting("runs/${task_name}/${method.name}/seed_${seed}", "where the run writes (a sweep job: "
                           "its own directory)", any_value="a path, made when the run starts")
    resume: bool = setting(False, "continue from the run directory's newest checkpoint (a requeued sweep job: "
                           "wherever it holds one)", SWITCH)
    use_tb: bool = setting(False, "TensorBoard scalars", SWITCH)
    save_video: bool = setting(False, "an mp4 of each evaluation's first episode", SWITCH)
    progress_bar: bool = setting(True, "the opening line and the progress bar on stderr", SWITCH)
    use_wandb: bool = setting(False, "Weights & Biases beside TensorBoard (pip install -e '.[wandb]')", SWITCH)
    wandb: WandBSettings = section(WandBSettings, "Weights & Biases")


@dataclass
class LearningSettings(ReplaySettings, AgentSettings, ScheduleSettings, EnvSettings):
    method: MethodSettings = section(MethodSettings, "the method")
    unsupervised: UnsupervisedSettings = section(UnsupervisedSettings, "unsupervised pre-training")
    feedback: FeedbackSettings = section(FeedbackSettings, "feedback sessions")
    reward: RewardSettings = section(RewardSettings, "the reward ensemble and how it learns")
    sampler: SamplerSettings = section(SamplerSettings, "query sampling")
    teacher: TeacherSettings = section(TeacherSettings, "who labels")
    cer: CERSettings = section(CERSettings, "critic-exploited resets")
    replay_mixing: ReplayMixingSettings = section(ReplayMixingSettings, "QPA's hybrid replay")
    on_divergence: str = setting("train_on", "a NaN, a critic past the reward bound or a stuck reward model: "
                                 "train_on (log, warn, train on, as the official code) | stop | rollback",
                                 one_of(*POLICIES))
    guard: GuardSettings = section(GuardSettings, "guarded training")
    paper_wallclock_hours: Dict[str, float] = setting({}, "paper Table 15 (method -> hours; the paper's tasks set "
                                                      "it), read by drq-pref-wallclock", mapping("{drqv2:3.5}",
                                                                                                 POSITIVE))


@dataclass
class Settings(RuntimeSettings, LearningSettings):
    """Every key, in this order: the environment's, the schedule's, the agent's and replay's, the method's sections,
    the runtime's (a dataclass lists its bases' fields first, the last base's before the others)."""


@lru_cache(maxsize=1)
def all_keys() -> dict[str, Key]:
    return {k.name: k for k in keys(Settings)}


def check(key: str, value: Any) -> None:
    """The range check of one key, if it has one."""
    found = all_keys().get(key)
    if found is not None and found.check is not None:
        found.check(key, value)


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


def recorded(cfg: Any) -> dict[str, Any]:
    """The resolved settings as a run records them (run_info.json, W&B): every secret key's value left out (None),
    since a run directory travels and is read by whoever it is handed to."""
    values = OmegaConf.to_container(cfg, resolve=True)
    for key in (k for k in all_keys().values() if k.secret):
        *path, last = key.name.split(".")
        holder = values
        for name in path:
            holder = holder.get(name) if isinstance(holder, dict) else None
        if isinstance(holder, dict) and holder.get(last) is not None:
            holder[last] = None
    return values


def validate(cfg: Any) -> None:
    """Every key's check on the composed config (for drqv2 too: a misspelt sampler or teacher is an error, not
    silently unused), then the rules between keys."""
    from drq_pref.run.rules import RULES

    for key in all_keys():
        check(key, resolved(cfg, key))
    for rule in RULES:
        rule(cfg)


def check_saved(settings: dict[str, Any], where: str) -> DictConfig:
    """A run's recorded settings (`where` names the file) as a config, typed by the schema and range-checked key
    by key as a run's own are, before anything is built from them: a stranger's run directory is data. The keys
    whose check would import a module (a task's factory, a part) or probe the machine (a device) are left to
    the reader that builds them (`envs/trust.py`); the rules between keys are the run's, not a reader's."""
    from omegaconf.errors import OmegaConfBaseException

    missing = [k for k in all_keys() if not _holds(settings, k)]
    if missing:
        raise DrqPrefError(f"{where} lacks the settings {', '.join(missing[:5])}: not a run's whole config")
    try:
        cfg = OmegaConf.merge(plain_schema(), settings)
    except OmegaConfBaseException as exc:
        raise DrqPrefError(f"{where} does not hold settings this version reads ({type(exc).__name__}: "
                           f"{str(exc).splitlines()[0][:160]})") from None
    try:
        for key, found in all_keys().items():
            if not found.imports:
                check(key, resolved(cfg, key))
    except DrqPrefError as exc:
        raise DrqPrefError(f"{where}: {exc}") from None
    return cfg


def plain_schema() -> DictConfig:
    """The schema with no interpolation left in its defaults: merging a file's values onto `${cer_delta:...}`
    would resolve it, building the task the file names (its own env_kwargs and all) before any check. Every key
    is the file's own anyway (`check_saved` refuses a record that lacks one)."""
    schema = OmegaConf.structured(Settings)
    for key in all_keys().values():
        if isinstance(key.default, str) and "${" in key.default:
            OmegaConf.update(schema, key.name, None if type(None) in getattr(key.type, "__args__", ()) else "",
                             merge=False)
    return schema


def _holds(settings: Any, key: str) -> bool:
    for name in key.split("."):
        if not isinstance(settings, dict) or name not in settings:
            return False
        settings = settings[name]
    return True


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


def register() -> None:
    """The schema Hydra composes onto, and `${cer_delta:30,walker_walk}` = 30 / |A| (so that `--cfg job --resolve`
    shows the delta a run will use): done by whatever composes a run, never by importing the package."""
    from hydra.core.config_store import ConfigStore

    if not OmegaConf.has_resolver("cer_delta"):
        OmegaConf.register_new_resolver("cer_delta", _cer_delta)
    ConfigStore.instance().store(name=SCHEMA, node=Settings)


def _cer_delta(numerator: float, task_name: str, env_kwargs: Any = None) -> float:
    from drq_pref.envs import action_dim

    kwargs = OmegaConf.to_container(env_kwargs) if env_kwargs is not None and not isinstance(env_kwargs, dict) \
        else env_kwargs
    return float(numerator) / (action_dim(str(task_name), kwargs) if kwargs else action_dim(str(task_name)))
