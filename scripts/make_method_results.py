"""Each method page's measured results, drawn from the committed records in docs/results/ (never typed by hand).

For every method: its wall-clock ratio to DrQ-v2 beside the paper's Table 15 (the `drq-pref-wallclock` records),
and, where a learning run was made, its evaluation returns on pixel cartpole (the `check_learning.py` records),
as a Markdown fragment `docs/results/methods/METHOD.md` that the method page includes and a figure
`docs/results/methods/METHOD.png`. Each table says the command, the machine, the date and the settings that
differ from the defaults, as the run that made it did.

    python scripts/make_method_results.py            # fragments and figures
    python scripts/make_method_results.py --check    # fails if a fragment differs from the records (no figures)
"""
from __future__ import annotations

import argparse
import csv
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
OUT = RESULTS / "methods"
METHODS = ("drqv2", "pebble", "surf", "qpa", "policer")
NAMES = {"drqv2": "DrQ-v2", "pebble": "PEBBLE", "surf": "SURF", "qpa": "QPA", "policer": "PoLiCER"}


@dataclass(frozen=True)
class Made:
    """How a record was made: what a reader needs to weigh its numbers."""

    command: str
    machine: str
    date: str
    differs: str  # the settings that differ from the defaults

    def lines(self) -> list[str]:
        return [f"- Command: `{self.command}`", f"- Machine: {self.machine}", f"- Date: {self.date}",
                f"- Settings that differ from the defaults: {self.differs}"]


XEON = "2-core Intel Xeon (AMX-BF16, AVX512-BF16), no GPU, torch 2.13.0+cpu, Mesa llvmpipe through EGL"
WALLCLOCK = Made(
    command="drq-pref-wallclock --frames 5000 --tasks TASK --methods drqv2 pebble surf qpa policer "
            "-- precision=bf16 render_quality=fast num_threads=1",
    machine=XEON + ", one torch thread a run, two runs at a time",
    date="2026-12-16",
    differs="`precision=bf16 render_quality=fast num_threads=1`; 5,000 frames measured with the paper's "
            "feedback settings, the full budget projected from them by the cost model")
WALLCLOCK_AMD = ("Window Open's SURF row is from a 2-core AMD EPYC (AVX2, fp32) run of the same day, against "
                 "that machine's own DrQ-v2; it was not measured on the Intel Xeon.")
LEARNING_FEEDBACK = ("`feedback.every_frames=10000 feedback.max_feedback=120 feedback.queries_per_session=20 "
                     "feedback.segment=25`")


@dataclass(frozen=True)
class Curve:
    """One learning run's evaluation returns, as committed."""

    label: str
    eval_csv: str
    made: Made
    feedback_csv: str | None = None


def learning(method: str, differs: str, threads: int, date: str) -> Made:
    return Made(command=f"python scripts/check_learning.py --methods {method}"
                        + (" --threads 1" if threads == 1 else ""),
                machine=XEON + f", {threads} torch thread{'s' if threads > 1 else ''}",
                date=date,
                differs="`task=cartpole_balance seed=1 num_train_frames=60000 precision=bf16 render_quality=fast "
                        "eval_every_frames=10000 num_eval_episodes=10`" + differs)


