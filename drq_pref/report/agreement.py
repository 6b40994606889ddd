"""People's agreement in a sweep's `teacher=human` runs: per feedback session from feedback.csv (the columns
drq_pref/human/agreement.py fills), per annotator from the run's label store, read without writing it."""
from __future__ import annotations

import math
import sqlite3
from typing import Any

from drq_pref.human.agreement import COHEN_NAMES, STAT_FIELDS, finite, session_agreement
from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.folder import Folder
from drq_pref.foundations.text import for_markdown
from drq_pref.human.label_db import LABELS, STORE, read_store
from drq_pref.report.runs import Run


def _cell(value: Any, share: bool = False) -> str:
    if not isinstance(value, (int, float)) or math.isnan(value):
        return "–"
    return f"{100 * value:.0f} %" if share else f"{value:.3g}"


def _count(value: Any) -> str:
    return str(int(value)) if isinstance(value, (int, float)) and math.isfinite(value) else "–"


def human_sessions(run: Run) -> list[dict[str, Any]]:
    """The sessions of a run whose teacher gave agreement columns (a number of labels per pair)."""
    return [row for row in run.feedback
            if isinstance(row.get("labels_per_pair"), float) and math.isfinite(row["labels_per_pair"])]


def annotators(run: Run) -> dict[str, dict[str, Any]] | None:
    """Each annotator over the whole run (every session's pairs pooled), or None without a readable store."""
    try:
        labels = Folder.open(run.path, what="run directory").sub(LABELS, what="label folder")
        if labels.kind(STORE) is None:
            return None
        view = read_store(labels)
    except (DrqPrefError, sqlite3.Error):  # a link, a folder, no store of ours: the section goes without it
        return None
    return session_agreement(view.labels, view.oracle)["per_annotator"]


def agreement_section(runs: list[Run]) -> tuple[list[str], dict[str, Any]]:
    """The report's markdown lines (none when no run had people label) and report.json's `agreement`."""
    people = sorted((r for r in runs if human_sessions(r)), key=lambda r: (r.task, r.method, r.seed))
    if not people:
        return [], {}
    lines = ["## People's agreement", "",
             "Per feedback session of each `teacher=human` run (feedback.csv): k labels per pair, annotators, mean "
             "pairwise Cohen's κ, Fleiss' κ, the share of answers equal to their pair's majority and of majorities "
             "equal to the oracle's label by true return; skips never count, – is undefined (one category only, "
             f"or nothing compared). Cohen's κ, one for every two annotators, is given up to {COHEN_NAMES} "
             "annotators; past that, Fleiss' κ alone.", "",
             "| run | session | frame | k | annotators | Cohen κ | Fleiss κ | with majority | with oracle |",
             "|---|---|---|---|---|---|---|---|---|"]
    summary: dict[str, Any] = {}
    per = {run.path: annotators(run) for run in people}
    for run in people:
        rows = human_sessions(run)
        for row in rows:
            lines.append(f"| {run.shown} | {_count(row.get('session'))} | {_count(row.get('frame'))} | "
                         f"{_count(row['labels_per_pair'])} | {_count(row.get('annotators'))} | "
                         f"{_cell(row.get('cohen_kappa'))} | {_cell(row.get('fleiss_kappa'))} | "
                         f"{_cell(row.get('majority_agreement'), True)} | {_cell(row.get('oracle_agreement'), True)} |")
        summary[f"{run.task}/{run.method}/{run.seed}"] = {
            "sessions": [finite({k: row.get(k) for k in ("session", "frame", *STAT_FIELDS)}) for row in rows],
            "annotators": finite(per[run.path])}
    lines.append("")
    each = [(run, who) for run in people for who in sorted((per[run.path] or {}).items())]
    if each:
        lines += ["Per annotator over all of a run's sessions (its label store): answers, skips, mean Cohen's κ "
                  "with each other annotator, agreement with the majority and with the oracle.", "",
                  "| run | annotator | labels | skips | Cohen κ | with majority | with oracle |",
                  "|---|---|---|---|---|---|---|"]
        for run, (name, s) in each:
            shown = for_markdown(name)  # a handed-over store's names: no check of ours may have seen them
            lines.append(f"| {run.shown} | {shown} | {s['labels']} | {s['skips']} | {_cell(s['cohen_kappa'])} | "
                         f"{_cell(s['majority_agreement'], True)} | {_cell(s['oracle_agreement'], True)} |")
        lines.append("")
    return lines, summary
