"""Reward learning reads its frames from the device mirror (here on CPU tensors, the code a GPU runs): the same
windows, the same trained weights and the same relabelled rewards as the host buffer's, bit for bit; and the
row numbers a read needs cross in one transfer."""
import sys

import numpy as np
import pytest
import torch

from drq_pref import DrqPrefError, ReplayBuffer
from drq_pref.envs.timestep import TimeStep
from drq_pref.preference.preference_store import PreferenceStore
from drq_pref.rl.replay_device import window
from drq_pref.preference.reward import RewardEnsemble
from drq_pref.preference.reward_learning import relabel, train_reward
from drq_pref.rl.staging import PinnedStaging
from drq_pref.preference.surf import SemiSupervised

SIDE, STACK, EPISODE = 24, 3, 40  # small frames: the encoder's arithmetic is the same at any size


def filled(mirrored: bool, episodes: int = 5, capacity: int = 170) -> ReplayBuffer:
    """Episodes of random frames and actions (the same for every call); 5 × 41 steps into 170 rows: FIFO wraps."""
    buffer = ReplayBuffer(capacity, (3 * STACK, SIDE, SIDE), (2,), STACK, nstep=3, seed=0)
    if mirrored:
        buffer.store_on(torch.device("cpu"))
    add_episodes(buffer, episodes, seed=0)
    return buffer


