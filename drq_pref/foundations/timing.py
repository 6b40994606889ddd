"""Where a run's wall-clock time goes, phase by phase (the raw material of the paper's Table 15).

On a GPU, work is queued: an update phase returns with its kernels still running (its metrics are read in
batches, `update_metrics.py`), and unsynchronised its time would be billed to the next phase that waits for the
device (`act`). So on CUDA every phase ends with one `torch.cuda.synchronize()` before its clock stops: each
phase is charged its own device work. On a CPU there is nothing queued and nothing to wait for.
"""
from __future__ import annotations

import time
from contextlib import contextmanager
from typing import Any, Callable, Iterator

PHASES = ("env", "act", "update", "eval", "reward_inference", "sampling", "labelling", "reset", "reward_train",
          "relabel", "checkpoint")


class PhaseTimer:
    """`listener` (the run's `Progress`) hears each phase begin and end: every part that times a phase
    thereby tells the person watching what the run is doing, with no second set of calls."""

    def __init__(self, sync: Callable[[], None] | None = None, listener: Any = None) -> None:
        self.sync = sync  # waits for the device's queued work (CUDA); None on a CPU
        self.seconds = dict.fromkeys(PHASES, 0.0)  # cumulative over the run, resumes included
        self.last = dict.fromkeys(PHASES, 0.0)  # the latest timing of each phase
        self.listener = listener

    @contextmanager
    def phase(self, name: str) -> Iterator[None]:
        if self.listener is not None:
            self.listener.enter(name)
        start = time.perf_counter()
        try:
            yield
        finally:
            if self.sync is not None:
                self.sync()
            self.last[name] = time.perf_counter() - start
            self.seconds[name] += self.last[name]
            if self.listener is not None:
                self.listener.leave(name, self.last[name])

    @contextmanager
    def section(self, text: str) -> Iterator[None]:
        """Phases that belong together, e.g. one feedback session's."""
        if self.listener is not None:
            self.listener.section(text)
        try:
            yield
        finally:
            if self.listener is not None:
                self.listener.section(None)

    def detail(self, text: str) -> None:
        """Where the phase under way stands (an evaluation's episode, a reward training's epoch)."""
        if self.listener is not None:
            self.listener.detail(text)

    def row(self) -> dict[str, float]:
        return {f"{name}_s": value for name, value in self.seconds.items()}

    def state_dict(self) -> dict[str, float]:
        return dict(self.seconds)

    def load_state_dict(self, state: dict[str, float]) -> None:
        self.seconds.update(state)


TIMING_FIELDS = ("frame", "step", "updates", "total_time", *(f"{name}_s" for name in PHASES))
