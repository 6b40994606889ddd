"""Builds a run's parts from its settings: the environments, the replay buffer, the agent and the reward source
(the only place where the loop's parts and preference learning meet)."""
from __future__ import annotations

from typing import Any

from drq_pref.rl.agent import DrQV2Agent
from drq_pref.envs import PixelEnv, make_env
from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.folder import Folder
from drq_pref.rl.replay import ReplayBuffer
from drq_pref.rl.replay_device import DeviceReplay, fits_on_device
from drq_pref.rl.phases import Timeline
from drq_pref.rl.replay_mixing import HybridReplay
from drq_pref.rl.reward_source import RewardSource
from drq_pref.foundations.timing import PhaseTimer


def env_settings(cfg: Any) -> dict[str, Any]:
    """What `make_env` takes from the settings besides the task and the seed."""
    from omegaconf import OmegaConf

    return {"action_repeat": cfg.action_repeat, "frame_stack": cfg.frame_stack, "image_size": cfg.image_size,
            "env_kwargs": OmegaConf.to_container(cfg.env_kwargs), "reward_bound": cfg.reward_bound}


def build_env(cfg: Any) -> PixelEnv:
    return make_env(cfg.task_name, cfg.seed, render_quality=cfg.render_quality, **env_settings(cfg))


def build_replay(cfg: Any, env: PixelEnv, device: Any = None) -> ReplayBuffer:
    """The host buffer; mirrored on the training device when `replay_device` says so (auto: a GPU with room)."""
    replay = ReplayBuffer(cfg.replay_buffer_size, env.observation_spec().shape, env.action_spec().shape,
                          cfg.frame_stack, cfg.nstep, cfg.discount, seed=cfg.seed)
    if device is not None and (cfg.replay_device == "device" or cfg.replay_device == "auto" and fits_on_device(
            DeviceReplay.columns_nbytes(replay), device)):
        replay.store_on(device)
    return replay


def build_agent(cfg: Any, env: PixelEnv, device: Any) -> DrQV2Agent:
    return DrQV2Agent(
        env.observation_spec().shape, env.action_spec().shape, device, lr=cfg.lr, feature_dim=cfg.feature_dim,
        hidden_dim=cfg.hidden_dim, critic_target_tau=cfg.critic_target_tau, num_expl_steps=cfg.num_expl_steps,
        update_every_steps=cfg.update_every_steps, stddev_schedule=cfg.stddev_schedule, stddev_clip=cfg.stddev_clip,
        precision=cfg.precision, channels_last=cfg.channels_last, compile=cfg.compile, seed=cfg.seed,
        num_filters=cfg.num_filters)


def check_reward_source(cfg: Any, env: PixelEnv) -> Any:
    """What the settings alone cannot tell, checked before the run directory is touched; and what the run is
    handed from elsewhere (`reward_reuse.Handed`), read once here."""
    if not cfg.reward.learned:
        return None
    from drq_pref.preference.preference_reward import check_segment_fits
    from drq_pref.run.reward_reuse import handed

    check_segment_fits(cfg, env.episode_length)
    return handed(cfg, env.observation_spec().shape, env.action_spec().shape[0])


def build_teacher(cfg: Any, run: Folder | None) -> Any:
    """B-Pref's scripted teachers by name or your own as `module.path:Name` (both by the parts' loader), or
    `human`: people labelling in a browser (drq_pref/human/). Each is a `Teacher`."""
    if cfg.teacher.name != "human":
        from drq_pref.preference.parts import load_part

        return load_part("teacher", cfg.teacher.name, cfg.teacher, cfg.seed)
    if run is None:
        raise DrqPrefError("teacher=human needs a run directory for its label store")
    from drq_pref.human.teacher import HumanTeacher

    recorded = {"task": cfg.task_name, "method": cfg.method.name, "segment": cfg.feedback.segment,
           "max_feedback": cfg.feedback.max_feedback}
    clip_env = lambda: make_env(cfg.task_name, cfg.seed, render_quality=cfg.teacher.human.render_quality,  # noqa: E731
                                **env_settings(cfg))
    return HumanTeacher(cfg.teacher.human, run, recorded, clip_env)


def build_feedback(cfg: Any, replay: ReplayBuffer, agent: Any, timer: PhaseTimer | None = None,
                   run: Folder | None = None, handed: Any = None) -> Any:
    """The feedback session, assembled by itself from its sections of the settings and what it is handed
    (`check_reward_source`'s, read here when not given)."""
    from drq_pref.preference.feedback import Feedback
    from drq_pref.run.reward_reuse import handed as read_handed

    obs_shape = (replay.frame_shape[0] * replay.frame_stack, *replay.frame_shape[1:])
    given = handed if handed is not None else read_handed(cfg, obs_shape, agent.action_dim)
    return Feedback(cfg.feedback, cfg.reward, cfg.sampler, cfg.cer, build_teacher(cfg, run), replay, agent,
                    cfg.seed, Timeline.from_settings(cfg), timer, given.members, given.frozen, given.dataset)


def build_reward_source(cfg: Any, replay: ReplayBuffer, agent: Any, timer: PhaseTimer, run: Folder,
                        handed: Any = None) -> RewardSource:
    mixing = HybridReplay(cfg.replay_mixing.recent_ratio, cfg.replay_mixing.recent_episodes, cfg.replay_mixing.until)
    if not cfg.reward.learned:
        return RewardSource(replay, mixing)
    from drq_pref.preference.preference_reward import PreferenceReward

    return PreferenceReward(build_feedback(cfg, replay, agent, timer, run, handed), cfg.feedback.first_session,
                            replay, mixing)


def build_unsupervised(cfg: Any, timeline: Timeline, env: PixelEnv, agent: Any, replay: ReplayBuffer) -> Any:
    """The unsupervised phase, its intrinsic reward with room for every step stored up to the transition (its
    reset frames included); None when the run has no such phase."""
    if not cfg.num_unsup_frames:
        return None
    from drq_pref.rl.unsupervised import StateEntropy, UnsupervisedPhase

    steps = timeline.transition_frame // cfg.action_repeat + 1
    # room for the steps to the transition and their reset frames, never more than the replay holds to begin with
    capacity = min(steps + steps // max(env.episode_length, 1) + 2, cfg.replay_buffer_size)
    frame_shape = (env.observation_spec().shape[0] // cfg.frame_stack, *env.observation_spec().shape[1:])
    entropy = StateEntropy(frame_shape, capacity, agent.device, cfg.num_filters, cfg.unsupervised, cfg.seed + 4243)
    return UnsupervisedPhase(timeline, entropy, agent, replay)
