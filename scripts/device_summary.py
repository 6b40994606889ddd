"""summary.md of a `scripts/device_check.sh` working directory, written after every step and on a stop, from
whatever is there: when and how it was written, the settings, every planned step and what became of it (ran,
failed, cut off at its limit, stopped, skipped for lack of time, not reached), the versions that ran (Python,
torch, CUDA, driver, numpy, mujoco, dm_control, ...), the card, the renderer, end-to-end frames/s over training
time only (with the seed frames and over the steady rows), precision and TF32 per run, the wall-clock table,
the update's parts, the resume check and, after PART=learn, the curves.

Standard library only, and a section that cannot be read becomes one line: the summary must appear even where
the imports a step needs are broken.

    python scripts/device_summary.py WORK_DIR ["how it was written"] > summary.md
"""
from __future__ import annotations

import csv
import json
import sys
from pathlib import Path
from typing import Callable

RESULTS = {"0": "ok", "124": "cut off at its limit", "137": "killed (SIGKILL: at or after its limit, or out of memory)",
           "skipped": "skipped: no time left before the deadline", "stopped": "stopped by a signal to the check",
           "n/a": "not applicable", "failed": "failed"}


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def tsv(path: Path) -> list[list[str]]:
    return [line.split("\t") for line in path.read_text().splitlines() if line.strip()] if path.exists() else []


def training_seconds(row: dict[str, str]) -> float:
    """A timing.csv row's total less the evaluations and checkpoints it also timed: the time frames/s is over
    (with ten evaluation episodes, two evaluations cost about as much as 10k frames of training)."""
    return float(row["total_time"]) - float(row.get("eval_s") or 0) - float(row.get("checkpoint_s") or 0)


def header(work: Path, status: str) -> list[str]:
    settings = dict((r + [""])[:2] for r in tsv(work / "settings.tsv"))
    lines = ["# Device check", "", f"Written {status}."]
    if settings:
        started, commit, host, where = (settings.pop(k, "?") for k in ("started", "commit", "host", "work"))
        lines.append(f"Started {started} on {host} (working directory {where}), commit {commit}; "
                     + ", ".join(f"{k}='{v}'" if " " in v or not v else f"{k}={v}" for k, v in settings.items()) + ".")
    return lines


def steps(work: Path) -> list[str]:
    planned = (work / "plan.txt").read_text().split() if (work / "plan.txt").exists() else []
    done = tsv(work / "steps.tsv")
    lines = ["| step | result | seconds | limit s | note |", "|---|---|---|---|---|"]
    for name, result, seconds, limit, *note in done:
        text = RESULTS.get(result, f"failed (exit {result})")
        lines.append(f"| {name} | {text} | {seconds} | {limit} | {' '.join(note)} |")
    seen = {r[0] for r in done}
    lines += [f"| {name} | not reached | – | – | |" for name in planned if name not in seen]
    return lines


def versions(work: Path) -> list[str]:
    path = work / "preflight.json"
    if not path.exists():
        return ["Versions: not recorded (the preflight did not finish)."]
    info = json.loads(path.read_text())
    v = info.get("versions", {})
    lines = [f"Versions that ran: Python {info.get('python')}, torch {info.get('torch')} (CUDA build "
             f"{info.get('cuda_build')}, cuDNN {info.get('cudnn', '–')}), "
             f"NVIDIA driver {info.get('driver') or 'none'}, "
             + ", ".join(f"{k} {v[k]}" for k in ("numpy", "mujoco", "dm_control", "hydra", "OpenGL", "metaworld")
                         if k in v) + ".",
             f"CUDA available: {info.get('cuda_available')}; GPU: {info.get('gpu', 'none')}"
             + (f" (compute capability {info['capability']}, {info['gpu_memory_gb']} GiB, {info['gpu_count']} "
                f"visible)" if "capability" in info else "")
             + f"; TF32 as this torch starts (each run sets its own, `tf32`: the end-to-end table says what "
               f"ran): matmul {info.get('tf32_matmul')}, cuDNN {info.get('tf32_cudnn')} "
               f"(float32 matmul precision {info.get('float32_matmul_precision')})."]
    if info.get("problems"):
        lines.append("Preflight problems: " + "; ".join(info["problems"]) + ".")
    return lines


def machine(work: Path) -> list[str]:
    lines = []
    if (work / "gpu.csv").exists():
        lines.append("nvidia-smi: " + " | ".join((work / "gpu.csv").read_text().strip().splitlines()[1:]))
    if (work / "lscpu.txt").exists():
        cpu = dict(ln.split(":", 1) for ln in (work / "lscpu.txt").read_text().splitlines() if ":" in ln)
        lines.append(f"CPU: {cpu.get('Model name', '?').strip()}, {cpu.get('CPU(s)', '?').strip()} logical CPUs")
    return lines


def renderer(work: Path) -> list[str]:
    lines = [f"EGL: {' '.join(r[4:])}" for r in tsv(work / "steps.tsv") if r[0] == "egl" and len(r) > 4 and r[4]]
    if (work / "renderer.json").exists():
        info = json.loads((work / "renderer.json").read_text())
        gl = info.get("gl", {})
        lines.append(f"Renderer: {gl.get('vendor')} / {gl.get('renderer')} / {gl.get('version')} (EGL device "
                     f"{gl.get('egl_device')}; EGL's devices: {info.get('egl_devices')}; vendor file "
                     f"{info.get('egl_vendor_file')})")
    return lines


def steady_windows(work: Path) -> dict[str, tuple[int, int, bool]]:
    """The frames each method's per-step units came from, as drq-pref-wallclock chose them (wallclock.csv)."""
    path = work / "runs" / "wallclock.csv"
    if not path.exists():
        return {}
    return {r["method"]: (int(r["steady_from_frame"]), int(r["steady_to_frame"]), r.get("warmed_up") == "True")
            for r in rows(path) if r.get("steady_from_frame")}


