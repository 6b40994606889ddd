"""`drq-pref-wallclock`: time every method on every task for a short run, project the full budget, and set
the result beside the paper's Table 15.

    drq-pref-wallclock --frames 8000 --tasks walker_walk --methods drqv2 policer --out runs/wallclock \\
        -- precision=bf16 render_quality=fast
"""
from __future__ import annotations

import argparse
import csv
import signal
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

from drq_pref.foundations.errors import DrqPrefError, exit_with_error
from drq_pref.foundations.files import read_rows
from drq_pref.foundations.text import for_markdown
from drq_pref.run.methods import METHODS
from drq_pref.run.run_info import read_info
from drq_pref.run.cost_model import PHASES
from drq_pref.foundations.preemption import EXIT_STATUS

TASKS = ("walker_walk", "cheetah_run", "window_open")


def composed(task: str, method: str, overrides: list[str]) -> Any:
    from drq_pref.run.compose import compose

    return compose([f"task={task}", f"method={method}", *overrides])


# What the cost model reads of a run: a few kB, against the checkpoint's hundreds of MB. A copy of these files
# (`--records`) is a run as far as `--table-only` is concerned, so a table can be redrawn from a clean clone.
RECORD_FILES = ("run_info.json", "timing.csv", "train.csv", "eval.csv", "feedback.csv")


def finished(run_dir: Path, frames: int) -> bool:
    """timing.csv's last row comes after the run's final evaluation; a stopped run's last row is short of it."""
    timing = run_dir / "timing.csv"
    if not timing.exists() or not (run_dir / "run_info.json").exists():
        return False
    rows = read_rows(timing)
    try:
        return bool(rows) and int(rows[-1]["frame"]) >= frames
    except (KeyError, TypeError, ValueError):
        raise DrqPrefError(f"{timing}: its last row has no frame count ({rows[-1].get('frame')!r})") from None


RECORD_BYTES = 64 << 20  # a short run's logs are a few kB


def keep_record(run_dir: Path, records: Path, task: str, method: str) -> None:
    """A finished run's record copied to RECORDS/TASK/METHOD: read as a regular file of its own, written inside
    RECORDS, never through a link there."""
    from drq_pref.foundations.folder import Folder

    source = Folder.open(run_dir, what="run directory")
    with Folder.open(records, create=True, what="--records").sub(task, create=True).sub(method, create=True) as dest:
        for name in RECORD_FILES:
            if source.expect(name):
                dest.write(name, source.read_bytes(name, RECORD_BYTES))
    source.close()


class RunWasStopped(DrqPrefError):
    """A training run of the table ended on a stop signal (it checkpointed)."""


class Stops:
    """This process's stop signals (SIGTERM from `timeout` or a scheduler, SIGUSR1): passed on to the training
    run under way, and remembered, so that no run starts after one."""

    SIGNALS = (signal.SIGTERM, signal.SIGUSR1)

    def __init__(self) -> None:
        self.signum: int | None = None
        self.child: subprocess.Popen | None = None

    def handle(self, signum: int, _frame: object) -> None:
        if self.signum is None:
            self.signum = signum
        if self.child is not None and self.child.poll() is None:
            self.child.send_signal(signum)

    @contextmanager
    def listening(self) -> Iterator[None]:
        before = {s: signal.signal(s, self.handle) for s in self.SIGNALS}
        try:
            yield
        finally:
            for s, handler in before.items():
                signal.signal(s, handler)


STOPS = Stops()


