"""The replay buffer: frames stored once, stacked at sample time, n-step targets, FIFO eviction."""
import dm_env
import numpy as np
import pytest

from drq_pref import DrqPrefError, ReplayBuffer, make_env
from drq_pref.envs.timestep import TimeStep

STACK = 3


def frame_value(t: int) -> np.ndarray:
    return np.full((3, 4, 4), t % 256, np.uint8)


def step(t: int, first: bool, last: bool = False, reward: float | None = None) -> TimeStep:
    kind = dm_env.StepType.FIRST if first else (dm_env.StepType.LAST if last else dm_env.StepType.MID)
    obs = np.concatenate([frame_value(t)] * STACK)  # only the newest frame is stored
    r = 0.0 if first else (float(t) if reward is None else reward)
    return TimeStep(kind, r, 1.0, obs, np.full(2, t, np.float32))


def fill(buffer: ReplayBuffer, episode_lengths: list[int]) -> None:
    """Episodes of given lengths (time steps including the first); step t has frame value t."""
    t = 0
    for length in episode_lengths:
        for i in range(length):
            buffer.add(step(t, first=i == 0, last=i == length - 1))
            t += 1


def make(capacity=100, nstep=1, discount=0.9) -> ReplayBuffer:
    return ReplayBuffer(capacity, (3 * STACK, 4, 4), (2,), STACK, nstep, discount)


def newest_values(obs: np.ndarray) -> list[int]:
    return [int(obs[3 * k, 0, 0]) for k in range(STACK)]


def test_stacking_pads_with_episode_first_frame():
    buffer = make()
    fill(buffer, [5, 5])
    assert newest_values(buffer.observations(np.array(5))) == [5, 5, 5]  # first step of episode 2
    assert newest_values(buffer.observations(np.array(6))) == [5, 5, 6]
    assert newest_values(buffer.observations(np.array(7))) == [5, 6, 7]
    assert newest_values(buffer.observations(np.array(9))) == [7, 8, 9]
    assert newest_values(buffer.observations(np.array(4))) == [2, 3, 4]


def test_stacked_observation_equals_what_the_env_showed():
    env = make_env("cartpole_balance", seed=1, render_quality="fast")
    buffer = ReplayBuffer(50, (9, 84, 84), (1,), 3, 1)
    seen = [env.reset()]
    buffer.add(seen[0])
    for _ in range(6):
        seen.append(env.step(np.array([0.7], np.float32)))
        buffer.add(seen[-1])
    for i, ts in enumerate(seen):
        np.testing.assert_array_equal(buffer.observations(np.array(i)), ts.observation)


def test_nstep_targets_against_hand_computation():
    buffer = make(nstep=3, discount=0.9)
    fill(buffer, [8])
    batch = buffer.transitions(np.array([2]))
    # rewards sit on rows 3, 4, 5 and equal the row index
    assert batch["reward"][0] == pytest.approx(3 + 0.9 * 4 + 0.81 * 5)
    assert batch["discount"][0] == pytest.approx(0.9 ** 3)
    assert newest_values(batch["next_obs"][0]) == [3, 4, 5]
    assert newest_values(batch["obs"][0]) == [0, 1, 2]
    np.testing.assert_array_equal(batch["action"][0], [3, 3])


def test_nstep_stops_at_terminal_discount():
    buffer = make(nstep=2, discount=0.5)
    buffer.add(step(0, first=True))
    buffer.add(step(1, first=False, reward=1.0))
    terminal = step(2, first=False, last=True, reward=2.0)._replace(discount=0.0)
    buffer.add(terminal)
    batch = buffer.transitions(np.array([0]))
    assert batch["reward"][0] == pytest.approx(1.0 + 0.5 * 2.0)
    assert batch["discount"][0] == 0.0


def test_samples_never_cross_episodes():
    buffer = make(capacity=200, nstep=3)
    fill(buffer, [7, 4, 9, 5])
    starts = {0, 7, 11, 20}
    index = buffer.sample_indices(2000)
    ep_of = np.searchsorted(sorted(starts), index, side="right")
    ep_next = np.searchsorted(sorted(starts), index + 3, side="right")
    np.testing.assert_array_equal(ep_of, ep_next)
    assert index.max() < 25


