"""Temporal augmentation (SURF; used by SURF, QPA and PoLiCER): random crops of a labelled pair.

A stored segment is read as a window of `segment + 2·time_shift` steps around it. Each member predicts the
per-step rewards of the whole window once; every crop is then a 0/1 mask over that window, of a length in
[segment − crop, segment + crop] (the same for both segments of a pair) at its own random offset in each
segment, and a crop's logit is the masked sum. τ crops of one pair therefore cost one forward pass over the
window, not τ (the official pixel code does the same), and all τ share the pair's minibatch.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch

from drq_pref.foundations.errors import DrqPrefError
from drq_pref.preference.preference_store import window_length
from drq_pref.rl.replay_device import window as read_window


def crop_masks(pairs: int, segment: int, time_shift: int, crop: int, repeats: int, rng: np.random.Generator
               ) -> tuple[np.ndarray, np.ndarray]:
    """(repeats, pairs, window) float32 masks for the first and the second segment of each pair."""
    window = window_length(segment, time_shift)
    if crop < 0 or time_shift < 0 or segment - crop < 1:
        raise DrqPrefError(f"temporal crop needs 0 <= time_crop < segment and time_shift >= 0, got crop {crop}, "
                           f"shift {time_shift}, segment {segment}")
    lengths = rng.integers(segment - crop, min(segment + crop, window) + 1, size=(repeats, pairs))
    steps = np.arange(window)
    masks = []
    for _ in range(2):
        offsets = rng.integers(0, window - lengths + 1)
        masks.append(((steps >= offsets[..., None]) & (steps < (offsets + lengths)[..., None])).astype(np.float32))
    return masks[0], masks[1]


def pair_windows(buffer: Any, store: Any, chosen: np.ndarray) -> tuple[Any, Any]:
    """(obs, action) of the windows around both segments of the chosen pairs of a `PreferenceStore`, in one read:
    (2·pairs, window, ...), the first segments then the second. From the device mirror when the buffer has one
    (the frames are there already), else the host's arrays."""
    starts = np.concatenate([store.starts_1[chosen], store.starts_2[chosen]]) - store.time_shift
    return read_window(buffer, starts, store.window, "obs", "action")


def cropped_logits(r1: torch.Tensor, r2: torch.Tensor, mask_1: np.ndarray | torch.Tensor,
                   mask_2: np.ndarray | torch.Tensor) -> torch.Tensor:
    """(repeats·pairs, 2) Bradley–Terry logits from per-step window rewards (pairs, window) and masks (arrays,
    or tensors already on the device); rows run repeat-major, so targets are `np.tile(targets, repeats)`."""
    m1 = torch.as_tensor(mask_1, device=r1.device)
    m2 = torch.as_tensor(mask_2, device=r2.device)
    return torch.stack([(m1 * r1).sum(-1).reshape(-1), (m2 * r2).sum(-1).reshape(-1)], dim=-1)
