"""Agent update metrics kept where the update ran, and read in one transfer every few updates.

On a GPU each `.item()` is a host sync that leaves the device idle; DrQ-v2 reads seven numbers an update. Here an
update's metrics stay on the device as 0-dim tensors, and the loop reads every pending update's at once: every
`every` updates, and whenever it needs them (an episode's end, a feedback session, a checkpoint). The divergence
guard and CER's Q_max still see each update, with the frame it ran at.
"""
from __future__ import annotations

from typing import Iterator

import torch


class PendingMetrics:
    def __init__(self, every: int):
        self.every = every
        self._pending: list[tuple[int, dict[str, torch.Tensor]]] = []

    def add(self, metrics: dict[str, torch.Tensor], frame: int) -> bool:
        """Hold one update's metrics; True when `every` updates are pending (time to read)."""
        self._pending.append((frame, metrics))
        return len(self._pending) >= self.every

    def __len__(self) -> int:
        return len(self._pending)

    def read(self) -> Iterator[tuple[int, dict[str, float]]]:
        """(frame, metrics as floats) of each pending update, oldest first, from one device-to-host copy."""
        pending, self._pending = self._pending, []
        if not pending:
            return iter(())
        keys = list(pending[0][1])
        values = torch.stack([torch.stack([m[k].float() for k in keys]) for _, m in pending]).tolist()
        return ((frame, dict(zip(keys, row))) for (frame, _), row in zip(pending, values))
