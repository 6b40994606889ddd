"""`drq-pref-report SWEEP_DIR`: a markdown report with PNG figures of every run under SWEEP_DIR.

Learning curves per task (mean ± std over seeds, the last feedback session dashed), critic output and reward
overestimation, PLS against uniform query likelihood, CER's resets, and the paper's aggregate metrics (IQM,
median, mean, optimality gap of DrQ-v2-normalised final scores, 95 % stratified bootstrap, through rliable), and
people's agreement in `teacher=human` runs (per session and per annotator).
It works on a sweep still running and says what is missing. Writes SWEEP_DIR/report/ (or --out).
"""
from __future__ import annotations

import argparse
import json
import time
from collections import defaultdict
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> None:
    from drq_pref.cli.command import command_parser

    parser = command_parser("drq-pref-report", __doc__)
    parser.add_argument("sweep_dir", type=Path, help="a sweep's folder (or any folder holding runs)")
    parser.add_argument("--out", type=Path, help="default: SWEEP_DIR/report")
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap resamples")
    parser.add_argument("--baseline", default="drqv2", help="the method scores are normalised by")
    args = parser.parse_args(argv)
    from drq_pref.foundations.errors import DrqPrefError, exit_with_error

    try:
        print(f"report written to {write_report(args.sweep_dir, args.out, args.reps, args.baseline)}")
    except OSError as exc:  # an unwritable --out, a sweep directory gone
        where = f" {exc.filename}" if exc.filename else ""
        exit_with_error("drq-pref-report", f"could not write or read{where}: {exc.strerror or exc}")
    except DrqPrefError as exc:
        exit_with_error("drq-pref-report", exc)


FIGURES = ("aggregates.png", "learning_curves.png", "critic_and_overestimation.png", "query_loglik.png", "resets.png")


def _fmt(value: float) -> str:
    return f"{value:.3g}" if abs(value) < 1000 else f"{value:.0f}"