def add_episodes(buffer: ReplayBuffer, episodes: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(episodes):
        for t in range(EPISODE + 1):
            kind = 0 if t == 0 else 2 if t == EPISODE else 1
            obs = rng.integers(0, 256, (3 * STACK, SIDE, SIDE), dtype=np.uint8)
            action = rng.uniform(-1, 1, 2).astype(np.float32)
            buffer.add(TimeStep(kind, 0.0 if t == 0 else float(rng.normal()), 1.0, obs, action))


def pairs(buffer: ReplayBuffer, n: int, segment: int, shift: int, seed: int) -> PreferenceStore:
    """`n` pairs of segments inside held episodes, labelled at random, ties included."""
    rng = np.random.default_rng(seed)
    room = [(b + shift, length - segment - 2 * shift) for b, length in buffer.episodes()]
    starts = np.array([b + rng.integers(0, span + 1) for b, span in (room[i] for i in rng.integers(0, len(room), 2 * n))])
    store = PreferenceStore(segment, shift)
    store.add(starts[:n], starts[n:], rng.choice(np.array([0.0, 0.5, 1.0], np.float32), n))
    return store


def ensemble() -> RewardEnsemble:
    torch.manual_seed(0)
    return RewardEnsemble((3 * STACK, SIDE, SIDE), 2, torch.device("cpu"), 2, lr=1e-3, hidden_dim=16,
                          precision="fp32", image_shift=2)


def test_device_windows_are_the_host_windows():
    host, mirrored = filled(False), filled(True)
    assert host.oldest > 0  # the buffer has wrapped: stacks are padded with the oldest frame still held
    starts = np.array([host.oldest, host.oldest + 1, host.episodes()[1][0], host.total - 9])
    for length in (None, 1, 4):
        ask = starts if length is None else starts[:-1]
        expected = host.window(ask, length, "obs", "action")
        got = window(mirrored, ask, length, "obs", "action")
        for e, g in zip(expected, got):
            assert isinstance(g, torch.Tensor)
            np.testing.assert_array_equal(e, g.numpy())
    assert window(host, starts, None, "action")[0] is not None  # no mirror: the host's arrays
    with pytest.raises(DrqPrefError, match="crosses an episode boundary"):
        window(mirrored, np.array([host.episodes()[1][0] - 2]), 5, "obs")  # the buffer's own checks
    with pytest.raises(DrqPrefError, match="reads windows of obs and action"):
        window(mirrored, starts, 2, "true_reward")


def test_one_transfer_of_row_numbers_per_batch_and_window():
    mirrored = filled(True)
    before = mirrored.mirror.staging.turn
    mirrored.sample(16)
    window(mirrored, np.array([mirrored.episodes()[0][0] + 3]), 4, "obs", "action")
    assert mirrored.mirror.staging.turn == before + 2


def test_packed_arrays_come_back_whole_while_the_staging_buffer_is_reused():
    staging = PinnedStaging(torch.device("cpu"), pin=False)
    sent = []
    for n in (6, 6, 9, 3, 9):
        arrays = (np.arange(n * 2, dtype=np.int64).reshape(n, 2), np.full((1, n, 4), n, np.int64), np.arange(n))
        sent.append((arrays, staging.pack(*arrays)))
    for arrays, views in sent:  # a later pack never changed an earlier one's tensors
        for a, v in zip(arrays, views):
            assert v.shape == a.shape and v.dtype == torch.int64
            np.testing.assert_array_equal(a, v.numpy())
    assert max(s["packed torch.int64"].numel() for s in staging.slots) < 2 * 9 * 7  # grown, not one per size


@pytest.mark.parametrize("threshold", [0.5, 0.6])  # every unlabelled pair confident (one pass); a few (two)
def test_reward_training_and_relabelling_from_the_mirror_equal_the_hosts(threshold):
    """The same seeds give the same weights and rewards, bit for bit, whether the frames come from the host or the
    mirror: τ crops with a time shift, DrQ's image shift, ties, and SURF through both of its passes."""
    runs = []
    for mirrored in (False, True):
        buffer = filled(mirrored)
        store, unlabeled = pairs(buffer, 24, 5, 1, seed=1), pairs(buffer, 40, 5, 1, seed=2)
        ssl = SemiSupervised(unlabeled, ratio=2, threshold=threshold, weight=0.5)
        model = ensemble()
        torch.manual_seed(1)
        out = train_reward(model, store, buffer, 3, 8, 2, 1, np.random.default_rng(3), ssl)
        buffer.sample(8)  # the mirror is now in step with the host
        add_episodes(buffer, 1, seed=4)  # an episode the mirror has not seen yet: its relabel syncs it
        count = relabel(model, buffer, start=buffer.committed - 1) + relabel(model, buffer, chunk=50)
        runs.append((out, model, buffer, count))
    (out_h, model_h, host, count_h), (out_m, model_m, mirrored, count_m) = runs
    assert out_m == out_h
    assert out_h.epochs == 3 and 0 < out_h.pseudo_label_share <= 1
    for (name, p), q in zip(model_h.members.state_dict().items(), model_m.members.state_dict().values()):
        assert torch.equal(p, q), name
    assert count_h == count_m > 0
    np.testing.assert_array_equal(host.rewards, mirrored.rewards)
    mirrored.mirror.sync()  # the relabelled column follows at the next batch
    np.testing.assert_array_equal(host.rewards, mirrored.mirror.rewards.numpy())
    index = host.sample_indices(16)
    for key, value in host.transitions(index).items():
        np.testing.assert_array_equal(value, mirrored.batch(index)[key].numpy(), err_msg=key)


def test_reward_training_reads_its_accuracy_once_an_epoch(monkeypatch):
    """The hits of every minibatch and member add up on the device; drq_pref reads them once an epoch (torch's
    Adam reads its own step counters, host tensors, which is no wait for the device)."""
    buffer = filled(True)
    reads = []
    real = torch.Tensor.item

    def item(self):
        if "drq_pref" in sys._getframe(1).f_code.co_filename:
            reads.append(sys._getframe(1).f_code.co_name)
        return real(self)

    monkeypatch.setattr(torch.Tensor, "item", item)
    out = train_reward(ensemble(), pairs(buffer, 20, 5, 1, seed=1), buffer, 4, 8, 2, 1, np.random.default_rng(0))
    assert out.epochs == 4 and reads == ["train_reward"] * 4


def test_a_phase_clock_adds_no_wait_and_the_update_is_billed_its_device_time(monkeypatch):
    """On CUDA the PhaseTimer gets a DeviceClock: no phase waits for the device (the loop timed is the loop run,
    its update's kernels beside the next env step), CUDA events around the update give its device time, read
    only once they have finished (never a wait of their own), or waited for at the run's end."""
    from drq_pref.foundations import timing

    clock = [100.0]
    monkeypatch.setattr(timing, "time", type("Clock", (), {"perf_counter": staticmethod(lambda: clock[0])}))

    class Event:  # a CUDA event's interface; `done` says whether the device has reached it
        made: list = []

        def __init__(self):
            self.done, self.at, self.waited = False, None, False
            Event.made.append(self)

        def record(self):
            self.at = clock[0]

        def query(self):
            return self.done

        def synchronize(self):
            self.waited = self.done = True

        def elapsed_time(self, end):  # ms; the device took 5 s per update
            return 5000.0

    device = timing.DeviceClock()
    device.event = Event
    timer = timing.PhaseTimer(device_clock=device)
    with timer.phase("update"):
        clock[0] += 1.0  # the host's own time: queueing the kernels
    with timer.phase("act"):
        clock[0] += 0.5
    assert timer.last["update"] == 1.0 and timer.last["act"] == 0.5  # no wait added to either
    assert len(Event.made) == 2  # one pair, around the update only
    timer.collect()  # not finished: nothing read, nothing waited for
    assert timer.row()["update_device_s"] == 0.0 and len(device.pending) == 1
    assert not any(e.waited for e in Event.made)
    Event.made[1].done = True
    timer.collect()
    assert timer.row()["update_device_s"] == 5.0 and not device.pending
    with timer.phase("update"):
        clock[0] += 1.0
    state = timer.state_dict()  # a checkpoint: what is still on the device is waited for, not lost to a resume
    assert state["update_device"] == 10.0 and Event.made[-1].waited and state["update"] == 2.0
    resumed = timing.PhaseTimer(device_clock=timing.DeviceClock())
    resumed.load_state_dict(state)
    assert resumed.row()["update_device_s"] == 10.0 and resumed.row()["update_s"] == 2.0
    with timer.phase("update"):
        clock[0] += 1.0
    timer.collect(wait=True)  # the run's end
    assert timer.row()["update_device_s"] == 15.0 and Event.made[-1].waited

