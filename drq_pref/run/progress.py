"""What a run is doing, for the person watching it: which phase, how far it has come, and how long the rest
will take.

A run spends long stretches outside its training steps (an evaluation at paper render quality, a feedback
session's reward training): a bar counting frames alone sits frozen through them. So the label names the phase
(fed by the run's `PhaseTimer`, which already brackets every phase), the frames/s figure counts training time
only, and the time left comes from the cost model (`cost_estimate.py`), not from the frame rate.

In a terminal: one tqdm bar. Elsewhere (SLURM logs, `nohup`): plain lines, one at each phase change and at most
one a minute within a phase, never a carriage return.
"""
from __future__ import annotations

import sys
import time
from typing import Any, TextIO

from drq_pref.rl.phases import SEED, UNSUPERVISED, Timeline

# the timer's phases as a person reads them; the steps of training share one label
LABELS = {"eval": "evaluation", "sampling": "sampling", "labelling": "labelling", "reward_train": "reward training",
          "relabel": "relabelling", "reset": "reset", "checkpoint": "checkpoint"}
TRAINING = ("env", "act", "update", "unsupervised", "reward_inference")
STEP_LABELS = {SEED: "seed frames", UNSUPERVISED: "unsupervised pre-training"}
PLAIN_INTERVAL_S = 60.0


def duration(seconds: float) -> str:
    """3h05m, 12m, 40s: what a person planning their day reads."""
    seconds = max(seconds, 0.0)
    if seconds >= 3600:
        return f"{int(seconds // 3600)}h{int(seconds % 3600 // 60):02d}m"
    return f"{int(seconds // 60)}m" if seconds >= 60 else f"{int(seconds)}s"


def guarantees(env: Any) -> str:
    """What the environment lets a run promise: a MuJoCo simulator's states re-render people's clips at their size
    and replay the episode under way on a resume; any other environment offers neither."""
    if getattr(env, "rerenders", True) and getattr(env, "exact_resume", True):
        return "simulator states kept: clips re-render, a resume is exact"
    return "no simulator states: clips from the stored frames, a resume begins a new episode"


def opening_line(cfg: Any, run_dir: Any, device: Any, device_name: str, precision: str, renderer: str,
                 estimate: tuple[float, float, str] | None, frame: int, env: Any = None) -> str:
    """Before any work: what runs, where, drawn by what, what it can promise, and for about how long."""
    line = (f"drq-pref-train: {cfg.task_name} · {cfg.method.name} · seed {cfg.seed} · run_dir {run_dir} · "
            f"{device} ({device_name}), {precision} · renderer {renderer} · {guarantees(env)}")
    if estimate is None:
        return line + " · time: estimated once this run has measured its own steps"
    whole, left, basis = estimate
    span = f"about {duration(left)} left of {duration(whole)}" if frame else f"about {duration(whole)}"
    return line + f" · whole run {span} (estimate {basis}; refined as it measures its own)"


def announce(progress: "Progress", estimate: Any, cfg: Any, run_dir: Any, device: Any, precision: str, frame: int,
             env: Any = None) -> str:
    """The opening line, from the run's estimate (`cost_estimate.RunEstimate`) and the device and renderer it
    runs on; the bar's time left starts there."""
    from drq_pref.envs.rendering import gl_strings
    from drq_pref.foundations.machine import device_name

    found = estimate.opening(frame)
    if found is not None:
        progress.estimate(found[1])
    return opening_line(cfg, run_dir, device, device_name(device), precision, gl_strings().get("renderer", "unknown"),
                        found, frame, env)


