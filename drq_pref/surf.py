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

from drq_pref.preferences import PreferenceStore, crop_length, read_segments, temporal_crop
from drq_pref.replay import ReplayBuffer
from drq_pref.reward import RewardEnsemble


class SemiSupervised(NamedTuple):
    unlabeled: PreferenceStore  # targets unused
    ratio: int  # μ
    threshold: float
    weight: float  # λ


def pseudo_label_loss(ensemble: RewardEnsemble, member: int, ssl: SemiSupervised, buffer: ReplayBuffer,
                      batch_size: int, crop: int, rng: np.random.Generator) -> torch.Tensor:
    store = ssl.unlabeled
    held = store.held(buffer)
    if len(held) == 0:
        return torch.zeros((), device=ensemble.device)
    chosen = rng.choice(held, size=ssl.ratio * batch_size, replace=True)
    s1, s2 = store.starts_1[chosen], store.starts_2[chosen]
    with torch.no_grad():
        logits = ensemble.pair_logits(member, *read_segments(buffer, s1, store.segment),
                                      *read_segments(buffer, s2, store.segment))
        probs = logits.softmax(-1)
        confidence, label = probs.max(-1)
        mask = (confidence >= ssl.threshold).float()
    length = crop_length(store.segment, store.time_shift, crop, rng) if crop else store.segment
    if crop or store.time_shift:
        s1 = temporal_crop(s1, store.segment, store.time_shift, crop, length, rng)
        s2 = temporal_crop(s2, store.segment, store.time_shift, crop, length, rng)
    logits = ensemble.pair_logits(member, *read_segments(buffer, s1, length), *read_segments(buffer, s2, length))
    return ssl.weight * (F.cross_entropy(logits, label, reduction="none") * mask).mean()
