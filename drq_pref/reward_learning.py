"""Training the reward ensemble on the preference store, and relabelling the replay buffer with it."""
from __future__ import annotations

import numpy as np
import torch

from drq_pref.preferences import PreferenceStore, crop_length, read_segments, temporal_crop
from drq_pref.replay import ReplayBuffer
from drq_pref.reward import RewardEnsemble
from drq_pref.surf import SemiSupervised, pseudo_label_loss


def train_reward(ensemble: RewardEnsemble, store: PreferenceStore, buffer: ReplayBuffer, epochs: int,
                 batch_size: int, aug_ratio: int, crop: int, rng: np.random.Generator,
                 ssl: SemiSupervised | None = None) -> float:
    """`epochs` passes over the labelled pairs (× `aug_ratio` crops each); returns the last epoch's accuracy.

    Each member sees its own shuffle (B-Pref's ensemble training); all members step one optimizer together.
    With `ssl` (SURF) each minibatch adds the pseudo-label loss on μ× as many unlabelled pairs.
    """
    pairs = store.held(buffer)
    if len(pairs) == 0:
        return float("nan")
    accuracy = float("nan")
    for _ in range(epochs):
        orders = [rng.permutation(np.repeat(pairs, aug_ratio)) for _ in range(len(ensemble))]
        hits, decided = 0.0, 0
        for lo in range(0, len(orders[0]), batch_size):
            length = crop_length(store.segment, store.time_shift, crop, rng) if crop else store.segment
            total_loss = 0.0
            for member, order in enumerate(orders):
                chosen = order[lo:lo + batch_size]
                s1, s2 = store.starts_1[chosen], store.starts_2[chosen]
                if crop or store.time_shift:
                    s1 = temporal_crop(s1, store.segment, store.time_shift, crop, length, rng)
                    s2 = temporal_crop(s2, store.segment, store.time_shift, crop, length, rng)
                obs_1, act_1 = read_segments(buffer, s1, length)
                obs_2, act_2 = read_segments(buffer, s2, length)
                target = torch.as_tensor(store.targets[chosen], device=ensemble.device)
                loss, member_hits = ensemble.bradley_terry_loss(member, obs_1, act_1, obs_2, act_2, target)
                total_loss = total_loss + loss
                if ssl is not None:
                    total_loss = total_loss + pseudo_label_loss(ensemble, member, ssl, buffer, len(chosen), crop, rng)
                hits += member_hits.sum().item()
                decided += member_hits.numel()
            ensemble.opt.zero_grad(set_to_none=True)
            total_loss.backward()
            ensemble.opt.step()
        accuracy = hits / decided if decided else float("nan")
    return accuracy


def relabel(ensemble: RewardEnsemble, buffer: ReplayBuffer, start: int | None = None, end: int | None = None,
            chunk: int = 1024) -> int:
    """Overwrite, in place, the reward of every held transition starting in [start, end); returns how many."""
    start = buffer.oldest if start is None else max(start, buffer.oldest)
    end = buffer.total - 1 if end is None else min(end, buffer.total - 1)
    done = 0
    for lo in range(start, end, chunk):
        index = np.arange(lo, min(lo + chunk, end), dtype=np.int64)
        index = index[buffer.step_in_episode[(index + 1) % buffer.capacity] != 0]  # a first step ends no transition
        if index.size == 0:
            continue
        obs = buffer.observations(index)
        action = buffer.actions[(index + 1) % buffer.capacity]
        buffer.set_rewards(index, ensemble.predict(obs, action, chunk=chunk))
        done += index.size
    return done