def run_forwarding_stops(cmd: list[str]) -> subprocess.CompletedProcess:
    """The training run as a child that gets this process's stop signals: it checkpoints and ends, rather than
    training on, orphaned, beside whatever runs next."""
    with STOPS.listening():
        proc = subprocess.Popen(cmd, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        STOPS.child = proc
        if STOPS.signum is not None:  # the stop came as the run was launched
            proc.send_signal(STOPS.signum)
        try:
            stdout, stderr = proc.communicate()
        finally:
            STOPS.child = None
    return subprocess.CompletedProcess(cmd, proc.returncode, stdout, stderr)


def run_one(out: Path, task: str, method: str, frames: int, overrides: list[str]) -> Path:
    from drq_pref.foundations.folder import Folder

    run_dir = out / task / method
    Folder.open(out, create=True, what="--out").sub(task, create=True).close()  # a link at OUT/TASK refused
    meta = run_dir / "checkpoint" / "meta.json"
    if finished(run_dir, frames):
        return run_dir  # measured before: reuse
    if STOPS.signum is not None:
        raise RunWasStopped(f"stopped by {signal.Signals(STOPS.signum).name} before the {method} run on {task} "
                            f"began; run the same command to go on")
    resume = meta.exists()
    cmd = [sys.executable, "-m", "drq_pref.cli.train", f"task={task}", f"method={method}",
           f"num_train_frames={frames}", f"run_dir={run_dir}", "checkpoint_every_frames=1000000000",
           "progress_bar=false", f"resume={str(resume).lower()}", "warm_up=true", *overrides]
    print(f"[wallclock] {task} {method}: {frames} frames", flush=True)
    done = run_forwarding_stops(cmd)
    if done.returncode == EXIT_STATUS:  # a stop signal: the run checkpointed, and the next invocation resumes it
        raise RunWasStopped(f"the {method} run on {task} was stopped at a checkpoint; run the same command to resume")
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise DrqPrefError(f"the {method} run on {task} failed: {last}")
    return run_dir


def machine(info: dict[str, Any]) -> str:
    cfg = info["config"]
    precision = info.get("precision", cfg["precision"])  # as resolved; records from before `auto` lack it
    if str(info["device"]).startswith("cuda"):  # as the trainer set them, from the run's own record
        precision += f" (TF32 matmul {info.get('tf32_matmul', '?')}, cuDNN {info.get('tf32_cudnn', '?')})"
    renderer = info.get("gl", {}).get("renderer")
    return (f"device {info['device']} ({info['device_name']}), CPU {info['cpu']}, "
            f"{info['torch_threads']} torch threads, precision {precision}, "
            f"render_quality {cfg['render_quality']}, MUJOCO_GL egl" + (f" ({renderer})" if renderer else ""))


def main() -> None:
    from drq_pref.cli.command import command_parser

    parser = command_parser("drq-pref-wallclock", __doc__, epilog=f"With no options it trains {len(TASKS)} tasks "
                            f"× {len(METHODS)} methods = {len(TASKS) * len(METHODS)} short runs, one after another.")
    parser.add_argument("--frames", type=int, default=8000, help="frames each short run trains (default 8000)")
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), metavar="TASK",
                        help=f"the paper's tasks to time, any of {', '.join(TASKS)}")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), metavar="METHOD",
                        help=f"the methods to time, any of {', '.join(METHODS)}")
    parser.add_argument("--out", type=Path, default=Path("runs/wallclock"),
                        help="where the short runs and the tables (wallclock.csv, wallclock.md) go")
    parser.add_argument("--reset-rate", type=float, help="CER resets per session after the first, for the "
                        "projection (default: the short run's, or 1 when it saw under two sessions)")
    parser.add_argument("--table-only", action="store_true", help="train nothing: tabulate the runs of --out "
                        "that have finished, and list the others as not measured")
    parser.add_argument("--records", type=Path, help="also copy each finished run's timing and logs (a few kB) "
                        "to RECORDS/TASK/METHOD, where a later `--table-only --out RECORDS` tabulates them again")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides for every run, after --")
    args = parser.parse_args()
    try:
        if args.frames <= 0:
            raise DrqPrefError(f"--frames must be positive, got {args.frames}")
        if args.reset_rate is not None and not 0 <= args.reset_rate <= 1:
            raise DrqPrefError(f"--reset-rate must lie in [0, 1], got {args.reset_rate}")
        for task in args.tasks:
            if task not in TASKS:
                raise DrqPrefError(f"unknown task {task!r} for the wall-clock table: choose from {', '.join(TASKS)}")
        for method in args.methods:
            if method not in METHODS:
                raise DrqPrefError(f"unknown method {method!r}: choose from {', '.join(METHODS)}")
        with STOPS.listening():  # a stop between two runs, too, ends the call with the table of those finished
            rows, missing, ended_by = table(args)
        if not rows:
            raise ended_by or DrqPrefError(f"no finished run of {args.frames} frames in {args.out} to tabulate")
        write(args.out, rows, missing)
    except DrqPrefError as exc:
        exit_with_error("drq-pref-wallclock", exc)
    except OSError as exc:
        exit_with_error("drq-pref-wallclock", f"could not write {exc.filename or args.out}: {exc.strerror or exc}")
    if ended_by is not None:  # the table holds what finished before it; the stop or failure is still an error
        exit_with_error("drq-pref-wallclock", ended_by)


# The same computation in every method (same networks, batch, precision, renderer): pooled per task, so that a
# noisy machine's drift between runs does not pass for a difference between methods.
SHARED_UNITS = ("env_step", "act_step", "update", "eval_step", "other_step")


