"""summary.md of a `scripts/device_check.sh` working directory: the card, the renderer, the update's parts,
end-to-end frames/s, the resume check and, after PART=learn, the evaluation curves. Written whatever was reached."""
from __future__ import annotations

import csv
import json
import sys
from pathlib import Path


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def main() -> None:
    work = Path(sys.argv[1])
    lines = ["# Device check", ""]
    if (work / "gpu.csv").exists():
        lines += ["GPU: " + " | ".join((work / "gpu.csv").read_text().strip().splitlines()[1:]), ""]
    if (work / "renderer.json").exists():
        gl = json.loads((work / "renderer.json").read_text())["gl"]
        lines += [f"Renderer: {gl.get('vendor')} / {gl.get('renderer')} (EGL device {gl.get('egl_device')})", ""]
    if (work / "steps.tsv").exists():
        lines += ["| step | exit | seconds |", "|---|---|---|"]
        lines += [f"| {' | '.join(r.split(chr(9)))} |" for r in (work / "steps.tsv").read_text().splitlines()]
        lines.append("")
    if (work / "bench_device.json").exists():
        bench = json.loads((work / "bench_device.json").read_text())
        lines += ["| part | value |", "|---|---|"]
        lines += [f"| {k} | {v:.4g} |" if isinstance(v, float) else f"| {k} | {v} |"
                  for k, v in bench.items() if k != "gl"]
        lines.append("")
    for timing in sorted(work.glob("runs/walker_walk/*/timing.csv")):
        if not rows(timing):
            continue  # a run that failed before its first row
        last = rows(timing)[-1]
        fps = float(last["frame"]) / float(last["total_time"])
        lines.append(f"End to end, {timing.parent.name}: {last['frame']} frames in {float(last['total_time']):.0f} s "
                     f"= {fps:.0f} frames/s ({last['updates']} updates)")
    if (work / "runs" / "wallclock.md").exists():
        lines += ["", (work / "runs" / "wallclock.md").read_text()]
    if (work / "resume.json").exists():
        resume = json.loads((work / "resume.json").read_text())
        lines += ["", f"Exact resume on {resume['device_name']}: {resume['exact']} ({resume['logs_equal']})"]
    for eval_csv in sorted(work.glob("learn/*/eval.csv")):
        curve = ", ".join(f"{int(float(r['frame'])) // 1000}k: {float(r['episode_return']):.0f}" for r in rows(eval_csv))
        lines.append(f"Learning, {eval_csv.parent.name} on walker_walk: {curve}")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
