"""Training on a preference dataset (`reward.pretrain_from=DIR`): the ensemble learns a dataset in the dataset
format before the run's first feedback session, so that the first episodes' rewards already come from people's (or a teacher's) earlier labels.

The dataset's pairs train the ensemble once, by the run's own reward learner, from a replay buffer rebuilt from the
dataset (`dataset.to_replay`), with a generator of its own (the sessions' draws stay those of a run without it).
Its labels are logged apart (`dataset_training.csv`) and not counted against `feedback.max_feedback`; the sessions
after it train on the run's own labels only. Not to be confused with the agent's unsupervised pre-training
(`rl/unsupervised.py`), which learns no reward.
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np

DATASET_TRAINING_FIELDS = ("frame", "dataset", "pairs", "labels", "reward_acc", "reward_epochs", "reward_train_s")
SEED_OFFSET = 4242  # the dataset training's own random stream


def fitting_dataset(path: str, task_name: str, segment: int, time_shift: int, frame_stack: int, image_size: int,
                    action_dim: int, action_repeat: int, render_quality: str | None = None) -> Any:
    """The dataset at `path`, checked against the run (task, segment, window, frames, actions) from its description
    before any of its arrays is read, then whole. The task must be the run's own, which the user typed: a task the
    dataset names is never built, so nothing it names is imported."""
    from drq_pref.preference.dataset import check_fits, load_dataset

    return load_dataset(path, check=lambda described: check_fits(
        described, task_name, segment, time_shift, frame_stack, image_size, action_dim, action_repeat,
        render_quality))


def train_on_dataset(feedback: Any, dataset: Any, seed: int, frame: int) -> dict[str, Any]:
    """Train `feedback`'s ensemble on `dataset` by its reward learner; the row for dataset_training.csv."""
    from drq_pref.preference.dataset import to_replay

    buffer, store = to_replay(dataset, seed=seed)
    rng = np.random.default_rng(seed + SEED_OFFSET)
    started = time.perf_counter()
    with feedback.timer.section("training on a preference dataset"), feedback.timer.phase("reward_train"):
        training = feedback.learner.train(feedback.ensemble, store, buffer, rng, None, None)
    labels = len(next(iter(dataset.labels.values()), []))
    return {"frame": frame, "dataset": str(dataset.path), "pairs": len(store), "labels": labels,
            "reward_acc": training.accuracy, "reward_epochs": training.epochs,
            "reward_train_s": time.perf_counter() - started}
