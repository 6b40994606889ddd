"""Stopping on a signal without losing the run: SIGTERM (what SLURM and most schedulers send before they
pre-empt or time out a job), SIGUSR1 (what `sbatch --signal` is usually set to) and SIGUSR2 (what submitit
asks SLURM for) ask the trainer to stop at the next step boundary, where it writes a checkpoint, flushes its
logs and exits with status 143.

A handler that was there before (submitit's, which requeues the job) gets the signal after the checkpoint is
written, so a pre-empted sweep job comes back and resumes from it.

A feedback session or a checkpoint write under way when the signal arrives is finished first, so no session is
cut in half and no label asked for is lost.
"""
from __future__ import annotations

import signal
import threading
from types import FrameType, TracebackType

STOP_SIGNALS = (signal.SIGTERM, signal.SIGUSR1, signal.SIGUSR2)
EXIT_STATUS = 128 + signal.SIGTERM  # 143: the shell's status for "terminated", also for SIGUSR1 here


class RunStopped(Exception):
    """Raised by the trainer after it checkpointed on a stop signal."""

    def __init__(self, signum: int, frame: int, checkpointed: bool = True):
        self.signum, self.frame = signum, frame
        then = ("checkpoint written, continue with the same command and resume=true" if checkpointed
                else "no checkpoint written (checkpoint_every_frames=0), so it cannot be resumed")
        super().__init__(f"stopped by {signal.Signals(signum).name} at frame {frame}; {then}")


class StoppedWhileStarting(BaseException):
    """A stop signal before the training loop listened for it: nothing half-written, one line, status 143.
    A BaseException, as KeyboardInterrupt is, so no `except Exception` on the way reads it as a failure."""

    def __init__(self, signum: int):
        self.signum = signum
        super().__init__(f"stopped by {signal.Signals(signum).name} while starting, before training; the run "
                         f"directory is as its last checkpoint left it")


_STARTING_STOPS: list[int] = []  # stop signals that arrived while starting, in case one's exception was lost


def _stop_while_starting(signum: int, frame: FrameType | None) -> None:
    _STARTING_STOPS.append(signum)
    raise StoppedWhileStarting(signum)


def stop_cleanly_while_starting() -> None:
    """From the entry point on, a stop signal ends the process through Python (files closed, a log being
    rewritten finished by its rename), not by the default action; a scheduler's own handler is left alone."""
    for sig in STOP_SIGNALS:
        if signal.getsignal(sig) is signal.SIG_DFL:
            signal.signal(sig, _stop_while_starting)


class LabellingStopped(Exception):
    """A stop signal arrived while people were labelling: their answers so far are in the label store, and the
    checkpoint written as the session began is where a resume picks the session up again."""


class EvaluationStopped(Exception):
    """A stop signal arrived during a periodic evaluation (ten episodes at paper render quality take minutes on a
    CPU, more than a scheduler's grace period): it is abandoned, its env's random stream put back where it began,
    and a resume plays it again whole."""


class StopRequests:
    """While active, records the first stop signal instead of dying on it."""

    def __init__(self, signals: tuple[int, ...] = STOP_SIGNALS):
        self.signals = signals
        self.signum: int | None = None
        self._previous: dict[int, object] = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.signum is None:
            self.signum = signum

    def __enter__(self) -> "StopRequests":
        if _STARTING_STOPS:
            # a stop that came while starting and whose exception something swallowed (CPython can, when the
            # signal lands while a module is being compiled): it still stops the run, before any training
            raise StoppedWhileStarting(_STARTING_STOPS[0])
        if threading.current_thread() is threading.main_thread():  # handlers can only be set there
            for sig in self.signals:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        for sig, previous in self._previous.items():
            if previous is not None:  # None: a handler set outside Python, which cannot be put back
                signal.signal(sig, previous)
        chained = self._previous.get(self.signum) if self.signum is not None and exc_type is None else None
        self._previous.clear()
        if callable(chained) and chained is not _stop_while_starting:  # submitit's requeue, now that the
            # checkpoint is on disk
            chained(self.signum, None)
