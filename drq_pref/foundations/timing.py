"""Where a run's wall-clock time goes, phase by phase (the raw material of the paper's Table 15).

A phase's clock is the host's: it adds no wait for the device. On a GPU work is queued: an update phase returns
with its kernels still running, and the next step's environment step runs beside them on the CPU, as in the
official loop; the host waits only where it reads the device anyway (`act`'s action, the metrics read every few
updates). A clock that synchronised after every phase would charge each phase its own kernels, but it would time
a loop without that overlap, which is not the loop users run. So the device's own time of a phase (the update)
comes from CUDA events recorded around it, and read where the metrics are read, when they have finished
(`DeviceClock`): timing.csv then holds both what the host spent in each phase and what the device spent in the
update (`update_device_s`), and the cost model (`run/cost_model.py`) bills the update its device time. On a CPU
nothing is queued and the two are one.
"""
from __future__ import annotations

import time
from contextlib import contextmanager
from typing import Any, Iterator

PHASES = ("env", "act", "update", "unsupervised", "eval", "reward_inference", "sampling", "labelling", "reset", "reward_train",
          "relabel", "checkpoint")
DEVICE_PHASES = ("update",)  # the phases whose device time is kept too, as <phase>_device_s


class DeviceClock:
    """CUDA events around each device phase, summed once they have finished: never a wait of its own."""

    def __init__(self) -> None:
        import torch

        self.event = lambda: torch.cuda.Event(enable_timing=True)
        self.pending: list[tuple[str, Any, Any]] = []
        self.seconds = dict.fromkeys(DEVICE_PHASES, 0.0)

    def start(self) -> Any:
        event = self.event()
        event.record()
        return event

    def stop(self, name: str, start: Any) -> None:
        end = self.event()
        end.record()
        self.pending.append((name, start, end))

    def collect(self, wait: bool = False) -> None:
        """Add the finished phases' device time; `wait` (the run's end) waits for the rest. Events on one stream
        finish in order, so the first unfinished one ends the pass."""
        for k, (name, start, end) in enumerate(self.pending):
            if wait:
                end.synchronize()
            elif not end.query():
                self.pending = self.pending[k:]
                return
            self.seconds[name] += start.elapsed_time(end) / 1e3
        self.pending = []


class PhaseTimer:
    """`listener` (the run's `Progress`) hears each phase begin and end: every part that times a phase
    thereby tells the person watching what the run is doing, with no second set of calls."""

    def __init__(self, device_clock: DeviceClock | None = None, listener: Any = None) -> None:
        self.device_clock = device_clock  # a GPU run's; None on a CPU
        self.seconds = dict.fromkeys(PHASES, 0.0)  # cumulative over the run, resumes included (host time)
        self.device_seconds = dict.fromkeys(DEVICE_PHASES, 0.0)  # before this process's clock (a resume's)
        self.last = dict.fromkeys(PHASES, 0.0)  # the latest timing of each phase
        self.listener = listener

    @contextmanager
    def phase(self, name: str) -> Iterator[None]:
        if self.listener is not None:
            self.listener.enter(name)
        on_device = self.device_clock is not None and name in DEVICE_PHASES
        device_start = self.device_clock.start() if on_device else None
        start = time.perf_counter()
        try:
            yield
        finally:
            if on_device:
                self.device_clock.stop(name, device_start)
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

    def collect(self, wait: bool = False) -> None:
        """The device time of the phases that have finished (where the run reads the device anyway)."""
        if self.device_clock is not None:
            self.device_clock.collect(wait)

    def device_total(self, name: str) -> float:
        """A phase's device time so far; on a CPU its host time (nothing is queued)."""
        if self.device_clock is None:
            return self.seconds[name]
        return self.device_seconds[name] + self.device_clock.seconds[name]

    def row(self) -> dict[str, float]:
        return {**{f"{name}_s": value for name, value in self.seconds.items()},
                **{f"{name}_device_s": self.device_total(name) for name in DEVICE_PHASES}}

    def state_dict(self) -> dict[str, float]:
        """A checkpoint's: every phase's device time, the ones still on the device waited for (a checkpoint
        has just read the metrics, so little is left), or a resumed run would lose them."""
        self.collect(wait=True)
        return {**self.seconds, **{f"{name}_device": self.device_total(name) for name in DEVICE_PHASES}}

    def load_state_dict(self, state: dict[str, float]) -> None:
        self.seconds.update({name: state[name] for name in PHASES if name in state})
        for name in DEVICE_PHASES:  # a checkpoint from before the device clock: its host time is the best known
            self.device_seconds[name] = state.get(f"{name}_device", state.get(name, 0.0))
        if self.device_clock is not None:
            self.device_clock.seconds = dict.fromkeys(DEVICE_PHASES, 0.0)
            self.device_clock.pending = []


DEVICE_FIELDS = tuple(f"{name}_device_s" for name in DEVICE_PHASES)  # not phases of their own: the cost model
TIMING_FIELDS = ("frame", "step", "updates", "total_time", *(f"{name}_s" for name in PHASES), *DEVICE_FIELDS)
