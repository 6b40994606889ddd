"""A reward ensemble judged on preferences it did not train on: the share of held-out labelled pairs it orders as
the labels do, and (where the segments carry the environment's reward) how often it agrees with the true return.

An `equal` label (target 0.5) and a tie in the true return are left out of each score, as they have no order."""
from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np


class HeldOut(NamedTuple):
    pairs: int  # held-out pairs with an order (target 0 or 1)
    accuracy: float  # of those, the share the ensemble's mean P(second preferred) puts on the labelled side
    true_reward_pairs: int  # held-out pairs whose true returns differ
    true_reward_agreement: float  # of those, the share the ensemble orders as the true return does (NaN: none)


def split(n: int, fraction: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(train, held out) pair indices, the held-out share `fraction` of n (at least one of each when n >= 2)."""
    order = rng.permutation(n)
    held = min(max(int(round(fraction * n)), 1), n - 1) if n >= 2 else 0
    return np.sort(order[held:]), np.sort(order[:held])


def judge(ensemble: Any, buffer: Any, starts_1: np.ndarray, starts_2: np.ndarray, targets: np.ndarray,
          segment: int) -> HeldOut:
    """Scores on the pairs' segments (not their augmented windows) as stored in `buffer`."""
    obs_1, act_1, true_1 = buffer.window(starts_1, segment, "obs", "action", "true_reward")
    obs_2, act_2, true_2 = buffer.window(starts_2, segment, "obs", "action", "true_reward")
    second = ensemble.preference_probabilities(obs_1, act_1, obs_2, act_2).mean(0) > 0.5
    ordered = targets != 0.5
    accuracy = float((second[ordered] == (targets[ordered] > 0.5)).mean()) if ordered.any() else float("nan")
    r1, r2 = true_1.sum(1), true_2.sum(1)
    differ = r1 != r2
    agreement = float((second[differ] == (r2 > r1)[differ]).mean()) if differ.any() else float("nan")
    return HeldOut(int(ordered.sum()), accuracy, int(differ.sum()), agreement)
