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


class PseudoLabels(NamedTuple):
    loss: torch.Tensor | None  # None when no pair is confident: nothing to backpropagate
    confident: int  # pairs of those chosen that got a pseudo-label


# A pass without gradients costs about half of one with them (the reward encoder in bf16 on one CPU thread: 0.18
# against 0.36 s for 240 frames), so labelling first and forwarding the confident pairs again pays while under
# about half of the pairs are confident.
TWO_PASS_BELOW = 0.5


def pseudo_label_loss(ensemble: RewardEnsemble, member: int, ssl: SemiSupervised, buffer: ReplayBuffer,
                      chosen: np.ndarray, crop: int, rng: np.random.Generator,
                      expected_share: float = 0.0) -> PseudoLabels:
    """λ × the cross-entropy of one temporal crop of each chosen pair against the member's own confident
    labels, summed over the confident pairs and divided by all chosen (a mask over the chosen pairs).

    Unconfident pairs carry no gradient. While few pairs are expected to be confident (`expected_share`, the
    caller's running estimate; at a 0.99 threshold, much of training) the labels come from a pass without
    gradients and only the confident pairs are forwarded again and backpropagated; otherwise one pass with
    gradients serves both. The loss and its gradient are the same either way.
    """
    store = ssl.unlabeled
    if len(chosen) == 0:
        return PseudoLabels(None, 0)
    shift, window = store.time_shift, window_length(store.segment, store.time_shift)

    windows = (*read_segments(buffer, store.starts_1[chosen] - shift, window),
               *read_segments(buffer, store.starts_2[chosen] - shift, window))  # (obs, act) of each side
    masks = crop_masks(len(chosen), store.segment, shift, crop, 1, rng) if crop or shift else None
    two_pass = expected_share < TWO_PASS_BELOW
    with torch.set_grad_enabled(not two_pass):
        r1, r2 = ensemble.pair_rewards(member, *windows)
    with torch.no_grad():  # pseudo-labels from the central, unaugmented segments
        central = torch.stack([r1[:, shift:shift + store.segment].sum(-1), r2[:, shift:shift + store.segment].sum(-1)],
                              dim=-1)
        confidence, label = central.softmax(-1).max(-1)
    confident = (confidence >= ssl.threshold).cpu().numpy()
    if not confident.any():
        return PseudoLabels(None, 0)
    if two_pass:
        r1, r2 = ensemble.pair_rewards(member, *(w[confident] for w in windows))  # the frames read once
    else:
        r1, r2 = r1[confident], r2[confident]
    if masks is not None:
        logits = cropped_logits(r1, r2, masks[0][:, confident], masks[1][:, confident])
    else:
        logits = torch.stack([r1.sum(-1), r2.sum(-1)], dim=-1)
    loss = ssl.weight * F.cross_entropy(logits, label[confident], reduction="sum") / len(chosen)
    return PseudoLabels(loss, int(confident.sum()))
