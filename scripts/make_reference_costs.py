"""Writes drq_pref/run/reference_costs.json: the unit costs (seconds per env step, per update, per reward epoch over
a pair, ...) of the wall-clock records in docs/results, per machine class, and the seconds per render at each
render quality (render_speed.json), for the time estimate a run prints before it has measured anything of its
own (drq_pref/run/cost_estimate.py).

    python scripts/make_reference_costs.py
"""
from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path

from drq_pref.run.cost_model import measure

ROOT = Path(__file__).resolve().parents[1]
RECORDS = {"cpu-bf16": ROOT / "docs/results/wallclock_intel_runs", "cpu": ROOT / "docs/results/wallclock_amd_runs"}


def references(records: Path) -> dict:
    runs, machine = {}, None
    for info_path in sorted(records.glob("*/*/run_info.json")):
        run_dir = info_path.parent
        info = json.loads(info_path.read_text())
        cfg = info["config"]
        measured = measure(run_dir, cfg["num_train_frames"])
        machine = machine or f"{info.get('cpu', info.get('device_name'))}, {info.get('torch_threads')} torch thread(s)"
        runs[f"{cfg['task_name']}/{cfg['method']['name']}"] = {
            "batch_size": cfg["batch_size"], "precision": cfg["precision"], "render_quality": cfg["render_quality"],
            "frames_measured": measured.schedule.frames, "units": asdict(measured.units)}
    return {"machine": machine, "records": str(records.relative_to(ROOT)), "runs": runs}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "drq_pref" / "run" / "reference_costs.json")
    args = parser.parse_args()
    out = {name: references(path) for name, path in RECORDS.items()}
    # seconds per 84x84 render at each quality (bench_render.py): what a run at the other quality adds or saves
    speed = json.loads((ROOT / "docs/results/render_speed.json").read_text())
    renders: dict = {}
    for key, fps in speed["median_fps"].items():
        task, quality = key.split()
        renders.setdefault(task, {})[quality] = 1.0 / fps
    out["render_s"] = {"cpu": speed["cpu"], "seconds": renders}
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.out}: " + ", ".join(f"{k} {len(v['runs'])} runs" for k, v in out.items() if "runs" in v))


if __name__ == "__main__":
    main()
