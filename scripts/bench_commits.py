"""A/B of two commits: each commit's own command, in a checkout of its own, rounds interleaved, medians as ratios.

Every round runs the command once in a git worktree of each commit, the order alternating from round to
round so that drift on a shared machine hits both alike. `PYTHONPATH` points at that worktree, so `drq_pref`,
`scripts/` and `configs/` are that commit's, and a script is run as that commit wrote it (an older script
reads the older API). In the command, `{out}` is a fresh JSON file the command writes and `{run_dir}` a fresh
directory; `--metric` names dotted keys of that JSON to compare, and the command's own wall time is always
compared as `wall_s`. Ratios are head / base of the medians.

    python scripts/bench_commits.py --base 1a50678 --rounds 3 --metric \\
        builds.bf16_channels_last.median_s_per_update --out docs/results/ab_update.json -- \\
        python scripts/bench_update.py --threads 1 --rounds 5 --out {out}
    python scripts/bench_commits.py --base 1a50678 --rounds 3 --out docs/results/ab_train.json -- \\
        python -m drq_pref.cli.train task=walker_walk method=pebble num_train_frames=3000 run_dir={run_dir}
"""
from __future__ import annotations

import argparse
import json
import os
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(REPO), *args], check=True, capture_output=True, text=True).stdout.strip()


def dig(record: dict, dotted: str) -> float:
    value = record
    for key in dotted.split("."):
        value = value[key]
    return float(value)


def run_once(checkout: Path, command: list[str], scratch: Path) -> tuple[float, dict]:
    out, run_dir = scratch / "out.json", scratch / "run"
    argv = [arg.replace("{out}", str(out)).replace("{run_dir}", str(run_dir)) for arg in command]
    if argv[0] == "python":
        argv[0] = sys.executable  # this interpreter's environment, with each checkout first on the path
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(checkout), str(checkout / "scripts")]),
           "DRQ_PREF_CONFIG_DIR": str(checkout / "configs")}
    start = time.perf_counter()
    done = subprocess.run(argv, cwd=checkout, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        sys.exit(f"bench_commits: error: {shlex.join(argv)} failed in {checkout} (exit {done.returncode}): "
                 f"{(done.stderr.strip().splitlines() or [''])[-1]}")
    return wall, json.loads(out.read_text()) if out.exists() else {}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", required=True, help="the commit to compare against")
    parser.add_argument("--head", default="HEAD")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--metric", action="append", default=[], help="dotted key of the command's JSON")
    parser.add_argument("--out", type=Path)
    parser.add_argument("command", nargs=argparse.REMAINDER, help="after --: the command, with {out} / {run_dir}")
    args = parser.parse_args()
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        parser.error("give the command to time after --")
    commits = {"base": git("rev-parse", args.base), "head": git("rev-parse", args.head)}
    values: dict[str, dict[str, list[float]]] = {side: {"wall_s": [], **{m: [] for m in args.metric}}
                                                 for side in commits}
    with tempfile.TemporaryDirectory(prefix="bench_commits_") as tmp:
        checkouts = {}
        for side, sha in commits.items():
            checkouts[side] = Path(tmp) / side
            git("worktree", "add", "--detach", str(checkouts[side]), sha)
        try:
            for round_ in range(args.rounds):
                for side in (("base", "head") if round_ % 2 == 0 else ("head", "base")):
                    scratch = Path(tempfile.mkdtemp(dir=tmp))
                    wall, record = run_once(checkouts[side], command, scratch)
                    values[side]["wall_s"].append(wall)
                    for metric in args.metric:
                        values[side][metric].append(dig(record, metric))
                    print(f"round {round_ + 1} {side}: wall {wall:.1f} s", flush=True)
        finally:
            for checkout in checkouts.values():
                git("worktree", "remove", "--force", str(checkout))
    from drq_pref.foundations.machine import cpu_name

    medians = {side: {k: statistics.median(v) for k, v in per.items()} for side, per in values.items()}
    ratios = {k: medians["head"][k] / medians["base"][k] for k in medians["head"]}
    for key, ratio in ratios.items():
        print(f"{key}: base {medians['base'][key]:.4g}, head {medians['head'][key]:.4g}, head/base {ratio:.3f}")
    if args.out:
        args.out.write_text(json.dumps({
            "command": shlex.join(["python", "scripts/bench_commits.py", "--base", args.base, "--head", args.head,
                                   "--rounds", str(args.rounds), *[f"--metric={m}" for m in args.metric], "--",
                                   *command]),
            "cpu": cpu_name(), "commits": commits, "rounds": values, "medians": medians,
            "head_over_base": ratios}, indent=1) + "\n")


if __name__ == "__main__":
    main()
