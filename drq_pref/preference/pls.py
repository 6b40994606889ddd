"""PLS, policy likelihood-based query sampling (paper Algorithm 1): the sampling weights.

Candidates are ranked by the mean log-likelihood of their stored actions under the current actor; rank 1 is
the most likely. A candidate is drawn with probability p(i) = w_i^α / Σ_j w_j^α, w_i = 1 / rank_i.
"""
from __future__ import annotations

import numpy as np

from drq_pref.foundations.errors import DrqPrefError


def pls_probabilities(log_likelihoods: np.ndarray, alpha: float = 1.0) -> np.ndarray:
    if alpha < 0:
        raise DrqPrefError(f"sampler.alpha must be non-negative, got {alpha}")
    ll = np.asarray(log_likelihoods, np.float64).reshape(-1)
    if ll.size == 0 or not np.all(np.isfinite(ll)):
        raise DrqPrefError("PLS needs at least one finite log-likelihood")
    # rank 1 + (how many are more likely): equal likelihoods share a rank, so the order of the pool cannot favour
    # one of two equally likely candidates (a pool drawn with replacement can hold the same segment twice)
    ascending = np.sort(ll)
    rank = 1.0 + (ll.size - np.searchsorted(ascending, ll, side="right"))
    weights = rank ** -alpha
    return weights / weights.sum()
