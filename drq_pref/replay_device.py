"""The replay buffer's columns mirrored on the training device, so that an update's batch is gathered there.

On a GPU the host path copies every batch (frames of obs and next_obs, 512 × 9 × 84 × 84 bytes twice) through
pageable memory; here the frames cross once, when they are added, and a batch costs the transfer of its row
numbers. Which rows a batch takes (the RNG, validity, stacking across episode starts) is still decided by
`ReplayBuffer`, so the batches are exactly the host buffer's.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch

STORAGE = ("auto", "host", "device")


def fits_on_device(nbytes: int, device: torch.device, share: float = 0.5) -> bool:
    """`replay_device=auto`: mirror when the columns take at most `share` of the device's free memory."""
    if device.type != "cuda":
        return False  # on a CPU the host buffer already is where updates run
    free, _ = torch.cuda.mem_get_info(device)
    return nbytes <= share * free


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

    @staticmethod
    def columns_nbytes(buffer: Any) -> int:
        return int(buffer.frames.nbytes + buffer.actions.nbytes + buffer.rewards.nbytes + buffer.discounts.nbytes)

    def sync(self) -> None:
        """Copy the rows added since the last batch, and the reward column when it was relabelled."""
        b = self.buffer
        if self.loads != b.loads:  # a restored or rolled-back buffer: everything again
            self.copied, self.rewards_version, self.loads = 0, -1, b.loads
        start = max(self.copied, b.oldest)
        for lo, hi in b.row_ranges(start, b.total):
            for name in ("frames", "actions", "rewards", "discounts"):
                getattr(self, name)[lo:hi].copy_(torch.from_numpy(getattr(b, name)[lo:hi]), non_blocking=True)
        self.copied = b.total
        if self.rewards_version != b.rewards_version:
            self.rewards.copy_(torch.from_numpy(b.rewards), non_blocking=True)
            self.rewards_version = b.rewards_version

    def transitions(self, index: np.ndarray) -> dict[str, torch.Tensor]:
        """`ReplayBuffer.transitions`, gathered on the device: the same n-step sums in the same order."""
        self.sync()
        b = self.buffer
        rows = lambda a: torch.as_tensor(a, device=self.device)  # noqa: E731
        steps = rows(b.nstep_rows(index))
        reward = torch.zeros(len(index), dtype=torch.float32, device=self.device)
        discount = torch.ones(len(index), dtype=torch.float32, device=self.device)
        for i in range(b.nstep):
            reward += discount * self.rewards[steps[:, i]]
            discount *= self.discounts[steps[:, i]] * b.discount
        stacked = lambda at: self.frames[rows(b.stack_indices(at))].reshape(  # noqa: E731
            len(index), -1, *b.frame_shape[1:])
        return {"obs": stacked(index), "action": self.actions[steps[:, 0]], "reward": reward,
                "discount": discount, "next_obs": stacked(index + b.nstep)}

