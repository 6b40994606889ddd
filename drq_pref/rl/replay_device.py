"""The replay buffer's columns mirrored on the training device, so that an update's batch is gathered there.

On a GPU the host path copies every batch (frames of obs and next_obs, 512 × 9 × 84 × 84 bytes twice) through
pageable memory; here the frames cross once, when they are added, and a batch costs the transfer of its row
numbers. Which rows a batch takes (the RNG, validity, stacking across episode starts) is still decided by
`ReplayBuffer`, so the batches are exactly the host buffer's.

The row numbers cross in one page-locked, non-blocking copy (`PinnedStaging.pack`), so gathering a batch does
not wait for the updates queued on the GPU before it (a blocking copy waits for all of them). Reward learning
reads its windows here too (`window`): the frames it trains on and relabels from are already on the device.
New rows (one a step, a few tens of KB) and a relabelled reward column cross the same way, through page-locked
sets of their own, in chunks (a resume's refill of a whole buffer stages 1024 rows at a time): a copy from pageable
memory may wait for the stream's queued work, which would take from the loop the overlap of an update with the
next environment step. What waits is counted: `PinnedStaging.waits`, in the device check's syncs per update.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch

from drq_pref.foundations.errors import DrqPrefError
from drq_pref.rl.staging import PinnedStaging

ROWS_AT_ONCE = 1024  # rows staged in one copy: 21 MB of 84-pixel frames, so two sets stay small


def fits_on_device(nbytes: int, device: torch.device, share: float = 0.5) -> bool:
    """`replay_device=auto`: mirror when the columns take at most `share` of the device's free memory."""
    if device.type != "cuda":
        return False  # on a CPU the host buffer already is where updates run
    free, _ = torch.cuda.mem_get_info(device)
    return nbytes <= share * free


def window(buffer: Any, starts: Any, length: int | None, *fields: str) -> tuple[Any, ...]:
    """`buffer.window(...)` of 'obs' and 'action', read from its mirror when it has one (tensors on the training
    device), else the host's arrays: reward training and relabelling read the frames where they already are."""
    source = buffer if buffer.mirror is None else buffer.mirror
    return source.window(starts, length, *fields)


class DeviceReplay:
    def __init__(self, buffer: Any, device: torch.device):
        self.buffer, self.device = buffer, device
        cap = buffer.capacity
        self.frames = torch.zeros((cap, *buffer.frame_shape), dtype=torch.uint8, device=device)
        self.actions = torch.zeros((cap, *buffer.actions.shape[1:]), dtype=torch.float32, device=device)
        self.rewards = torch.zeros(cap, dtype=torch.float32, device=device)
        self.discounts = torch.zeros(cap, dtype=torch.float32, device=device)
        self.copied = 0  # absolute index up to which rows are on the device
        self.rewards_version = -1
        self.loads = 0
        # a batch's row numbers are a few KB: a few sets, so the host may gather some updates ahead of the GPU
        self.staging = PinnedStaging(device, slots=4)
        self.row_staging = PinnedStaging(device, slots=2)  # new rows and reward columns, ROWS_AT_ONCE at most

    @staticmethod
    def columns_nbytes(buffer: Any) -> int:
        return int(buffer.frames.nbytes + buffer.actions.nbytes + buffer.rewards.nbytes + buffer.discounts.nbytes)

    def sync_rows(self) -> None:
        """Copy the rows added since the last read (frames, actions and discounts never change once added)."""
        b = self.buffer
        if self.loads != b.loads:  # a restored or rolled-back buffer: everything again
            self.copied, self.rewards_version, self.loads = 0, -1, b.loads
        start = max(self.copied, b.oldest)
        for first, end in b.row_ranges(start, b.total):
            for lo in range(first, end, ROWS_AT_ONCE):
                hi = min(lo + ROWS_AT_ONCE, end)
                (frames,) = self.row_staging.pack(b.frames[lo:hi])
                self.frames[lo:hi].copy_(frames)
                actions, rewards, discounts = self.row_staging.pack(b.actions[lo:hi], b.rewards[lo:hi],
                                                                    b.discounts[lo:hi])
                self.actions[lo:hi].copy_(actions)
                self.rewards[lo:hi].copy_(rewards)
                self.discounts[lo:hi].copy_(discounts)
        self.copied = b.total

    def sync(self) -> None:
        """Copy the rows added since the last batch, and the reward column when it was relabelled."""
        self.sync_rows()
        b = self.buffer
        if self.rewards_version != b.rewards_version:
            for lo in range(0, b.capacity, 64 * ROWS_AT_ONCE):  # 256 kB a copy
                (rewards,) = self.row_staging.pack(b.rewards[lo:lo + 64 * ROWS_AT_ONCE])
                self.rewards[lo:lo + 64 * ROWS_AT_ONCE].copy_(rewards)
            self.rewards_version = b.rewards_version

    def transitions(self, index: np.ndarray) -> dict[str, torch.Tensor]:
        """`ReplayBuffer.transitions`, gathered on the device: the same n-step sums in the same order. The n-step
        rows and the stack rows of obs and next_obs cross together, in one transfer."""
        self.sync()
        b = self.buffer
        index = np.asarray(index, np.int64)
        steps, now, later = self.staging.pack(b.nstep_rows(index), b.stack_indices(index),
                                              b.stack_indices(index + b.nstep))
        reward = torch.zeros(len(index), dtype=torch.float32, device=self.device)
        discount = torch.ones(len(index), dtype=torch.float32, device=self.device)
        for i in range(b.nstep):
            reward += discount * self.rewards[steps[:, i]]
            discount *= self.discounts[steps[:, i]] * b.discount
        stacked = lambda rows: self.frames[rows].reshape(len(index), -1, *b.frame_shape[1:])  # noqa: E731
        return {"obs": stacked(now), "action": self.actions[steps[:, 0]], "reward": reward,
                "discount": discount, "next_obs": stacked(later)}

    def window(self, starts: Any, length: int | None, *fields: str) -> tuple[torch.Tensor, ...]:
        """`ReplayBuffer.window` of 'obs' and 'action', gathered here: the rows the buffer's own `window_index`
        and `stack_indices` give (its checks included), sent in one transfer. Rewards are not read: a relabel
        changes them chunk by chunk, and the column follows at the next batch (`rewards_version`)."""
        unknown = [f for f in fields if f not in ("obs", "action")]
        if unknown:
            raise DrqPrefError(f"the device mirror reads windows of obs and action, not {unknown[0]!r}")
        b = self.buffer
        index, rows = b.window_index(starts, length)
        self.sync_rows()  # the steps of the episode just ended, before its relabel
        stack, rows = self.staging.pack(b.stack_indices(index), rows)
        columns = {"obs": lambda: self.frames[stack].reshape(*index.shape, -1, *b.frame_shape[1:]),
                   "action": lambda: self.actions[rows]}
        return tuple(columns[field]() for field in fields)
