"""Does it learn: pixel cartpole_balance, 60k frames, on this machine's CPU, one method after another.

DrQ-v2 on true reward must reach a mean eval return of >= 800 by 60k frames (its published curve: 835 at 40k,
985 at 60k). PEBBLE and PoLiCER, with the oracle teacher, run the same budget side by side with
feedback settings scaled to a CPU (CPU_FEEDBACK below; the paper's values would take days here).

Resumable: run it again after an interruption and each run continues from its last checkpoint; finished runs
are skipped. Afterwards eval.csv (and feedback.csv) are copied to docs/results/ and plotted against DrQ-v2's
published curve.

    python scripts/check_learning.py                          # drqv2 only
    python scripts/check_learning.py --methods drqv2 pebble policer
    python scripts/check_learning.py --methods pebble --threads 1 &   # two at once on 2 cores
    python scripts/check_learning.py --plot-only --methods drqv2 pebble policer

bf16 against fp32 (issue 24), the same method and seed at both precisions, on a CPU with native bf16 (AMX):
its own runs and records (learning_check_precision_*), never the committed bf16 curves above.

    python scripts/check_learning.py --compare-precision --methods pebble --precision bf16 --threads 1 &
    python scripts/check_learning.py --compare-precision --methods pebble --precision fp32 --threads 1 &
    python scripts/check_learning.py --compare-precision --methods pebble --plot-only
"""
from __future__ import annotations

import argparse
import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

from drq_pref.run.methods import METHODS
from drq_pref.foundations.preemption import EXIT_STATUS

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "runs" / "learning_check"
OUT = ROOT / "docs" / "results"
ANCHOR = ROOT.parent / "shared" / "anchors" / "dmc_cartpole_balance.csv"
FRAMES = 60_000
COMMON = ["task=cartpole_balance", "seed=1", f"num_train_frames={FRAMES}", "render_quality=fast",
          "eval_every_frames=10000", "num_eval_episodes=10", "checkpoint_every_frames=10000", "progress_bar=false"]
# Six sessions of 20 oracle labels (4k, 14k, ..., 54k frames), 25-step segments; reward training as in the paper
# (up to 20 epochs, stopping above 97 % accuracy; PoLiCER's τ = 10). A first version with 10 labels a session and
# 5 epochs (no early stop) left the reward model at 0.73 agreement with the true reward by 26k frames, and
# neither method learned (runs/learning_check_v1, docs/results/README.md).
CPU_FEEDBACK = ["feedback.every_frames=10000", "feedback.max_feedback=120", "feedback.queries_per_session=20",
                "feedback.segment=25"]


def run_dir(method: str, precision: str | None = None) -> Path:
    """`precision` names a precision-comparison run; None, the committed runs (all bf16)."""
    if precision is not None:
        return RUNS / f"precision_{method}_{precision}_seed1"
    # drqv2's run kept its first name so that its checkpoints stay valid
    return RUNS / ("cartpole_balance_seed1" if method == "drqv2" else f"cartpole_balance_{method}_seed1")


def record_name(method: str, precision: str | None, log: str) -> str:
    if precision is not None:
        return f"learning_check_precision_{method}_{precision}_{log}.csv"
    return f"learning_check_cartpole_balance_{method}_{log}.csv"


def finished(path: Path) -> bool:
    meta = path / "checkpoint" / "meta.json"
    return meta.exists() and json.loads(meta.read_text())["frame"] >= FRAMES


def train(method: str, threads: int, precision: str, compare: bool = False) -> None:
    path = run_dir(method, precision if compare else None)
    if finished(path):
        return
    resume = any((path / name / "meta.json").exists() for name in ("checkpoint", "checkpoint.old"))
    cmd = [sys.executable, "-m", "drq_pref.cli.train", *COMMON, f"num_threads={threads}", f"precision={precision}",
           f"method={method}",
           *(CPU_FEEDBACK if method != "drqv2" else []), f"run_dir={path}", f"resume={str(resume).lower()}"]
    print(" ".join(cmd), flush=True)
    code = subprocess.run(cmd).returncode
    if code == EXIT_STATUS:  # stopped by a signal after a checkpoint: the next invocation resumes
        raise SystemExit(f"the {method} run stopped at a checkpoint; run this script again to resume it")
    if code != 0:
        raise SystemExit(f"the {method} run failed (exit {code}); its output is above")