def write_report(sweep_dir: Path, out: Path | None, reps: int, baseline: str) -> Path:
    from drq_pref.foundations.errors import DrqPrefError
    from drq_pref.foundations.folder import Folder
    from drq_pref.foundations.text import for_markdown
    from drq_pref.report import figures
    from drq_pref.report.agreement import agreement_section
    from drq_pref.report.aggregates import METRICS, interval_estimates, normalised_scores
    from drq_pref.report.runs import expected_grid, find_runs

    if not sweep_dir.is_dir():
        raise DrqPrefError(f"{sweep_dir} is not a directory")
    runs, notes = find_runs(sweep_dir)
    if not runs:
        raise DrqPrefError(f"no runs under {sweep_dir} (a run is a directory with run_info.json)")
    folder = (Folder.open(out, create=True, what="--out") if out is not None else
              Folder.open(sweep_dir, what="sweep").sub("report", create=True, what="the report's folder"))
    for name in ("report.md", "report.json", *FIGURES):  # a link at any of them: refused before anything is written
        folder.expect(name)
    md = for_markdown  # every name and note below may be a stranger's: shown as written, never as markup
    lines = [f"# Report: {md(sweep_dir)}", "", f"{len(runs)} runs, read {time.strftime('%Y-%m-%d %H:%M')}.", ""]

    expected = expected_grid(sweep_dir)
    found = {(r.task, r.method, r.seed) for r in runs}
    missing = sorted(expected - found) if expected else []
    unfinished = sorted((r for r in runs if not r.finished), key=lambda r: (r.task, r.method, r.seed))
    if missing or unfinished or notes:
        lines += ["## Missing", ""]
        lines += [f"- not started: {md(t)} / {md(m)} / seed {s}" for t, m, s in missing]
        lines += [f"- unfinished: {r.shown} {md(r.stands_at)}" for r in unfinished]
        lines += [f"- {md(note)}" for note in notes]
        lines.append("")

    finals: dict[tuple[str, str], list[float]] = defaultdict(list)
    for run in sorted(runs, key=lambda r: r.seed):
        if run.finished and run.final_score is not None:
            finals[run.task, run.method].append(run.final_score)
    tasks = sorted({t for t, _ in finals})
    methods = [m for m in figures.METHOD_ORDER if any((t, m) in finals for t in tasks)]
    methods += sorted({m for _, m in finals} - set(methods))
    lines += ["## Final scores", "", "Last evaluation of each finished run (return; success rate on Meta-World), "
              "mean ± sample std over seeds (n).", "", "| method | " + " | ".join(map(md, tasks)) + " |", "|---" * (len(tasks) + 1) + "|"]
    for method in methods:
        cells = []
        for task in tasks:
            v = finals.get((task, method))
            spread = f" ± {_fmt(float(np.std(v, ddof=1)))}" if len(v) > 1 else ""  # no spread from one run
            cells.append(f"{_fmt(float(np.mean(v)))}{spread} ({len(v)})" if v else "–")
        lines.append(f"| {md(method)} | " + " | ".join(cells) + " |")
    lines.append("")

    diverged = sorted((r for r in runs if r.divergences), key=lambda r: (r.task, r.method, r.seed))
    if diverged:  # every run with an event, scored or not: an aggregate never loses the runs that struggled unseen
        lines += ["## Divergence events", "", "Runs whose guard logged an event (divergence.csv), beside their score; "
                  "runs trained on are in the scores above.", "",
                  "| run | score | events | first event | actions |", "|---|---|---|---|---|"]
        for r in diverged:
            first = r.divergences[0]
            score = _fmt(r.final_score) if r.finished and r.final_score is not None else r.stands_at
            actions = ", ".join(sorted({e.get("action") or "?" for e in r.divergences}))
            lines.append(f"| {r.shown} | {md(score)} | {len(r.divergences)} | frame "
                         f"{md(first.get('frame'))}: {md(first.get('reason'))} | {md(actions)} |")
        lines.append("")

    agreement_lines, agreement = agreement_section(runs)
    lines += agreement_lines

    scores, agg_tasks, agg_notes = normalised_scores(runs, baseline)
    estimates = interval_estimates(scores, reps=reps) if scores else {}
    lines += ["## Aggregate metrics", "", f"Final scores divided by {md(baseline)}'s mean on each task "
              f"({', '.join(map(md, agg_tasks)) or 'none'}); point estimate [95 % stratified bootstrap interval, {reps} "
              f"resamples], by rliable.", ""]
    if estimates:
        lines += ["| method | runs | " + " | ".join(METRICS) + " |", "|---" * (len(METRICS) + 2) + "|"]
        for method, values in estimates.items():
            cells = [f"{_fmt(p)} [{_fmt(lo)}, {_fmt(hi)}]" for p, lo, hi in (values[k] for k in METRICS)]
            lines.append(f"| {md(method)} | {scores[method].shape[0]}×{scores[method].shape[1]} | " + " | ".join(cells) + " |")
        figures.aggregates(estimates, (folder, "aggregates.png"))
        lines += ["", "![aggregate metrics](aggregates.png)"]
    lines += [f"- {md(note)}" for note in agg_notes] + [""]

    lines += ["## Curves", ""]
    figures.curves(runs, [("score", "score")], (folder, "learning_curves.png"))
    lines += ["Learning curves (mean ± sample std over seeds, unfinished runs as far as they got; dashed: the "
              "last feedback session).", "",
              "![learning curves](learning_curves.png)", ""]
    figures.curves(runs, [("critic_q", "mean critic Q"), ("reward_overestimation", "(R̂ − R) / R")],
                   (folder, "critic_and_overestimation.png"))
    lines += ["Critic output on evaluation episodes, and the learned reward's overestimation of the return.", "",
              "![critic and overestimation](critic_and_overestimation.png)", ""]
    if figures.query_likelihood(runs, (folder, "query_loglik.png")):
        lines += ["Mean log-likelihood under the current policy of the queried segments (solid) and of a uniform "
                  "draw from the same pool (dotted), per feedback session.", "", "![query likelihood](query_loglik.png)", ""]
    if figures.resets(runs, (folder, "resets.png")):
        lines += ["CER's resets so far, per run.", "", "![resets](resets.png)", ""]
    folder.write("report.md", "\n".join(lines) + "\n")
    summary = {"runs": len(runs), "missing": [list(m) for m in missing],
               "unfinished": [[r.task, r.method, r.seed, r.frame] for r in unfinished],
               "final_scores": {f"{t}/{m}": v for (t, m), v in finals.items()},
               "divergences": [[r.task, r.method, r.seed, len(r.divergences)] for r in diverged],
               "aggregate_tasks": agg_tasks, "aggregates": estimates, "agreement": agreement}
    folder.write("report.json", json.dumps(summary, indent=1) + "\n")
    return folder / "report.md"


if __name__ == "__main__":
    main()
