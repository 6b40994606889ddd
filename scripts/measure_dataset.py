"""What a preference dataset (docs/dataset.md) costs: export a run's labelled pairs and report the size on disk per
100 pairs (each file, and the frames against their raw size), and the time to export, to load (with and without
the checksums) and to rebuild the replay buffer for training.

    python scripts/measure_dataset.py runs/walker_walk_pebble_seed1
    python scripts/measure_dataset.py RUN_DIR --out /tmp/walker_dataset --keep

Prints one JSON object; the dataset goes to a temporary folder unless `--out`, and is removed unless `--keep`.
"""
from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--out", type=Path, help="where the dataset goes (default: a temporary folder)")
    parser.add_argument("--keep", action="store_true", help="keep the dataset written")
    args = parser.parse_args()
    from drq_pref.foundations.errors import DrqPrefError, exit_with_error

    try:
        report = measure(args)
    except DrqPrefError as exc:
        exit_with_error("measure_dataset", exc)
    print(json.dumps(report, indent=1))


def measure(args: argparse.Namespace) -> dict:
    from drq_pref.cli.label import export_run
    from drq_pref.preference.dataset import load_dataset, to_replay

    scratch = None if args.out else Path(tempfile.mkdtemp(prefix="dataset_"))
    out = args.out or scratch / "dataset"
    written = False  # what this script wrote is all it removes
    try:
        began = time.perf_counter()
        dataset = export_run(args.run_dir, out)
        export_s, written = time.perf_counter() - began, True
        began = time.perf_counter()
        load_dataset(out)
        load_s = time.perf_counter() - began
        began = time.perf_counter()
        loaded = load_dataset(out, verify=False)
        load_unverified_s = time.perf_counter() - began
        began = time.perf_counter()
        to_replay(loaded)
        to_replay_s = time.perf_counter() - began
        pairs = len(dataset)
        files = {p.name: p.stat().st_size for p in sorted(out.iterdir())}
        per_100 = lambda n: round(n / pairs * 100 / 1e6, 3)  # noqa: E731
        frames = loaded.arrays["frames"]
        return {"run_dir": str(args.run_dir), "dataset": str(out) if args.keep else None, "pairs": pairs,
                "labels": dataset.meta["counts"]["labels"], "window": dataset.window, "frames_shape": list(frames.shape),
                "mb_per_100_pairs": per_100(sum(files.values())),
                "mb_per_100_pairs_by_file": {name: per_100(n) for name, n in files.items()},
                "frames_raw_mb_per_100_pairs": per_100(frames.nbytes),
                "frames_compression": round(frames.nbytes / files["frames.npz"], 2),
                "export_s": round(export_s, 3), "load_s": round(load_s, 3),
                "load_without_checksums_s": round(load_unverified_s, 3), "to_replay_s": round(to_replay_s, 3)}
    finally:
        if scratch is not None and not args.keep:
            shutil.rmtree(scratch, ignore_errors=True)
        elif written and not args.keep:
            shutil.rmtree(out, ignore_errors=True)


if __name__ == "__main__":
    main()