def end_to_end(work: Path) -> list[str]:
    """Frames/s over training time (`training_seconds`), never over a total that holds evaluations: over the whole
    run (seed frames included: no update in them) and over the steady rows only (the table's window)."""
    settings = dict((r + [""])[:2] for r in tsv(work / "settings.tsv"))
    windows = steady_windows(work)
    lines = []
    for timing in sorted(work.glob("runs/walker_walk/*/timing.csv")):
        table = rows(timing)
        if not table:
            continue  # a run that stopped before its first row
        last, run = table[-1], timing.parent
        info = json.loads((run / "run_info.json").read_text()) if (run / "run_info.json").exists() else {}
        config = info.get("config", {})
        episodes = config.get("num_eval_episodes", "?")
        evals = len(rows(run / "eval.csv")) if (run / "eval.csv").exists() else 0
        total, evaluating, train = float(last["total_time"]), float(last.get("eval_s") or 0), training_seconds(last)
        frame = int(float(last["frame"]))
        wanted = int(settings.get("FRAMES") or 0)
        done = frame >= wanted and train > 0  # an unfinished run's last row is where it last wrote one
        rate = f"{frame / train:.0f}" if done else "– (unfinished)"
        steady = "– (no table: the run did not finish)"
        if run.name in windows:
            lo, hi, warmed = windows[run.name]
            start = {"total_time": "0", "eval_s": "0", "checkpoint_s": "0"}  # a window from the run's start
            first = start if lo == 0 else next((r for r in table if int(float(r["frame"])) == lo), None)
            if first is not None and hi > lo:
                span = train - training_seconds(first)
                steady = (f"{(hi - lo) / span:.0f} (frames {lo}–{hi}"
                          + (", warmed up" if warmed else ", after the first row with updates") + ")")
        tf32 = (f"TF32 matmul {info.get('tf32_matmul')}, cuDNN {info.get('tf32_cudnn')}"
                if str(info.get("device", "")).startswith("cuda") else "no TF32 (CPU)")
        lines.append(f"| {run.name} | {frame}{f' of {wanted}' if frame < wanted else ''} | {last['updates']} | "
                     f"{train:.1f} | {rate} | {steady} | {info.get('precision', '?')}, {tf32} | "
                     f"{evals} × {episodes} | {evaluating:.1f} | {total:.1f} |")
    if not lines:
        return []
    return ["End to end on walker_walk: frames/s over training time only (the run's total less its evaluations "
            "and checkpoints), over the whole run (its seed frames run no update) and over the steady rows the "
            "wall-clock table used (after the seed frames; PoLiCER's first feedback session falls in them); "
            "precision and TF32 as each run's run_info.json records them:", "",
            "| method | frames | updates | training s | frames/s, seed frames in | frames/s, steady rows | "
            "precision | evaluations × episodes | eval s | total s |", "|---|---|---|---|---|---|---|---|---|---|",
            *lines]


def wallclock(work: Path) -> list[str]:
    path = work / "runs" / "wallclock.md"
    if not path.exists():
        return []
    text = path.read_text().strip().replace("# Wall-clock", "## Wall-clock", 1)
    return [text]


def bench(work: Path) -> list[str]:
    if not (work / "bench_device.json").exists():
        return []
    result = json.loads((work / "bench_device.json").read_text())
    return ["| part (bench_device.py) | value |", "|---|---|",
            *(f"| {k} | {v:.4g} |" if isinstance(v, float) else f"| {k} | {v} |" for k, v in result.items()
              if k != "gl")]


def resume(work: Path) -> list[str]:
    if not (work / "resume.json").exists():
        return []
    r = json.loads((work / "resume.json").read_text())
    return [f"Exact resume on {r['device_name']}: {r['exact']} (logs equal: {r['logs_equal']}; weights equal: "
            f"{r['weights_equal']})"]


def learning(work: Path) -> list[str]:
    lines = []
    for eval_csv in sorted(work.glob("learn/*/eval.csv")):
        curve = ", ".join(f"{int(float(r['frame'])) // 1000}k: {float(r['episode_return']):.0f}"
                          for r in rows(eval_csv))
        line = f"Learning, {eval_csv.parent.name} on walker_walk: {curve or 'no evaluation yet'}"
        timing = rows(eval_csv.parent / "timing.csv") if (eval_csv.parent / "timing.csv").exists() else []
        if timing and training_seconds(timing[-1]) > 0:
            frame, train = float(timing[-1]["frame"]), training_seconds(timing[-1])
            line += f" ({frame:.0f} frames by its last timing row, {frame / train:.0f} frames/s over training time)"
        lines.append(line)
    return lines


SECTIONS: tuple[Callable[[Path], list[str]], ...] = (steps, versions, machine, renderer, end_to_end, wallclock,
                                                     bench, resume, learning)


def main() -> None:
    if len(sys.argv) not in (2, 3) or not Path(sys.argv[1]).is_dir():
        print("device_summary: error: usage: device_summary.py WORK_DIR [STATUS] (WORK_DIR: device_check.sh's "
              "working directory)", file=sys.stderr)
        sys.exit(2)
    work = Path(sys.argv[1])
    lines = header(work, sys.argv[2] if len(sys.argv) == 3 else "from what is there")
    for section in SECTIONS:
        try:
            part = section(work)
        except Exception as exc:  # a half-written or damaged file: say so, and go on with the rest
            part = [f"({section.__name__}: could not be read: {type(exc).__name__}: {exc})"]
        if part:
            lines += ["", *part]
    print("\n".join(lines))


if __name__ == "__main__":
    main()