def test_fifo_eviction_keeps_newest_and_samples_only_held_steps():
    buffer = make(capacity=20, nstep=1)
    fill(buffer, [12, 12, 12])
    assert len(buffer) == 20 and buffer.total == 36 and buffer.oldest == 16
    index = buffer.sample_indices(3000)
    assert index.min() >= buffer.oldest and index.max() < 36
    obs = buffer.observations(index)
    # every frame in a sampled stack is from the held range and from the right episode
    for i, o in zip(index[:200], obs[:200]):
        values = newest_values(o)
        assert values[-1] == i % 256 and min(values) >= max(16, (i // 12) * 12)
    with pytest.raises(DrqPrefError, match="outside the held range"):
        buffer.window(10, 3, "obs")


def test_nbytes_is_one_frame_per_step_plus_scalars():
    capacity = 1000
    buffer = ReplayBuffer(capacity, (9, 84, 84), (6,), 3, 3)
    frame = 3 * 84 * 84
    assert frame == 21_168
    per_step = buffer.nbytes / capacity
    assert per_step <= 1.05 * frame + 6 * 4 + 4 * 4
    assert per_step >= frame


def test_window_reads_the_row_after_each_step_and_relabels_in_place():
    buffer = make(capacity=100, nstep=1)
    fill(buffer, [10, 10])
    obs, action, reward, true_reward = buffer.window(12, 5, "obs", "action", "reward", "true_reward")
    assert obs.shape == (5, 9, 4, 4)
    assert [newest_values(o)[-1] for o in obs] == [12, 13, 14, 15, 16]
    np.testing.assert_array_equal(action[:, 0], [13, 14, 15, 16, 17])
    np.testing.assert_array_equal(reward, [13, 14, 15, 16, 17])
    np.testing.assert_array_equal(true_reward, reward)
    many, = buffer.window(np.array([[1, 2], [12, 13]]), 3, "reward")  # any shape of starts
    assert many.shape == (2, 2, 3) and many[1, 1].tolist() == [14, 15, 16]
    one, = buffer.window(np.array([3, 12]), None, "action")  # one transition a start
    assert one[:, 0].tolist() == [4, 13]
    assert buffer.has_transition(np.array([8, 9, 10])).tolist() == [True, False, True]  # 9 ends its episode
    with pytest.raises(DrqPrefError, match="crosses an episode boundary"):
        buffer.window(7, 5, "obs")
    with pytest.raises(DrqPrefError, match="no 'physics'"):
        buffer.window(12, 2, "physics")
    index = np.arange(0, 19)
    buffer.set_rewards(index, -np.arange(19, dtype=np.float32))
    assert buffer.transitions(np.array([4]))["reward"][0] == -4
    np.testing.assert_array_equal(buffer.window(12, 2, "reward")[0], [-12, -13])


def test_state_dict_round_trip():
    a = make(capacity=30, nstep=2)
    fill(a, [13, 13, 13])
    state, arrays = a.state_dict()
    b = make(capacity=30, nstep=2)
    b.load_state_dict(state, arrays)
    np.testing.assert_array_equal(a.sample_indices(64), b.sample_indices(64))
    i = a.sample_indices(8)
    for key, value in a.transitions(i).items():
        np.testing.assert_array_equal(value, b.transitions(i)[key])


def test_episodes_and_commit():
    buffer = make(capacity=30, nstep=1)
    buffer.auto_commit = False
    fill(buffer, [5, 6])
    assert buffer.episodes() == [(0, 4), (5, 5)]
    with pytest.raises(DrqPrefError, match="no complete transition"):
        buffer.sample_indices(4)  # nothing committed yet: rewards still to be predicted
    buffer.commit()
    assert buffer.sample_indices(100).max() < 10
    buffer.add(step(11, first=True))
    buffer.add(step(12, first=False))
    assert buffer.episodes() == [(0, 4), (5, 5)]  # the running episode is not complete
    assert buffer.sample_indices(200).max() < 10  # nor sampleable before its commit
    fill(buffer, [12, 12])  # wrap around: the oldest episodes are evicted
    assert buffer.oldest == 7 and buffer.episodes() == [(11, 1), (13, 11), (25, 11)]  # 11: cut short, no LAST
    assert buffer.episodes(last=1) == [(25, 11)]


def test_stacks_never_reach_overwritten_rows():
    buffer = make(capacity=20, nstep=1)
    fill(buffer, [30])  # one long episode: its first 10 steps are evicted
    assert buffer.oldest == 10
    assert newest_values(buffer.observations(np.array(10))) == [10, 10, 10]  # padded with the oldest held
    assert newest_values(buffer.observations(np.array(11))) == [10, 10, 11]


@pytest.mark.parametrize("rows_at_once", [1024, 7])
def test_device_storage_draws_exactly_the_host_buffers_batches(monkeypatch, rows_at_once):
    """The device mirror (here on CPU tensors, the code a GPU runs) gives the host buffer's batches bit for bit for
    the same seed: through FIFO wrap-around, n-step sums with terminal discounts, relabelled rewards, and a restore;
    new rows and reward columns cross through its page-locked sets, in chunks of ROWS_AT_ONCE rows."""
    import torch

    from drq_pref.rl import replay_device

    monkeypatch.setattr(replay_device, "ROWS_AT_ONCE", rows_at_once)

    host, mirrored = make(capacity=40, nstep=3), make(capacity=40, nstep=3)
    mirrored.store_on(torch.device("cpu"))

    def same_batches(n: int = 4) -> None:
        for _ in range(n):
            expected, got = host.sample(16), mirrored.sample(16)
            assert all(isinstance(v, torch.Tensor) for v in got.values())
            for key, value in expected.items():
                np.testing.assert_array_equal(value, got[key].numpy(), err_msg=key)

    for lengths in ([9, 12], [7], [15, 11], [13]):  # 67 steps into 40 rows: the buffer wraps
        fill_from = host.total
        for buffer in (host, mirrored):
            t = fill_from
            for length in lengths:
                for i in range(length):
                    buffer.add(step(t, first=i == 0, last=i == length - 1))
                    t += 1
        same_batches()
    index = np.arange(host.oldest + 2, host.total - 2)
    for buffer in (host, mirrored):
        buffer.set_rewards(index, np.linspace(-1, 1, len(index), dtype=np.float32))  # a relabel
    same_batches()
    restored = make(capacity=40, nstep=3)
    restored.store_on(torch.device("cpu"))
    state, arrays = host.state_dict()
    restored.load_state_dict(state, arrays)
    i = host.sample_indices(16)
    for key, value in host.transitions(i).items():
        np.testing.assert_array_equal(value, restored.batch(i)[key].numpy(), err_msg=key)
    # staged, never copied straight from pageable memory: two packs a chunk (frames; actions, rewards, discounts)
    assert restored.mirror.row_staging.turn >= 2 * -(-40 // rows_at_once) and mirrored.mirror.row_staging.turn > 0


def test_staged_batches_arrive_whole_while_their_buffers_are_reused():
    """The host path's staging (run with ordinary memory, the rotation and copies a GPU runs): every batch
    arrives equal to the host buffer's, though the staging buffers are refilled in turn and resized when the
    batch size changes, and no batch handed out is changed by a later one."""
    import torch

    from drq_pref.rl.staging import PinnedStaging

    buffer = make(capacity=60, nstep=3)
    t = 0
    for length in (14, 20, 17):
        for i in range(length):
            buffer.add(step(t, first=i == 0, last=i == length - 1))
            t += 1
    staging = PinnedStaging(torch.device("cpu"), pin=False)
    sent, received = [], []
    for size in (8, 8, 8, 16, 16, 4, 8):
        batch = buffer.sample(size)
        sent.append({k: v.copy() for k, v in batch.items()})
        received.append(staging.to_device(batch))
    assert staging.turn == 7 and len(staging.slots[0]) == len(sent[0])
    for expected, got in zip(sent, received):
        for key, value in expected.items():
            assert isinstance(got[key], torch.Tensor)
            np.testing.assert_array_equal(value, got[key].numpy(), err_msg=key)
