"""A/B of behaviour across commits: tiny runs of each method trained by an older commit and by this checkout
agree exactly (result logs without their clock columns, and the final weights), and a run the older commit
stopped (SIGTERM after its first checkpoint) resumes here into the run this checkout trains unbroken.

    python scripts/check_commits_agree.py --base 632976e --out docs/results/commits_agree.json

Runs are deterministic (`deterministic=true`, one thread), so any difference is a change of behaviour. The older
commit runs from a git worktree of its own (its `drq_pref` and `configs/`), `--stage base` only trains those runs
(into `--work`), `--stage head` only this checkout's and the comparison.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import torch
from _run_logs import clockless_logs

from drq_pref.foundations.machine import cpu_name
from drq_pref.run import checkpoint

REPO = Path(__file__).resolve().parents[1]
# Spelled out, not `preset=quick`: an older commit has no preset to compose (the list is the preset and a few more)
TINY = ["task=cartpole_balance", "action_repeat=8", "num_train_frames=2500", "num_seed_frames=1000",
        "batch_size=16", "feature_dim=16", "hidden_dim=32", "eval_every_frames=1000", "num_eval_episodes=1",
        "checkpoint_every_frames=1000", "render_quality=fast", "replay_buffer_size=5000", "progress_bar=false",
        "num_expl_steps=100", "feedback.every_frames=1000", "feedback.segment=10", "feedback.max_feedback=8",
        "feedback.queries_per_session=4", "reward.ensemble_size=2", "reward.batch_size=4", "reward.epochs=2",
        "reward.hidden_dim=16", "sampler.query_buffer_episodes=2", "cer.beta0=-1000", "device=cpu",
        "precision=fp32", "image_size=32", "num_filters=8", "reward.num_filters=8", "deterministic=true",
        "num_threads=1", "tune_malloc=false", "feedback.first_session.updates=10"]
METHODS = ("drqv2", "pebble", "surf", "policer")


def train(checkout: Path, run_dir: Path, method: str, *extra: str, stop_after_checkpoint: bool = False) -> int:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(checkout), str(checkout / "scripts")]),
           "DRQ_PREF_CONFIG_DIR": str(checkout / "configs"), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    argv = [sys.executable, "-m", "drq_pref.cli.train", *TINY, f"method={method}", f"run_dir={run_dir}", *extra]
    process = subprocess.Popen(argv, cwd=checkout, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                               text=True)
    if stop_after_checkpoint:
        while process.poll() is None and not (run_dir / "checkpoint" / "meta.json").exists():
            time.sleep(0.05)
        process.send_signal(signal.SIGTERM)
    _, err = process.communicate()
    if process.returncode and not stop_after_checkpoint or checkpoint.find(run_dir) is None:
        sys.exit(f"check_commits_agree: {method} in {checkout} failed ({process.returncode}): {err[-500:]}")
    return process.returncode


def weights(run_dir: Path) -> dict[str, torch.Tensor]:
    state, _, meta = checkpoint.load(run_dir)
    flat = {f"agent.{k}": v for part in state["agent"].values() if isinstance(part, dict)
            for k, v in part.items() if isinstance(v, torch.Tensor)}
    source = state.get("reward_source") or state.get("feedback") or {}
    if source:
        flat |= {f"ensemble.{k}": v for k, v in source["ensemble"]["members"].items()}
    return flat


def same(a: Path, b: Path) -> dict[str, bool]:
    wa, wb = weights(a), weights(b)
    return {"logs": clockless_logs(a) == clockless_logs(b),
            "weights": wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", required=True, help="the older commit")
    parser.add_argument("--work", type=Path, default=Path("/tmp/commits_agree"))
    parser.add_argument("--stage", choices=("all", "base", "head"), default="all")
    parser.add_argument("--methods", nargs="+", default=list(METHODS))
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    worktree = args.work / "base_checkout"
    if args.stage in ("all", "base"):
        shutil.rmtree(args.work, ignore_errors=True)
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "--force", str(worktree), args.base],
                       check=True, capture_output=True)
        for method in args.methods:
            train(worktree, args.work / "base" / method, method)
            train(worktree, args.work / "stopped" / method, method, stop_after_checkpoint=True)
    if args.stage == "base":
        return
    results = {}
    for method in args.methods:
        train(REPO, args.work / "head" / method, method)
        stopped = args.work / "stopped" / method
        stopped_at = checkpoint.read_meta(checkpoint.find(stopped))["frame"]
        train(REPO, stopped, method, "resume=true")
        results[method] = {"unbroken_base_vs_head": same(args.work / "base" / method, args.work / "head" / method),
                           "stopped_at_frame_by_base": stopped_at,
                           "resumed_here_vs_head_unbroken": same(stopped, args.work / "head" / method)}
        print(method, json.dumps(results[method]), flush=True)
    record = {"base": args.base, "head": subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"],
                                                        capture_output=True, text=True).stdout.strip(),
              "cpu": cpu_name(), "command": " ".join(sys.argv), "methods": results,
              "all_agree": all(v for r in results.values() for k in ("unbroken_base_vs_head",
                                                                      "resumed_here_vs_head_unbroken")
                               for v in r[k].values())}
    if args.out:
        args.out.write_text(json.dumps(record, indent=2) + "\n")
    subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(worktree)], capture_output=True)
    sys.exit(0 if record["all_agree"] else 1)


if __name__ == "__main__":
    main()
