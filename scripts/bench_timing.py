"""A/B of the phase clocks themselves: the same tiny run with the trainer's timing as it is ("on") and with every
phase clock taken out ("off": the progress display still hears each phase, no clock is read, no CUDA event
recorded), rounds interleaved and the order alternating, frames/s from each run's own wall time (timing.csv's
total_time, no evaluation, no checkpoint; the process's start-up left out). Timing that added waits or work to
the loop would show as off/on above 1.

    python scripts/bench_timing.py --rounds 5 --out docs/results/ab_timing.json
    python scripts/bench_timing.py --rounds 3 -- task=walker_walk num_train_frames=3000   # other settings
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path

# the quick preset's tiny DrQ-v2, longer and with nothing but training in it
RUN = ["preset=quick", "method=drqv2", "num_train_frames=6000", "batch_size=32", "num_eval_episodes=0",
       "checkpoint_every_frames=0", "save_video=false", "progress_bar=false", "replay_buffer_size=10000"]


def untimed() -> None:
    """Every phase clock out: the listener (the progress display) still hears the phase begin."""
    from drq_pref.foundations import timing

    @contextmanager
    def phase(self, name):
        if self.listener is not None:
            self.listener.enter(name)
        yield

    timing.PhaseTimer.phase = phase
    timing.PhaseTimer.collect = lambda self, wait=False: None


def child(variant: str, run_dir: str, overrides: list[str]) -> None:
    if variant == "off":
        untimed()
    from drq_pref.run.compose import compose
    from drq_pref.run.trainer import Trainer

    Trainer(compose([*RUN, *overrides, f"run_dir={run_dir}"])).train()


def frames_per_second(run_dir: Path) -> float:
    from drq_pref.foundations.files import read_rows

    last = read_rows(run_dir / "timing.csv")[-1]
    return int(last["frame"]) / float(last["total_time"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--out", type=Path)
    parser.add_argument("--child", nargs=2, metavar=("VARIANT", "RUN_DIR"), help=argparse.SUPPRESS)
    parser.add_argument("overrides", nargs="*", help="settings for both runs, after --")
    args = parser.parse_args()
    if args.child:
        child(*args.child, args.overrides)
        return
    from drq_pref.foundations.machine import cpu_name

    fps: dict[str, list[float]] = {"on": [], "off": []}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.rounds):
            for variant in (("on", "off") if k % 2 == 0 else ("off", "on")):
                run_dir = Path(tmp) / f"{variant}_{k}"
                subprocess.run([sys.executable, __file__, "--child", variant, str(run_dir), "--", *args.overrides],
                               check=True, capture_output=True, text=True)
                fps[variant].append(frames_per_second(run_dir))
                print(f"round {k + 1} timing {variant}: {fps[variant][-1]:.1f} frames/s", flush=True)
    median = {v: statistics.median(x) for v, x in fps.items()}
    result = {"cpu": cpu_name(), "rounds": args.rounds, "settings": [*RUN, *args.overrides],
              "frames_per_s": fps, "median_frames_per_s": median, "off_over_on": median["off"] / median["on"],
              "spread_on": [min(fps["on"]), max(fps["on"])], "spread_off": [min(fps["off"]), max(fps["off"])]}
    print(json.dumps({k: result[k] for k in ("cpu", "median_frames_per_s", "off_over_on")}))
    if args.out:
        args.out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
