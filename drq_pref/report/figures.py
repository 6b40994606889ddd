"""The report's figures, each a PNG: learning curves as the paper's Figure 8 (mean ± std over seeds, the last
feedback session marked), critic output and reward overestimation, PLS against uniform query likelihood,
CER's resets over time, and the aggregate intervals (rliable's own plot)."""
from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from drq_pref.foundations.folder import Folder
from drq_pref.report.runs import Run

from drq_pref.run.methods import METHODS as METHOD_ORDER


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _by_task_method(runs: Iterable[Run]) -> dict[str, dict[str, list[Run]]]:
    out: dict[str, dict[str, list[Run]]] = defaultdict(lambda: defaultdict(list))
    for run in runs:
        out[run.task][run.method].append(run)
    order = {m: i for i, m in enumerate(METHOD_ORDER)}
    return {t: dict(sorted(ms.items(), key=lambda kv: (order.get(kv[0], 99), kv[0]))) for t, ms in sorted(out.items())}


def mean_std(series: list[tuple[list[float], list[float]]]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Frames, mean, std and count at every frame any seed reached (an unfinished seed stops counting)."""
    values: dict[float, list[float]] = defaultdict(list)
    for frames, ys in series:
        for f, y in zip(frames, ys):
            values[f].append(y)
    frames = np.array(sorted(values))
    stats = [(np.mean(values[f]), np.std(values[f], ddof=1 if len(values[f]) > 1 else 0), len(values[f]))
             for f in frames]
    mean, std, count = (np.array(c) for c in zip(*stats)) if stats else (np.array([]),) * 3
    return frames, mean, std, count


def last_feedback_frame(runs: list[Run]) -> float | None:
    frames = [row["frame"] for run in runs for row in run.feedback if row.get("frame") is not None]
    return max(frames) if frames else None


def _grid(plt, n: int, rows: int = 1):
    fig, axes = plt.subplots(rows, n, figsize=(4.2 * n, 3.2 * rows), squeeze=False)
    return fig, axes


def _per_task(plt, runs: list[Run]):
    """A figure with one panel per task: (fig, axes, [(ax, task, {method: runs})])."""
    grouped = _by_task_method(runs)
    fig, axes = _grid(plt, len(grouped))
    return fig, axes, [(axes[0][j], task, methods) for j, (task, methods) in enumerate(grouped.items())]


def _label(ax, title: str, ylabel: str) -> None:
    ax.set_title(title)
    ax.set_xlabel("frames")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)


Target = tuple[Folder, str]  # a figure's folder and file name: written inside it, never through a link


def _write_png(plt, fig, out: Target, **options: Any) -> Path:
    folder, name = out
    with folder.writing(name) as f:
        fig.savefig(f, format="png", dpi=110, **options)
    plt.close(fig)
    return folder / name


def _save(plt, fig, axes, out: Target, legend_size: int = 7) -> Path:
    axes[0][-1].legend(fontsize=legend_size)
    fig.tight_layout()
    return _write_png(plt, fig, out)


def curves(runs: list[Run], columns: list[tuple[str, str]], out: Target) -> Path:
    """One row per (column, label), one subplot per task, one band per method."""
    plt = _plt()
    grouped = _by_task_method(runs)
    fig, axes = _grid(plt, len(grouped), len(columns))
    for j, (task, methods) in enumerate(grouped.items()):
        feedback_end = last_feedback_frame([r for rs in methods.values() for r in rs])
        for i, (column, label) in enumerate(columns):
            ax = axes[i][j]
            metric = column if column != "score" else next(iter(methods.values()))[0].metric
            for method, group in methods.items():
                frames, mean, std, _ = mean_std([r.curve(metric) for r in group])
                if len(frames):
                    ax.plot(frames, mean, label=f"{method} ({len(group)})")
                    ax.fill_between(frames, mean - std, mean + std, alpha=0.2)
            if feedback_end is not None:
                ax.axvline(feedback_end, color="grey", linestyle="--", linewidth=1)
            _label(ax, task if i == 0 else "",
                   label if column != "score" else ("success rate" if metric == "success" else "return"))
    return _save(plt, fig, axes, out, legend_size=8)


def query_likelihood(runs: list[Run], out: Target) -> Path | None:
    """Mean log-likelihood of the queried segments under the policy, and of a uniform draw from the same pool."""
    with_feedback = [r for r in runs if r.feedback]
    if not with_feedback:
        return None
    plt = _plt()
    fig, axes, panels = _per_task(plt, with_feedback)
    for ax, task, methods in panels:
        for method, group in methods.items():
            for column, style in (("query_loglik", "-"), ("uniform_loglik", ":")):
                frames, mean, _, _ = mean_std([([row["frame"] for row in r.feedback], [row[column] for row in r.feedback])
                                               for r in group])
                ax.plot(frames, mean, style, label=f"{method} {'query' if column == 'query_loglik' else 'uniform'}")
        _label(ax, task, "mean log-likelihood")
    return _save(plt, fig, axes, out)


def resets(runs: list[Run], out: Target) -> Path | None:
    """CER's resets so far at each feedback session, one line per run."""
    cer_runs = [r for r in runs if any(row.get("reset") for row in r.feedback) or r.config.get("cer", {}).get("enabled")]
    if not cer_runs:
        return None
    plt = _plt()
    fig, axes, panels = _per_task(plt, cer_runs)
    for ax, task, methods in panels:
        for method, group in methods.items():
            for run in group:
                frames = [row["frame"] for row in run.feedback]
                ax.step(frames, np.cumsum([row.get("reset") or 0 for row in run.feedback]), where="post",
                        label=f"{method} seed {run.seed}")
        _label(ax, task, "resets so far")
    return _save(plt, fig, axes, out)


def aggregates(estimates: dict[str, dict[str, tuple[float, float, float]]], out: Target) -> Path:
    plt = _plt()
    from rliable import plot_utils

    from drq_pref.report.aggregates import METRICS

    methods = [m for m in METHOD_ORDER if m in estimates] + sorted(set(estimates) - set(METHOD_ORDER))
    points = {m: np.array([estimates[m][k][0] for k in METRICS]) for m in methods}
    intervals = {m: np.array([[estimates[m][k][1] for k in METRICS], [estimates[m][k][2] for k in METRICS]])
                 for m in methods}
    fig, _ = plot_utils.plot_interval_estimates(points, intervals, metric_names=list(METRICS), algorithms=methods,
                                                xlabel="DrQ-v2-normalised score", row_height=0.5,
                                                xlabel_y_coordinate=-0.4)
    return _write_png(plt, fig, out, bbox_inches="tight")
