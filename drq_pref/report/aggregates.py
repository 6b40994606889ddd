"""The paper's aggregate metrics (its Figure 16) through rliable: IQM, median, mean and optimality gap of
DrQ-v2-normalised final scores, with 95 % stratified bootstrap intervals."""
from __future__ import annotations

from collections import defaultdict

import numpy as np

from drq_pref.report.runs import Run

METRICS = ("IQM", "Median", "Mean", "Optimality gap")
BASELINE = "drqv2"


def normalised_scores(runs: list[Run], baseline: str = BASELINE) -> tuple[dict[str, np.ndarray], list[str], list[str]]:
    """method -> (seeds x tasks) final scores divided by the baseline's mean final score on each task.

    Only finished runs count. A task enters when the baseline has a non-zero score there; a method enters with the seeds it has on every
    task (rliable needs a full matrix). Returns the matrices, the tasks, and notes on what was left out."""
    finals: dict[tuple[str, str], dict[int, float]] = defaultdict(dict)
    for run in runs:
        if run.finished and run.final_score is not None:  # a run under way is not at its final score yet
            finals[run.task, run.method][run.seed] = run.final_score
    notes, tasks = [], []
    for task in sorted({t for t, _ in finals}):
        base = list(finals.get((task, baseline), {}).values())
        if not base:
            notes.append(f"{task}: no {baseline} run to normalise by; left out of the aggregates")
        elif np.mean(base) == 0:
            notes.append(f"{task}: {baseline} scores 0; left out of the aggregates (nothing to normalise by)")
        else:
            tasks.append(task)
    out = {}
    for method in sorted({m for _, m in finals}):
        seeds = set.intersection(*(set(finals.get((t, method), {})) for t in tasks)) if tasks else set()
        if not seeds:
            if tasks:
                notes.append(f"{method}: no seed with a score on every task ({', '.join(tasks)}); left out")
            continue
        scale = np.array([np.mean(list(finals[t, baseline].values())) for t in tasks])
        out[method] = np.array([[finals[t, method][s] for t in tasks] for s in sorted(seeds)]) / scale
    return out, tasks, notes


def aggregate_func(scores: np.ndarray) -> np.ndarray:
    from rliable import metrics

    return np.array([metrics.aggregate_iqm(scores), metrics.aggregate_median(scores),
                     metrics.aggregate_mean(scores), metrics.aggregate_optimality_gap(scores)])


def interval_estimates(scores: dict[str, np.ndarray], reps: int = 2000, seed: int = 0
                       ) -> dict[str, dict[str, tuple[float, float, float]]]:
    """method -> metric -> (point, low, high) with a 95 % stratified bootstrap over runs of each task."""
    import warnings

    from rliable import library

    with warnings.catch_warnings():  # arch's notice that it will move to numpy Generators, not ours to act on
        warnings.simplefilter("ignore", FutureWarning)
        points, intervals = library.get_interval_estimates(scores, aggregate_func, reps=reps,
                                                           random_state=np.random.RandomState(seed))
    return {method: {name: (float(points[method][i]), float(intervals[method][0, i]), float(intervals[method][1, i]))
                     for i, name in enumerate(METRICS)} for method in scores}