def record(method: str, precision: str | None = None) -> tuple[Path, Path]:
    """The committed copies of a run's eval.csv and feedback.csv, refreshed from the run where it exists: the
    figure and summary read these, so a machine without runs/ (a fresh clone) still redraws every method."""
    path, copies = run_dir(method, precision), []
    for name in ("eval", "feedback"):
        copy = OUT / record_name(method, precision, name)
        if (path / f"{name}.csv").exists():
            OUT.mkdir(parents=True, exist_ok=True)
            shutil.copy(path / f"{name}.csv", copy)
        copies.append(copy)
    return copies[0], copies[1]


def read(path: Path, x: str, y: str) -> list[tuple[float, float]]:
    with open(path, newline="") as f:
        return [(float(r[x]), float(r[y])) for r in csv.DictReader(f) if r.get(y)]


def entry(method: str, precision: str | None = None) -> dict | None:
    """One run's eval returns by frame and, for a learned reward, each session's query vs uniform
    log-likelihood under the policy (PLS's queries should be the more likely at every session)."""
    evals, feedback = record(method, precision)
    if not evals.exists():
        return None
    meta = run_dir(method, precision) / "checkpoint" / "meta.json"
    returns = {int(f): r for f, r in read(evals, "frame", "episode_return")}
    # without the run (a fresh clone), the last evaluation is as far as the record goes
    out = {"frames_done": json.loads(meta.read_text())["frame"] if meta.exists() else max(returns, default=0),
           "eval_return": returns}
    if feedback.exists():
        with open(feedback, newline="") as f:
            sessions = [{k: r[k] for k in ("frame", "sampler", "query_loglik", "uniform_loglik", "reward_acc",
                                           "q_max", "threshold", "reset", "replay_ratio")} for r in csv.DictReader(f)]
        out["sessions"] = sessions
        out["query_above_uniform_every_session"] = all(
            float(r["query_loglik"]) > float(r["uniform_loglik"]) for r in sessions)
        out["resets"] = sum(int(r["reset"]) for r in sessions)
    return out


def summary(methods: list[str]) -> dict[str, dict]:
    return {method: found for method in methods if (found := entry(method)) is not None}


