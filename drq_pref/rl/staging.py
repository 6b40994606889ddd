"""Host arrays to a GPU without the host waiting: gathered into page-locked staging buffers and copied without
blocking. The host path's batches (`replay_device=host`, or a buffer too large to mirror) go this way, so the host
is free to gather the next batch (the next update of a step's replay ratio, a first-session burst) while the GPU
trains on this one; so do the row numbers the device mirror gathers by, and reward training's crop masks and
targets.

A copy from pageable memory makes the host wait for it; from page-locked memory it is queued on the stream
like a kernel. Sets of buffers are used in turn, and a set is refilled only once the copy that last read it
has finished (its CUDA event), so a queued copy never reads a half-overwritten batch; each time that means a
wait, `waits` counts it (torch's sync debug mode does not see an event's wait).
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch


class PinnedStaging:
    def __init__(self, device: torch.device, slots: int = 2, pin: bool | None = None):
        """`pin=False` (a CPU, the tests) keeps the same rotation and copies through ordinary memory."""
        self.device = torch.device(device)
        self.pin = self.device.type == "cuda" if pin is None else pin
        self.slots: list[dict[str, torch.Tensor]] = [{} for _ in range(slots)]
        self.events: list[Any] = [None] * slots
        self.turn = 0
        self.waits = 0  # host waits: a set whose last copy had not finished when it was wanted again

    def _buffer(self, slot: dict[str, torch.Tensor], key: str, value: np.ndarray) -> torch.Tensor:
        dtype = torch.from_numpy(value[:0]).dtype
        buffer = slot.get(key)
        if buffer is None or buffer.shape != value.shape or buffer.dtype != dtype:
            buffer = slot[key] = torch.empty(value.shape, dtype=dtype, pin_memory=self.pin)
        return buffer

    def _next_slot(self) -> int:
        k = self.turn % len(self.slots)
        self.turn += 1
        if self.events[k] is not None and not self.events[k].query():
            self.waits += 1
            self.events[k].synchronize()  # the copy that last read this set is done: it may be refilled
        return k

    def _sent(self, k: int) -> None:
        if self.device.type == "cuda":
            self.events[k] = torch.cuda.Event()
            self.events[k].record()

    def to_device(self, batch: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        k = self._next_slot()
        out = {}
        for key, value in batch.items():
            buffer = self._buffer(self.slots[k], key, np.asarray(value))
            buffer.numpy()[...] = value
            out[key] = buffer.to(self.device, non_blocking=self.pin, copy=True)
        self._sent(k)
        return out

    def pack(self, *arrays: np.ndarray) -> list[torch.Tensor]:
        """Arrays of one dtype (the first's) in one transfer: written one after another into a flat staging
        buffer, copied once, and handed back as views of the one device tensor, each shaped as given. The buffer
        only grows, so a short last minibatch reuses it rather than page-locking memory again."""
        arrays = [np.asarray(a) for a in arrays]
        dtype = torch.from_numpy(np.empty(0, arrays[0].dtype)).dtype
        total = sum(a.size for a in arrays)
        k = self._next_slot()
        key = f"packed {dtype}"
        buffer = self.slots[k].get(key)
        if buffer is None or buffer.numel() < total:
            size = max(total, 2 * buffer.numel() if buffer is not None else 0)
            buffer = self.slots[k][key] = torch.empty(size, dtype=dtype, pin_memory=self.pin)
        host, at = buffer.numpy(), 0
        for a in arrays:
            host[at:at + a.size] = a.ravel()
            at += a.size
        sent = buffer[:total].to(self.device, non_blocking=self.pin, copy=True)
        self._sent(k)
        views, at = [], 0
        for a in arrays:
            views.append(sent[at:at + a.size].view(a.shape))
            at += a.size
        return views
