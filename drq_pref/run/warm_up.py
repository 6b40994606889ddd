"""Before a run's clock starts, its one-time costs paid on throwaway work of its own shapes (`warm_up=true`).

The first update of a shape on a GPU autotunes cuDNN's convolutions, loads kernels lazily and sets up cuBLAS;
the first reward step, relabel chunk and rendered frame do the same for theirs. In a short timing run those
seconds land in its few updates and its one feedback session, whose unit costs the cost model multiplies by
hundreds (updates to 1M frames) and tens (sessions). Here they are spent on a twin agent, a twin reward ensemble
and a small buffer of blank windows, built from the run's settings and thrown away; every random generator is
put back, so the run trains exactly as without it (`tests/run/test_resume.py`). What it cannot pay ahead: the
shapes a later session meets first (a last minibatch of a new size), and a compiled agent's compilation.
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np

from drq_pref.preference.preference_store import PreferenceStore
from drq_pref.preference.reward import RewardEnsemble
from drq_pref.preference.reward_learning import relabel, train_reward
from drq_pref.rl.replay import ReplayBuffer
from drq_pref.run.build import build_agent
from drq_pref.run.run_state import RandomState


def blank_windows(cfg: Any, replay: ReplayBuffer, windows: int) -> tuple[ReplayBuffer, np.ndarray]:
    """A buffer of `windows` all-black query windows of the run's sizes, mirrored where the run's replay is."""
    window = max(cfg.feedback.segment + 2 * cfg.reward.time_shift, replay.nstep + 1)  # an update's n steps too
    rows = replay.frame_stack - 1 + window + 1
    frames = np.zeros((windows, rows, *replay.frame_shape), np.uint8)
    actions = np.zeros((windows, window, *replay.actions.shape[1:]), np.float32)
    rewards = np.zeros((windows, window), np.float32)
    buffer, starts = ReplayBuffer.from_windows(frames, actions, rewards, rewards, replay.frame_stack, replay.nstep,
                                               replay.discount)
    if replay.mirror is not None:
        buffer.store_on(replay.mirror.device)
    return buffer, starts


def warm_up(cfg: Any, eval_env: Any, agent: Any, replay: ReplayBuffer) -> float:
    """One update and two actions of a twin agent; with a learned reward, one reward-training epoch of a twin
    ensemble on the first session's number of pairs, and one relabel of its buffer; one frame of the
    evaluation env (the training env's first frames fall among the seed frames, which no steady figure counts).
    Returns the seconds it took."""
    begin = time.perf_counter()
    generators = RandomState(agent.device, eval_env=eval_env)
    saved = generators.state_dict()
    try:
        pairs = max(1, min(cfg.feedback.queries_per_session, cfg.feedback.max_feedback))
        buffer, starts = blank_windows(cfg, replay, 2 * pairs)
        twin = build_agent(cfg, eval_env, agent.device)
        twin.update_on_device(buffer.sample(cfg.batch_size), cfg.num_seed_frames // cfg.action_repeat)
        observation = np.zeros(eval_env.observation_spec().shape, np.uint8)
        twin.act(observation, 0, eval_mode=False)
        twin.act(observation, 0, eval_mode=True)
        if cfg.reward.learned:
            rw = cfg.reward
            obs_shape = (replay.frame_shape[0] * replay.frame_stack, *replay.frame_shape[1:])
            ensemble = RewardEnsemble.from_settings(rw, obs_shape, twin.action_dim, agent.device,
                                                    agent.precision, agent.channels_last)
            store = PreferenceStore(cfg.feedback.segment, rw.time_shift)
            store.add(starts[:pairs] + rw.time_shift, starts[pairs:] + rw.time_shift,
                      np.ones(pairs, np.float32))
            train_reward(ensemble, store, buffer, 1, rw.batch_size, rw.aug_ratio, rw.time_crop,
                         np.random.default_rng(0), optimizer_step=rw.optimizer_step)
            relabel(ensemble, buffer)
        if getattr(eval_env, "rerenders", False):  # a MuJoCo scene renders with no step taken
            eval_env.source.render()
    finally:
        generators.load_state_dict(saved)
    return time.perf_counter() - begin