CURVES: dict[str, list[Curve]] = {
    "drqv2": [
        Curve("DrQ-v2, true reward, 60k frames (bf16)", "learning_check_cartpole_balance_drqv2_eval.csv",
              learning("drqv2", "", 2, "2026-12-14/15")),
        Curve("DrQ-v2, true reward, batch 64 (fp32)", "first_run_step_eval.csv", Made(
            command="python scripts/check_first_run_step.py",
            machine="2-core AMD EPYC (AVX-512, avx512_bf16, no AMX), no GPU, torch 2.13.0+cpu, Mesa llvmpipe "
                    "through EGL, 2 torch threads",
            date="2026-12-25",
            differs="`task=cartpole_balance batch_size=64 num_train_frames=40000 render_quality=fast "
                    "eval_every_frames=5000` (the first-run page's learning step; resumed once, at 30k frames)")),
    ],
    "pebble": [
        Curve("PEBBLE, 120 oracle labels", "learning_check_cartpole_balance_pebble_eval.csv",
              learning("pebble", ", " + LEARNING_FEEDBACK + ", and `sampler.name=disagreement` after the first "
                       "session (the default then; uniform now, as the authors' pixel code)", 1, "2026-12-15"),
              "learning_check_cartpole_balance_pebble_feedback.csv"),
    ],
    "policer": [
        Curve("PoLiCER, 120 oracle labels", "learning_check_cartpole_balance_policer_eval.csv",
              learning("policer", ", " + LEARNING_FEEDBACK + " (no CER reset fired: Q_max stayed under β₀)", 1,
                       "2026-12-15"),
              "learning_check_cartpole_balance_policer_feedback.csv"),
    ],
}
REFERENCE = CURVES["drqv2"][0]  # the true-reward run the preference methods are read against


def rows(name: str) -> list[dict[str, str]]:
    with open(RESULTS / name, newline="") as f:
        return list(csv.DictReader(f))


def returns(curve: Curve) -> dict[int, float]:
    return {int(float(r["frame"])): float(r["episode_return"]) for r in rows(curve.eval_csv) if r["episode_return"]}


def thousands(frame: int) -> str:
    return f"{frame // 1000}k" if frame else "0"


def learning_table(method: str) -> list[str]:
    curves = CURVES.get(method, [])
    if not curves:
        return []
    shown = curves + ([REFERENCE] if method != "drqv2" else [])
    frames = sorted(set().union(*(returns(c) for c in shown)))
    out = ["### Learning on pixel cartpole balance", "",
           "Mean evaluation return (10 episodes, of 1000) by frames of training, one seed:", "",
           "| run | " + " | ".join(thousands(f) for f in frames) + " |",
           "|---|" + "---|" * len(frames)]
    for curve in shown:
        got = returns(curve)
        out.append(f"| {curve.label} | " + " | ".join(f"{got[f]:.0f}" if f in got else "–" for f in frames) + " |")
    out += ["", f"![{NAMES[method]}'s evaluation return and wall-clock ratio](../results/methods/{method}.png)", ""]
    for curve in curves:
        out += [f"{curve.label}:", "", *curve.made.lines(), ""]
        if curve.feedback_csv and method == "policer":
            out += likelihood_table(curve.feedback_csv)
    return out


def likelihood_table(feedback_csv: str) -> list[str]:
    """PLS's claim, session by session: its queries are more likely under the current policy than a uniform draw."""
    sessions = rows(feedback_csv)
    return ["Mean log-likelihood of the queried segments under the policy at each feedback session (PLS's queries "
            "against a uniform draw from the same candidate pool):", "",
            "| session at frame | " + " | ".join(f"{int(float(s['frame'])):,}" for s in sessions) + " |",
            "|---|" + "---|" * len(sessions),
            "| PLS's queries | " + " | ".join(f"{float(s['query_loglik']):.3f}" for s in sessions) + " |",
            "| uniform draw | " + " | ".join(f"{float(s['uniform_loglik']):.3f}" for s in sessions) + " |", ""]


def wallclock(method: str) -> list[dict[str, str]]:
    found = [r for r in rows("wallclock_intel_runs/wallclock.csv") if r["method"] == method]
    tasks = {r["task"] for r in found}
    found += [r for r in rows("wallclock_amd_runs/wallclock.csv")
              if r["method"] == method and r["task"] not in tasks and r["task"] == "window_open"]
    return found


