"""What a stranger's small file costs to read: the cases a hostile review found unbounded, each in a fresh process.

Cases: `agreement` (one pair answered by N names: the report's per-session statistics), `sweep` (a 110-byte
multirun.yaml asking `seed=range(0,1000000000000)`), `checkpoint` (a format-1 checkpoint of 1,000 replay rows
declaring 3e8). Each prints seconds, peak resident memory and how it ended (one line, or the exception a user would
see). `--tree DIR` runs the same against another checkout's package (an older commit's worktree), for a before and
after on one machine in one run.

    python scripts/bench_untrusted.py --out docs/results/untrusted_reads.json [--tree /tmp/old --label before]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

CASES = {
    "agreement": """
        from drq_pref.human.agreement import session_agreement
        from drq_pref.human.label_db import Answer
        labels = {0: [Answer(f"n{i:04d}", ("left", "right", "equal")[i % 3], float(i)) for i in range(NAMES)]}
        stats = session_agreement(labels)
        outcome = f"fleiss_kappa {stats['fleiss_kappa']:.4f}, {len(stats['per_annotator'])} annotators"
    """,
    "sweep": """
        import yaml
        from pathlib import Path
        from drq_pref.report.runs import expected_grid
        root = Path(tmp)
        (root / "multirun.yaml").write_text(yaml.safe_dump({"task_name": "walker_walk", "seed": 1,
            "method": {"name": "drqv2"}, "hydra": {"overrides": {"task": ["seed=range(0,1000000000000)"]}}}))
        grid = expected_grid(root)
        outcome = f"{len(grid)} runs expected"
    """,
    "checkpoint": """
        import numpy as np
        from drq_pref.run.checkpoint_format import migrate
        rows, declared = 1000, 300_000_000
        state = {"replay": {"capacity": declared, "total": declared, "committed": declared, "scene_starts": []}}
        arrays = {"replay_step_in_episode": np.arange(rows) % 100, "replay_rewards": np.zeros(rows, np.float32)}
        migrate(state, arrays, {}, "theirs")  # format 1: its meta.json names no format
        outcome = f"migrated: {sorted(arrays)}"
    """,
}

CHILD = """
import resource, sys, tempfile, time, traceback
sys.path.insert(0, TREE)
tmp = tempfile.mkdtemp()
started = time.perf_counter()
try:
BODY
except BaseException as exc:
    lines = traceback.format_exception_only(type(exc), exc)
    outcome = f"{type(exc).__name__}: {lines[-1].strip()[:200]}"
seconds = time.perf_counter() - started
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(__import__("json").dumps({"seconds": round(seconds, 3), "peak_mb": round(peak, 1), "outcome": outcome}))
"""


def measure(case: str, tree: Path, names: int, timeout: float, memory_gb: float) -> dict:
    body = textwrap.indent(textwrap.dedent(CASES[case].replace("NAMES", str(names))), "    ")
    code = CHILD.replace("TREE", repr(str(tree))).replace("BODY", body)
    limit = f"ulimit -v {int(memory_gb * (1 << 20))}; "  # an unbounded read ends in a MemoryError, not the machine
    try:
        out = subprocess.run(["bash", "-c", limit + f'exec "{sys.executable}" -c "$0"', code], capture_output=True,
                             text=True, timeout=timeout, env={**os.environ, "PYTHONPATH": str(tree)})
    except subprocess.TimeoutExpired:
        return {"seconds": timeout, "peak_mb": None, "outcome": f"still running after {timeout:.0f} s: killed"}
    last = (out.stdout.strip().splitlines() or [""])[-1]
    try:
        return json.loads(last)
    except ValueError:
        return {"seconds": None, "peak_mb": None, "outcome": f"exit {out.returncode}: {out.stderr.strip()[-300:]}"}


def cpu() -> str:
    try:
        text = Path("/proc/cpuinfo").read_text()
        return next(line.split(":", 1)[1].strip() for line in text.splitlines() if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tree", type=Path, default=Path(__file__).resolve().parents[1],
                        help="the checkout whose package is measured (default: this one)")
    parser.add_argument("--label", default="this checkout", help="the name these figures go under in --out")
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    parser.add_argument("--names", type=int, default=3000, help="annotators on the one pair (default 3000)")
    parser.add_argument("--timeout", type=float, default=120.0, help="seconds a case may take (default 120)")
    parser.add_argument("--memory-gb", type=float, default=4.0, help="address space a case may take (default 4)")
    parser.add_argument("--out", type=Path, help="a JSON file the figures are added to, under --label")
    args = parser.parse_args()
    tree = args.tree.resolve()
    commit = subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip()
    figures = {case: measure(case, tree, args.names, args.timeout, args.memory_gb) for case in args.cases}
    for case, result in figures.items():
        print(f"{case:11s} {result['seconds']!s:>8} s {result['peak_mb']!s:>8} MB  {result['outcome']}")
    if args.out:
        record = json.loads(args.out.read_text()) if args.out.exists() else {}
        record.setdefault("machine", f"{cpu()}, {os.cpu_count()} cores")
        record[args.label] = {"commit": commit, "names": args.names, **figures}
        with tempfile.NamedTemporaryFile("w", dir=args.out.parent, delete=False) as f:
            json.dump(record, f, indent=2)
        os.replace(f.name, args.out)


if __name__ == "__main__":
    main()