class Progress:
    """`enter(phase)` comes from the timer; `section` and `detail` from the parts that know more (the feedback
    session's number, the evaluation's episode, the reward training's epoch)."""

    def __init__(self, timeline: Timeline, frame: int, labeller: str, enabled: bool = True,
                 stream: TextIO | None = None, plain: bool | None = None, interval: float = PLAIN_INTERVAL_S):
        """`timeline`: the run's phases (rl/phases.py), which name a training step's label."""
        self.timeline, self.total, self.frame, self.first_frame = timeline, timeline.last_frame, frame, frame
        self.labeller, self.enabled, self.interval = labeller, enabled, interval
        self.stream = stream or sys.stderr
        self.plain = (not self.stream.isatty()) if plain is None else plain
        self.section_text: str | None = None
        self.label, self.detail_text = "", ""
        self.training_s = 0.0  # time in training steps only: what frames/s divides by
        self.left_s: float | None = None
        self.eval_return: float | None = None
        self.last_line = self.figures_at = -float("inf")
        self.bar: Any = None
        if enabled and not self.plain:
            from tqdm import tqdm

            self.bar = tqdm(total=self.total, initial=frame, unit="frame", unit_scale=True, dynamic_ncols=True,
                            mininterval=2.0, file=self.stream,
                            bar_format="{desc} {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]")

    # ------------------------------------------------------------------ fed by the run
    def enter(self, phase: str) -> None:
        if phase in TRAINING:
            label = STEP_LABELS.get(self.timeline.phase(self.frame), "training")
        else:
            label = LABELS.get(phase, phase)
            if phase == "labelling":
                label += f" ({self.labeller})"
            if self.section_text and phase != "checkpoint":
                label = f"{self.section_text}: {label}"
        if label != self.label:
            self.label, self.detail_text = label, ""
            self._show(changed=True)

    def leave(self, phase: str, seconds: float) -> None:
        if phase in TRAINING:
            self.training_s += seconds

    def section(self, text: str | None) -> None:
        """A span of phases that belong together ("feedback session 3"); None ends it."""
        self.section_text = text

    def detail(self, text: str) -> None:
        """Where the phase stands ("episode 2 of 10"): shown at once in a terminal, in plain lines at most once
        a minute."""
        self.detail_text = text
        self._show(changed=False)

    def advance(self, frame: int) -> None:
        """Every step: cheap unless a line or the bar's figures are due (at most one a second)."""
        self.frame = frame
        if self.bar is not None:
            now = time.monotonic()
            if now - self.figures_at >= 1.0:
                self.figures_at = now
                self.bar.set_postfix_str(self._figures(), refresh=False)
            self.bar.update(frame - self.bar.n)
        elif self.plain and self.enabled and time.monotonic() - self.last_line >= self.interval:
            self._show(changed=False)

    def estimate(self, left_s: float | None) -> None:
        self.left_s = left_s

    def refine(self, estimate: Any, frame: int, updates: int) -> None:
        """The time left from the run's own measured costs, when the estimate has a new figure."""
        left = estimate.refined(frame, updates) if self.enabled else None
        if left is not None:
            self.left_s = left

    def evaluated(self, episode_return: float) -> None:
        self.eval_return = episode_return

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()

    # ------------------------------------------------------------------ shown
    def fps(self) -> float | None:
        trained = self.frame - self.first_frame
        return trained / self.training_s if self.training_s > 0 and trained > 0 else None

    def _figures(self) -> str:
        fps, parts = self.fps(), []
        if self.timeline.in_unsupervised(self.frame):
            line = self.timeline
            parts.append(f"{self.frame - line.seed_frames:,} of {line.unsup_frames:,} unsupervised frames")
        if fps is not None:
            parts.append(f"{fps:.1f} frame/s training")
        if self.left_s is not None:
            parts.append(f"about {duration(self.left_s)} left (estimate)")
        if self.eval_return is not None:
            parts.append(f"last eval return {self.eval_return:.1f}")
        return ", " + " · ".join(parts) if parts else ""

    def _show(self, changed: bool) -> None:
        if not self.enabled:
            return
        text = self.label + (f": {self.detail_text}" if self.detail_text else "")
        if self.bar is not None:
            self.bar.set_description_str(text, refresh=False)
            self.bar.set_postfix_str(self._figures(), refresh=False)
            if changed or self.detail_text:
                self.bar.refresh()
            return
        now = time.monotonic()
        if changed or now - self.last_line >= self.interval:
            self.last_line = now
            done = f"frame {self.frame:,} of {self.total:,}"
            print(f"drq-pref-train: {done} · {text}{self._figures().replace(', ', ' · ', 1)}", file=self.stream,
                  flush=True)