def wallclock_table(method: str) -> list[str]:
    found = wallclock(method)
    reset = method == "policer"
    out = ["### Wall-clock against DrQ-v2 (the paper's Table 15)", "",
           "Training time of the full budget (1M frames; Window Open 800k) as a multiple of DrQ-v2's on the same "
           "machine, beside the paper's GPU figure:", "",
           "| task | × DrQ-v2 here" + (", a CER reset at every session | × with no reset | " if reset else " | ") + "paper × | projected hours here |",
           "|---|---|" + ("---|" if reset else "") + "---|---|"]
    for r in found:
        amd = "AMD" in r["machine"]
        out.append(f"| {r['task']}{' ¹' if amd else ''} | {float(r['ratio_to_drqv2']):.2f} | "
                   + (f"{float(r['ratio_no_reset']):.2f} | " if reset else "")
                   + f"{float(r['paper_ratio']):.2f} | {float(r['projected_h']):.0f} |")
    out += ["", *WALLCLOCK.lines()]
    if any("AMD" in r["machine"] for r in found):
        out += ["", "¹ " + WALLCLOCK_AMD]
    if reset:
        out += ["", "The projection's bounds: a reset at every feedback session (each retrains the reward heads "
                "and relabels the buffer again), and none; a run's own resets fall between."]
    out += ["", "On a 2-core CPU an agent update is nearly all of DrQ-v2's time, so the absolute hours say little "
            "about a GPU; the ratios are the comparable part. More in [Results](../results.md)."]
    if method == "drqv2":
        out[-1] = ("DrQ-v2 is the reference (1.00); the hours are those of a 2-core CPU, where an agent update is "
                   "nearly all of the time. More in [Results](../results.md).")
    return out


def fragment(method: str) -> str:
    lines = ["<!-- made by scripts/make_method_results.py from the records in docs/results/; "
             "run it again after a new record -->", ""]
    lines += learning_table(method)
    if not CURVES.get(method):
        lines += ["No learning run of this method has been recorded on these machines yet: its numerics are "
                  "checked against the authors' code step by step instead (the [fidelity table](../fidelity.md)).",
                  "", f"![{NAMES[method]}'s wall-clock ratio](../results/methods/{method}.png)", ""]
    lines += wallclock_table(method)
    return "\n".join(lines) + "\n"


def figure(method: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    curves = CURVES.get(method, [])
    fig, axes = plt.subplots(1, 2 if curves else 1, figsize=(10 if curves else 5, 3.6), squeeze=False)
    if curves:
        ax = axes[0][0]
        for i, curve in enumerate(curves + ([REFERENCE] if method != "drqv2" else [])):
            got = returns(curve)
            style = "o-" if i < len(curves) else "k--"
            ax.plot(list(got), list(got.values()), style, label=curve.label)
        ax.set(xlabel="frames", ylabel="mean eval return (10 episodes)", ylim=(0, 1050),
               title="pixel cartpole balance, one seed, 2-core CPU")
        ax.legend(loc="lower right", fontsize=8)
    bars = axes[0][-1]
    found = wallclock(method)
    x = np.arange(len(found))
    shown = [("ratio_to_drqv2", "here (2-core CPU)" + (", a reset every session" if method == "policer" else ""))]
    shown += [("ratio_no_reset", "here, no reset")] if method == "policer" else []
    shown += [("paper_ratio", "paper (GPU)")]
    width = 0.8 / len(shown)
    for i, (column, label) in enumerate(shown):
        bars.bar(x + (i - (len(shown) - 1) / 2) * width, [float(r[column]) for r in found], width, label=label)
    bars.axhline(1.0, color="grey", lw=0.8)
    bars.set_xticks(x, [r["task"] for r in found])
    bars.set(ylabel="× DrQ-v2's wall-clock", title=f"{NAMES[method]}: cost against DrQ-v2")
    bars.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(OUT / f"{method}.png", dpi=110)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description="each method page's measured results, from the committed records")
    parser.add_argument("--check", action="store_true",
                        help="compare the committed fragments with the records and exit 1 on a difference")
    args = parser.parse_args()
    stale = []
    for method in METHODS:
        text, path = fragment(method), OUT / f"{method}.md"
        if args.check:
            if not path.exists() or path.read_text() != text:
                stale.append(str(path.relative_to(ROOT)))
            continue
        OUT.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        figure(method)
        print(f"wrote {path.relative_to(ROOT)} and {method}.png")
    if stale:
        print("out of date with the records (run python scripts/make_method_results.py): " + ", ".join(stale))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
