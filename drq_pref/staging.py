"""Host-path batches to a GPU (`replay_device=host`, or a buffer too large to mirror): gathered into page-locked
staging buffers and copied without blocking, so the host is free to gather the next batch (the next update of a
step's replay ratio, a first-session burst) while the GPU trains on this one.

A copy from pageable memory makes the host wait for it; from page-locked memory it is queued on the stream
like a kernel. Two sets of buffers are used in turn, and a set is refilled only once the copy that last read it
has finished (its CUDA event), so a queued copy never reads a half-overwritten batch.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch


class PinnedStaging:
    def __init__(self, device: torch.device, slots: int = 2, pin: bool | None = None):
        """`pin=False` (a CPU, the tests) keeps the same rotation and copies through ordinary memory."""
        self.device = device
        self.pin = device.type == "cuda" if pin is None else pin
        self.slots: list[dict[str, torch.Tensor]] = [{} for _ in range(slots)]
        self.events: list[Any] = [None] * slots
        self.turn = 0

    def _buffer(self, slot: dict[str, torch.Tensor], key: str, value: np.ndarray) -> torch.Tensor:
        dtype = torch.from_numpy(value[:0]).dtype
        buffer = slot.get(key)
        if buffer is None or buffer.shape != value.shape or buffer.dtype != dtype:
            buffer = slot[key] = torch.empty(value.shape, dtype=dtype, pin_memory=self.pin)
        return buffer

    def to_device(self, batch: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        k = self.turn % len(self.slots)
        self.turn += 1
        if self.events[k] is not None:
            self.events[k].synchronize()  # the copy that last read this set is done: it may be refilled
        out = {}
        for key, value in batch.items():
            buffer = self._buffer(self.slots[k], key, np.asarray(value))
            buffer.numpy()[...] = value
            out[key] = buffer.to(self.device, non_blocking=self.pin, copy=True)
        if self.device.type == "cuda":
            self.events[k] = torch.cuda.Event()
            self.events[k].record()
        return out
