"""SURF's semi-supervised reward learning (Park et al. 2022): confident pseudo-labels on unlabelled pairs.

Each feedback session also draws μ·K unlabelled pairs from the query buffer (indices only). During reward
training every labelled minibatch of B pairs comes with `batch_ratio`·B unlabelled ones (the official code:
B = 16 and ratio 1), taken in turn from a shuffle of the pool per member; a member labels them itself on the
central segments and learns, with weight λ, from those it is confident about (max P ≥ threshold), on a
temporal crop of the same pair.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F

from drq_pref.preference.preference_store import PreferenceStore
from drq_pref.rl.replay import ReplayBuffer
from drq_pref.preference.reward import RewardEnsemble
from drq_pref.rl.staging import PinnedStaging
from drq_pref.preference.temporal_augmentation import crop_masks, cropped_logits, pair_windows


class SemiSupervised(NamedTuple):
    unlabeled: PreferenceStore  # targets unused
    ratio: int  # μ: unlabelled pairs drawn per query each session
    threshold: float
    weight: float  # λ
    batch_ratio: int = 1  # unlabelled pairs per labelled pair in a minibatch


class UnlabeledBatches:
    """The unlabelled pairs of each minibatch, as the official SURF code walks its pool: every member has its
    own shuffle of the held pairs, all members read the same slice of theirs, and once a slice reaches the end
    of the pool every member reshuffles and starts again (the last slice of a pass may be short)."""

    def __init__(self, ssl: SemiSupervised, buffer: ReplayBuffer, members: int, batch: int,
                 rng: np.random.Generator):
        self.held, self.members, self.batch, self.rng = ssl.unlabeled.held(buffer), members, batch, rng
        self.start = 0
        self._shuffle()

    def _shuffle(self) -> None:
        self.orders = [self.rng.permutation(self.held) for _ in range(self.members)]

    def __call__(self, member: int) -> np.ndarray:
        return self.orders[member][self.start:self.start + self.batch]

    def advance(self) -> None:
        """After every member has had this minibatch's slice."""
        self.start += self.batch
        if self.start >= len(self.held):
            self._shuffle()
            self.start = 0


class PseudoLabels(NamedTuple):
    loss: torch.Tensor | None  # None when no pair is confident: nothing to backpropagate
    confident: int  # pairs of those chosen that got a pseudo-label


# A pass without gradients costs about half of one with them (the reward encoder in bf16 on one CPU thread: 0.18
# against 0.36 s for 240 frames), so labelling first and forwarding the confident pairs again pays while under
# about half of the pairs are confident.
TWO_PASS_BELOW = 0.5


def pseudo_label_loss(ensemble: RewardEnsemble, member: int, ssl: SemiSupervised, buffer: ReplayBuffer,
                      chosen: np.ndarray, crop: int, rng: np.random.Generator,
                      expected_share: float = 0.0, staging: PinnedStaging | None = None) -> PseudoLabels:
    """λ × the cross-entropy of one temporal crop of each chosen pair against the member's own confident
    labels, summed over the confident pairs and divided by all chosen (a mask over the chosen pairs).

    Unconfident pairs carry no gradient. While few pairs are expected to be confident (`expected_share`, the
    caller's running estimate; at a 0.99 threshold, much of training) the labels come from a pass without
    gradients and only the confident pairs are forwarded again and backpropagated; otherwise one pass with
    gradients serves both. The loss and its gradient are the same either way.

    Which pairs are confident is read once (what is forwarded again, and the count, depend on it); the windows
    come from the device mirror when there is one, and masks and the confident rows cross without blocking
    (`staging`, the caller's, or one of its own).
    """
    store = ssl.unlabeled
    if len(chosen) == 0:
        return PseudoLabels(None, 0)
    staging = staging if staging is not None else PinnedStaging(ensemble.device)
    shift = store.time_shift
    obs, action = pair_windows(buffer, store, chosen)  # (2·pairs, window, ...): first segments, then second
    masks = (staging.pack(*crop_masks(len(chosen), store.segment, shift, crop, 1, rng))
             if crop or shift else None)
    two_pass = expected_share < TWO_PASS_BELOW
    with torch.set_grad_enabled(not two_pass):
        r1, r2 = ensemble.pair_rewards(member, obs, action)
    with torch.no_grad():  # pseudo-labels from the central, unaugmented segments
        central = torch.stack([r1[:, shift:shift + store.segment].sum(-1), r2[:, shift:shift + store.segment].sum(-1)],
                              dim=-1)
        confidence, label = central.softmax(-1).max(-1)
    confident = np.flatnonzero((confidence >= ssl.threshold).cpu().numpy())  # the call's one read
    if confident.size == 0:
        return PseudoLabels(None, 0)
    sides = np.concatenate([confident, confident + len(chosen)])  # their rows in both segments' windows
    keep, keep_sides = staging.pack(confident, sides)
    if two_pass:
        rows = sides if isinstance(obs, np.ndarray) else keep_sides.to(obs.device)
        r1, r2 = ensemble.pair_rewards(member, obs[rows], action[rows])  # the frames read once
    else:
        r1, r2 = r1[keep], r2[keep]
    if masks is not None:
        logits = cropped_logits(r1, r2, masks[0][:, keep], masks[1][:, keep])
    else:
        logits = torch.stack([r1.sum(-1), r2.sum(-1)], dim=-1)
    loss = ssl.weight * F.cross_entropy(logits, label[keep], reduction="sum") / len(chosen)
    return PseudoLabels(loss, int(confident.size))
