"""The run's settings, typed. Hydra composes `configs/config.yaml` onto this schema, so it rejects unknown keys
and values of the wrong type itself; the values (the defaults) live in the YAML files only, which is why every
field here is MISSING. Range checks are in `drq_pref.run.config`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

from omegaconf import MISSING

SCHEMA = "settings_schema"  # the name config.yaml's defaults list gives the schema


@dataclass
class FirstSession:
    reset_critic: bool = MISSING
    updates: int = MISSING


@dataclass
class FeedbackSettings:
    max_feedback: int = MISSING
    queries_per_session: int = MISSING
    every_frames: int = MISSING
    segment: int = MISSING
    first_session: FirstSession = field(default_factory=FirstSession)


@dataclass
class SemiSupervised:
    enabled: bool = MISSING
    ratio: int = MISSING
    batch_ratio: int = MISSING
    threshold: float = MISSING
    weight: float = MISSING


@dataclass
class RewardSettings:
    learned: bool = MISSING
    ensemble_size: int = MISSING
    lr: float = MISSING
    batch_size: int = MISSING
    hidden_dim: int = MISSING
    num_filters: int = MISSING
    epochs: int = MISSING
    stop_accuracy: Optional[float] = MISSING
    learner: str = MISSING
    pretrain_from: Optional[str] = MISSING
    init_from: Optional[str] = MISSING
    init_mode: str = MISSING
    optimizer_step: str = MISSING
    aug_ratio: int = MISSING
    time_shift: int = MISSING
    time_crop: int = MISSING
    image_shift: int = MISSING
    semi_supervised: SemiSupervised = field(default_factory=SemiSupervised)


@dataclass
class SamplerSettings:
    name: str = MISSING
    alpha: float = MISSING
    pool_scale: int = MISSING
    query_buffer_episodes: int = MISSING


@dataclass
class WandBSettings:
    project: str = MISSING
    entity: Optional[str] = MISSING
    mode: str = MISSING


@dataclass
class HumanSettings:
    serve: bool = MISSING
    host: str = MISSING
    port: int = MISSING
    token: Optional[str] = MISSING
    clip_size: int = MISSING
    render_quality: str = MISSING
    fps: float = MISSING
    poll_seconds: float = MISSING
    labels_per_pair: int = MISSING
    criteria: List[str] = MISSING


@dataclass
class TeacherSettings:
    name: str = MISSING
    human: HumanSettings = field(default_factory=HumanSettings)


@dataclass
class CERSettings:
    enabled: bool = MISSING
    rule: str = MISSING
    beta0: float = MISSING
    rho: float = MISSING
    delta: Optional[float] = MISSING
    delta_numerator: float = MISSING
    max_replay_ratio: int = MISSING
    reset_layers: int = MISSING
    threshold_cap: float = MISSING
    scope: str = MISSING
    order: str = MISSING


@dataclass
class ReplayMixingSettings:
    recent_ratio: float = MISSING
    recent_episodes: int = MISSING
    until: str = MISSING


@dataclass
class GuardSettings:
    q_margin: float = MISSING
    max_rollbacks: int = MISSING
    min_reward_acc: float = MISSING
    reward_patience: int = MISSING


@dataclass
class MethodSettings:
    name: str = MISSING


@dataclass
class Settings:
    # environment
    task_name: str = MISSING
    action_repeat: int = MISSING
    frame_stack: int = MISSING
    image_size: int = MISSING
    render_quality: str = MISSING
    allow_software_rendering: bool = MISSING
    env_kwargs: Dict[str, Any] = MISSING
    reward_bound: Optional[float] = MISSING
    # schedule
    num_train_frames: int = MISSING
    num_seed_frames: int = MISSING
    eval_every_frames: int = MISSING
    num_eval_episodes: int = MISSING
    checkpoint_every_frames: int = MISSING
    # replay and agent (DrQ-v2)
    replay_buffer_size: int = MISSING
    discount: float = MISSING
    batch_size: int = MISSING
    nstep: int = MISSING
    lr: float = MISSING
    feature_dim: int = MISSING
    hidden_dim: int = MISSING
    num_filters: int = MISSING
    critic_target_tau: float = MISSING
    num_expl_steps: int = MISSING
    update_every_steps: int = MISSING
    stddev_schedule: str = MISSING
    stddev_clip: float = MISSING
    # preference learning
    method: MethodSettings = field(default_factory=MethodSettings)
    feedback: FeedbackSettings = field(default_factory=FeedbackSettings)
    reward: RewardSettings = field(default_factory=RewardSettings)
    sampler: SamplerSettings = field(default_factory=SamplerSettings)
    teacher: TeacherSettings = field(default_factory=TeacherSettings)
    cer: CERSettings = field(default_factory=CERSettings)
    replay_mixing: ReplayMixingSettings = field(default_factory=ReplayMixingSettings)
    # guarded training
    on_divergence: str = MISSING
    guard: GuardSettings = field(default_factory=GuardSettings)
    paper_wallclock_hours: Dict[str, float] = MISSING
    # runtime
    seed: int = MISSING
    device: str = MISSING
    precision: str = MISSING
    tf32: bool = MISSING
    channels_last: bool = MISSING
    compile: bool = MISSING
    num_threads: Optional[int] = MISSING
    deterministic: bool = MISSING
    replay_device: str = MISSING
    metrics_every_updates: Optional[int] = MISSING
    tune_malloc: bool = MISSING
    run_dir: str = MISSING
    resume: bool = MISSING
    use_tb: bool = MISSING
    use_wandb: bool = MISSING
    wandb: WandBSettings = field(default_factory=WandBSettings)
    save_video: bool = MISSING
    progress_bar: bool = MISSING


def register() -> None:
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(name=SCHEMA, node=Settings)