def compare_precision(methods: list[str]) -> None:
    """Per method, bf16 beside fp32 (same seed): a table of eval returns and the final gap, as JSON and a figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from drq_pref.foundations.machine import cpu_name

    OUT.mkdir(parents=True, exist_ok=True)
    for method in methods:
        runs = {p: found for p in ("fp32", "bf16") if (found := entry(method, p)) is not None}
        if not runs:
            print(f"{method}: no precision-comparison run yet")
            continue
        fig, ax = plt.subplots(figsize=(6, 4))
        for precision, run in runs.items():
            frames = sorted(run["eval_return"])
            ax.plot(frames, [run["eval_return"][f] for f in frames], "o-", label=f"{method}, {precision}, seed 1")
            print(f"{method} {precision}: " + "  ".join(f"{f}:{run['eval_return'][f]:.0f}" for f in frames))
        ax.set(xlabel="frames", ylabel="mean eval return (10 episodes)", xlim=(0, FRAMES + 2000),
               title=f"pixel cartpole_balance, {method}: bf16 against fp32")
        ax.legend(loc="lower right", fontsize=8)
        fig.tight_layout()
        fig.savefig(OUT / f"learning_check_precision_{method}.png", dpi=120)
        plt.close(fig)
        common = sorted(set.intersection(*(set(r["eval_return"]) for r in runs.values())))
        result = {"command": "python scripts/check_learning.py --compare-precision --methods " + method,
                  "plotted_on": cpu_name(), "runs": runs,
                  "bf16_minus_fp32": {f: runs["bf16"]["eval_return"][f] - runs["fp32"]["eval_return"][f]
                                      for f in common} if len(runs) == 2 else None}
        (OUT / f"learning_check_precision_{method}.json").write_text(json.dumps(result, indent=1) + "\n")


def plot(methods: list[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    OUT.mkdir(parents=True, exist_ok=True)
    fig, (ax, lik) = plt.subplots(1, 2, figsize=(11, 4), gridspec_kw={"width_ratios": [3, 2]})
    if ANCHOR.exists():
        rows = read(ANCHOR, "frame", "episode_reward")
        frames = sorted({f for f, _ in rows if f <= 100_000})
        ax.plot(frames, [np.mean([r for f2, r in rows if f2 == f]) for f in frames], "k--",
                label="DrQ-v2 published (mean of 10 seeds)")
    colour = {m: f"C{i}" for i, m in enumerate(METHODS)}
    for method in methods:
        evals, feedback = record(method)
        if not evals.exists():
            continue
        if feedback.exists():
            query = read(feedback, "frame", "query_loglik")
            uniform = read(feedback, "frame", "uniform_loglik")
            lik.plot([f for f, _ in query], [v for _, v in query], "o-", color=colour[method],
                     label=f"{method}: its queries")
            lik.plot([f for f, _ in uniform], [v for _, v in uniform], "x:", color=colour[method],
                     label=f"{method}: a uniform draw, same pool")
        ours = read(evals, "frame", "episode_return")
        ax.plot([f for f, _ in ours], [r for _, r in ours], "o-", color=colour[method], label=f"drq_pref {method}, seed 1")
        print(method, "  ".join(f"{int(f)}:{r:.0f}" for f, r in ours))
    ax.axhline(800, color="grey", lw=0.8, ls=":", label="target 800 at 60k (drqv2)")
    ax.set(xlabel="frames", ylabel="mean eval return (10 episodes)", xlim=(0, FRAMES + 2000),
           title="pixel cartpole_balance, 2-core CPU (bf16, fast render)")
    ax.legend(loc="lower right", fontsize=8)
    lik.set(xlabel="frame of the feedback session", ylabel="mean log π(a|s) of the queried segments",
            title="queries' likelihood under the current policy")
    lik.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(OUT / "learning_check_cartpole_balance.png", dpi=120)
    result = summary(methods)
    (OUT / "learning_check_cartpole_balance.json").write_text(json.dumps(result, indent=1) + "\n")
    for method, entry in result.items():
        if "sessions" in entry:
            print(f"{method}: {len(entry['sessions'])} sessions, {entry['resets']} resets, queries more likely than "
                  f"a uniform draw at every session: {entry['query_above_uniform_every_session']}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="learning checks on pixel cartpole_balance")
    parser.add_argument("--methods", nargs="+", default=["drqv2"])
    parser.add_argument("--plot-only", action="store_true")
    parser.add_argument("--threads", type=int, default=2,
                        help="torch threads per run; 1 lets two invocations share a 2-core machine without "
                             "OpenMP spin-waits")
    parser.add_argument("--precision", choices=["bf16", "fp32"],
                        help="the committed runs: bf16 (their default), for CPUs with AMX; fp32 where bf16 is emulated "
                             "(AVX2 only), about 10x faster there. With --compare-precision: train only this one "
                             "(else fp32, then bf16)")
    parser.add_argument("--compare-precision", action="store_true",
                        help="the same method and seed in bf16 and in fp32, in runs and records of their own")
    args = parser.parse_args()
    if args.compare_precision:
        if not args.plot_only:
            for method in args.methods:
                for precision in [args.precision] if args.precision else ["fp32", "bf16"]:
                    train(method, args.threads, precision, compare=True)
        compare_precision(args.methods)
    else:
        if not args.plot_only:
            for method in args.methods:
                train(method, args.threads, args.precision or "bf16")
        plot(args.methods)
