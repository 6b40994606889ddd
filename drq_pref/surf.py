"""SURF's semi-supervised reward learning (Park et al. 2022): confident pseudo-labels on unlabelled pairs.

Each feedback session also draws μ·K unlabelled pairs from the query buffer (indices only). During reward
training every labelled minibatch of B pairs comes with μ·B unlabelled ones; a member labels them itself on
the central segments and learns, with weight λ, from those it is confident about (max P ≥ threshold),
on a temporal crop of the same pair.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F

from drq_pref.preferences import PreferenceStore, read_segments
from drq_pref.replay import ReplayBuffer
from drq_pref.reward import RewardEnsemble
from drq_pref.temporal_augmentation import crop_masks, cropped_logits, window_length


class SemiSupervised(NamedTuple):
    unlabeled: PreferenceStore  # targets unused
    ratio: int  # μ
    threshold: float
    weight: float  # λ


def draw_unlabeled(ssl: SemiSupervised, buffer: ReplayBuffer, count: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of `count` unlabelled pairs (with replacement) whose windows the buffer still holds."""
    held = ssl.unlabeled.held(buffer)
    return rng.choice(held, size=count, replace=True) if len(held) else held


def pseudo_label_loss(ensemble: RewardEnsemble, member: int, ssl: SemiSupervised, buffer: ReplayBuffer,
                      chosen: np.ndarray, crop: int, rng: np.random.Generator) -> torch.Tensor:
    """λ × the masked cross-entropy of one temporal crop of each chosen pair against the member's own
    confident labels (mean over the pairs)."""
    store = ssl.unlabeled
    if len(chosen) == 0:
        return torch.zeros((), device=ensemble.device)
    shift, window = store.time_shift, window_length(store.segment, store.time_shift)
    r1, r2 = ensemble.pair_rewards(member, *read_segments(buffer, store.starts_1[chosen] - shift, window),
                                   *read_segments(buffer, store.starts_2[chosen] - shift, window))
    with torch.no_grad():  # pseudo-labels from the central, unaugmented segments
        central = torch.stack([r1[:, shift:shift + store.segment].sum(-1), r2[:, shift:shift + store.segment].sum(-1)],
                              dim=-1)
        confidence, label = central.softmax(-1).max(-1)
        mask = (confidence >= ssl.threshold).float()
    if crop or shift:
        logits = cropped_logits(r1, r2, *crop_masks(len(chosen), store.segment, shift, crop, 1, rng))
    else:
        logits = torch.stack([r1.sum(-1), r2.sum(-1)], dim=-1)
    return ssl.weight * (F.cross_entropy(logits, label, reduction="none") * mask).mean()