def table(args: argparse.Namespace) -> tuple[list[dict[str, Any]], list[str], DrqPrefError | None]:
    """The table's rows, the runs not measured, and the stop or failure that ended a run, if one did: after it
    no run starts, and one call for several methods cut off by a time limit (or failing in its last method)
    still tabulates those that finished."""
    import statistics
    from dataclasses import replace

    from drq_pref.run.cost_model import measure, project

    rows, missing, ended_by = [], [], None
    for task in args.tasks:
        measured = {}
        for method in args.methods:
            if ended_by is not None or (args.table_only and not finished(args.out / task / method, args.frames)):
                missing.append(f"{task} {method}")
                continue
            cfg = composed(task, method, args.overrides)
            try:
                run_dir = run_one(args.out, task, method, args.frames, args.overrides)
            except DrqPrefError as exc:
                ended_by = exc
                missing.append(f"{task} {method} ({'stopped' if isinstance(exc, RunWasStopped) else 'failed'})")
                continue
            try:
                measured[method] = (cfg, run_dir, measure(run_dir, full_frames=cfg.num_train_frames))
            except (KeyError, IndexError, TypeError, ValueError) as exc:
                raise DrqPrefError(f"{run_dir}: its logs cannot be read for the table ({type(exc).__name__}: "
                                   f"{exc})") from None
            if args.records is not None and args.records.resolve() != args.out.resolve():
                keep_record(run_dir, args.records, task, method)
        if not measured:
            continue
        pooled = {u: statistics.median(getattr(run.units, u) for _, _, run in measured.values())
                  for u in SHARED_UNITS}
        for method, (cfg, run_dir, run) in measured.items():
            units = replace(run.units, **pooled)
            full = run.full_budget()
            if args.reset_rate is not None:
                full = replace(full, reset_rate=args.reset_rate)
            projected = project(units, full)
            no_resets = sum(project(units, replace(full, reset_rate=0.0)).values())
            paper = dict(cfg.paper_wallclock_hours).get(method)
            info = read_info(run_dir)
            rows.append({"task": task, "method": method, "frames_run": args.frames,
                         "measured_h": run.total_time / 3600, "full_frames": cfg.num_train_frames,
                         "projected_h": sum(projected.values()) / 3600, "projected_no_reset_h": no_resets / 3600,
                         "paper_h": paper, "reset_rate": full.reset_rate if full.cer else None,
                         "reset_rate_assumed": run.reset_rate_assumed and args.reset_rate is None,
                         "steady_from_frame": run.window[0], "steady_to_frame": run.window[1],
                         "warmed_up": run.warmed_up,
                         "reward_epoch_fraction": full.epoch_fraction if full.learned else None,
                         "update_s_own": run.units.update, "update_s_pooled": pooled["update"],
                         "machine": machine(info), **{f"{k}_h": v / 3600 for k, v in projected.items()}})
    for row in rows:
        base = next((r for r in rows if r["task"] == row["task"] and r["method"] == "drqv2"), None)
        row["ratio_to_drqv2"] = row["projected_h"] / base["projected_h"] if base else None
        row["ratio_no_reset"] = row["projected_no_reset_h"] / base["projected_h"] if base else None
        paper_base = composed(row["task"], "drqv2", []).paper_wallclock_hours.get("drqv2")
        row["paper_ratio"] = row["paper_h"] / paper_base if row["paper_h"] and paper_base else None
    return rows, missing, ended_by


def write(out: Path, rows: list[dict[str, Any]], missing: list[str] = ()) -> None:
    """wallclock.csv and wallclock.md in `out` (never through a link there), and the table printed."""
    import io

    from drq_pref.foundations.folder import Folder

    folder = Folder.open(out, create=True, what="--out")
    folder.expect("wallclock.md")  # both refused before either is written
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    folder.write("wallclock.csv", text.getvalue())
    fmt = lambda v, spec=".2f": "–" if v is None else format(v, spec)  # noqa: E731
    md = for_markdown  # a record's machine words come from its run_info.json: shown as written, never as markup
    machines = sorted({md(r["machine"]) for r in rows})
    lines = ["# Wall-clock: measured short runs, projected full budgets, paper Table 15", "",
             f"Machine: {machines[0]}." if len(machines) == 1 else
             "Machines: " + "; ".join(f"{md(r['task'])} {md(r['method'])}: {md(r['machine'])}" for r in rows) + ".", "",
             "Shared phases (env, act, update, eval) use each task's median unit cost over its runs; "
             "CER's resets are projected at the rate in the `resets` column (resets per session after the first; "
             "`assumed`: the run saw under two sessions, so a reset at every later one, an upper bound), "
             "and `no resets` is the same projection with none. Per-step units (env, act, update, reward "
             "inference) come from the `steady frames` only: after the seed frames and, for a run not warmed "
             "up (warm_up=true), after the first timing row that ran updates.", "",
             "| task | method | frames run | steady frames | measured h | full budget | projected h | × DrQ-v2 | "
             "resets | no resets: h (×) | paper h | paper × |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        resets = fmt(r["reset_rate"]) + (" (assumed)" if r.get("reset_rate_assumed") else "")
        steady = (f"{r['steady_from_frame']}–{r['steady_to_frame']}" + (" (warmed up)" if r.get("warmed_up") else "")
                  if "steady_from_frame" in r else "–")
        lines.append(f"| {md(r['task'])} | {md(r['method'])} | {r['frames_run']} | {steady} | {fmt(r['measured_h'], '.3f')} | "
                     f"{r['full_frames']} | {fmt(r['projected_h'])} | {fmt(r['ratio_to_drqv2'])} | "
                     f"{resets} | {fmt(r['projected_no_reset_h'])} ({fmt(r['ratio_no_reset'])}) | "
                     f"{fmt(r['paper_h'])} | {fmt(r['paper_ratio'])} |")
    if missing:
        lines += ["", f"Not measured yet: {', '.join(missing)}."]
    lines += ["", "Projected hours by phase:", "", "| task | method | " + " | ".join(PHASES) + " |",
              "|---|---|" + "---|" * len(PHASES)]
    for r in rows:
        lines.append(f"| {md(r['task'])} | {md(r['method'])} | " + " | ".join(fmt(r[f'{p}_h']) for p in PHASES) + " |")
    folder.write("wallclock.md", "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
