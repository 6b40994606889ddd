"""Training the reward ensemble on the preference store, and relabelling the replay buffer with it.

Who trains it is the seam `reward.learner` (`RewardLearner`): the built-in `bradley_terry` is `train_reward`
with the reward section's settings; your own is `module.path:Name`, loaded by drq_pref.preference.parts.
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple, Protocol, runtime_checkable

import numpy as np
import torch

from drq_pref.preference.preference_store import PreferenceStore
from drq_pref.rl.replay import ReplayBuffer
from drq_pref.rl.replay_device import window as read_window
from drq_pref.preference.reward import RewardEnsemble, bradley_terry
from drq_pref.rl.staging import PinnedStaging
from drq_pref.preference.surf import SemiSupervised, UnlabeledBatches, pseudo_label_loss
from drq_pref.preference.temporal_augmentation import crop_masks, cropped_logits, pair_windows


class RewardTraining(NamedTuple):
    accuracy: float  # of the last epoch, on its own minibatches (with τ crops: over the crops)
    epochs: int  # epochs run: fewer than asked when `stop_accuracy` was passed
    pseudo_label_share: float = float("nan")  # SURF: share of the last epoch's unlabelled pairs pseudo-labelled


def train_reward(ensemble: RewardEnsemble, store: PreferenceStore, buffer: ReplayBuffer, epochs: int,
                 batch_size: int, aug_ratio: int, crop: int, rng: np.random.Generator,
                 ssl: SemiSupervised | None = None, stop_accuracy: float | None = None,
                 optimizer_step: str = "per_member",
                 on_epoch: Callable[[int, float], None] | None = None) -> RewardTraining:
    """At most `epochs` passes over the labelled pairs, `batch_size` pairs a step.

    With `stop_accuracy`, training ends after the first epoch whose accuracy exceeds it, as the official
    PEBBLE, QPA and PoLiCER code does at 0.97 (SURF's runs every epoch): more passes over labels the ensemble
    already orders would only cost time and fit the early labels harder (the primacy bias CER counters).

    With temporal augmentation (a time shift or crop) each pair of a minibatch contributes `aug_ratio` crops
    of its window, all from one forward pass. Each member sees its own shuffle (B-Pref's ensemble training).
    `per_member` (the official code) makes each member's minibatch an Adam step of the one shared optimiser:
    gradients are zeroed, not freed, between members, so the members that did not just backpropagate take a
    momentum-only step, as under the torch 1.11 that code ran on. `joint` steps all members once together.
    With `ssl` (SURF) each minibatch adds the pseudo-label loss on `ssl.batch_ratio`·`batch_size` unlabelled
    pairs. `on_epoch(epochs done, accuracy)` tells the person watching how far it has come.

    The hits add up on the device and are read once an epoch (the early stop needs them); SURF reads which pairs
    are confident once a chunk. Windows come from the device mirror when there is one, and crop masks and targets
    cross in one non-blocking copy, so the host does not wait for the members queued before them.
    """
    pairs = store.held(buffer)
    if len(pairs) == 0:
        return RewardTraining(float("nan"), 0)
    per_member = optimizer_step == "per_member"
    augmented = bool(crop or store.time_shift)
    repeats = aug_ratio if augmented else 1
    staging = PinnedStaging(ensemble.device, slots=4)
    unlabeled_batches = (UnlabeledBatches(ssl, buffer, len(ensemble), ssl.batch_ratio * batch_size, rng)
                         if ssl is not None and len(ssl.unlabeled) else None)
    accuracy, done = float("nan"), 0
    for done in range(1, epochs + 1):
        orders = [rng.permutation(pairs) for _ in range(len(ensemble))]
        hits, decided = torch.zeros((), dtype=torch.int64, device=ensemble.device), 0
        confident, unlabelled = 0, 0
        for lo in range(0, len(pairs), batch_size):
            if not per_member:
                ensemble.opt.zero_grad(set_to_none=True)
            for member, order in enumerate(orders):
                if per_member:
                    ensemble.opt.zero_grad(set_to_none=False)
                # each member's loss is backpropagated on its own: only one member's graph is alive at a time
                chosen = order[lo:lo + batch_size]
                r1, r2 = ensemble.pair_rewards(member, *pair_windows(buffer, store, chosen), augment=True)
                targets = np.tile(store.targets[chosen], repeats)
                if augmented:
                    mask_1, mask_2, target = staging.pack(*crop_masks(len(chosen), store.segment, store.time_shift,
                                                                      crop, repeats, rng), targets)
                    logits = cropped_logits(r1, r2, mask_1, mask_2)
                else:
                    (target,) = staging.pack(targets)
                    logits = torch.stack([r1.sum(-1), r2.sum(-1)], dim=-1)
                loss, member_hits = bradley_terry(logits, target)
                loss.backward()
                unlabeled = unlabeled_batches(member) if unlabeled_batches is not None else ()
                if len(unlabeled):
                    for part in np.array_split(unlabeled, -(-len(unlabeled) // batch_size)):  # bounded memory
                        pseudo = pseudo_label_loss(ensemble, member, ssl, buffer, part, crop, rng,
                                                   expected_share=confident / unlabelled if unlabelled else 0.0,
                                                   staging=staging)
                        if pseudo.loss is not None:
                            (pseudo.loss * (len(part) / len(unlabeled))).backward()
                        confident, unlabelled = confident + pseudo.confident, unlabelled + len(part)
                hits += member_hits.sum()
                decided += int(np.count_nonzero(targets != 0.5))  # bradley_terry's decided pairs
                if per_member:
                    ensemble.opt.step()
            if not per_member:
                ensemble.opt.step()
            if unlabeled_batches is not None:
                unlabeled_batches.advance()
        accuracy = hits.item() / decided if decided else float("nan")  # the epoch's one read
        if on_epoch is not None:
            on_epoch(done, accuracy)
        if stop_accuracy is not None and accuracy > stop_accuracy:
            break
    return RewardTraining(accuracy, done, confident / unlabelled if unlabelled else float("nan"))


@runtime_checkable
class RewardLearner(Protocol):
    """The seam `reward.learner`: trains the reward ensemble on the preference store.

    `train` is called once a feedback session after the teacher's labels are stored (and once more after a CER
    reset in the official order `cer.order=train_reset_retrain`), before the buffer is relabelled with the
    ensemble. It receives the ensemble (its members and shared optimiser, trained in place), the store of
    labelled pairs, the replay buffer their windows are read from, the session's generator `rng` (checkpointed
    with the session), SURF's unlabelled pool (`None` without `reward.semi_supervised`) and `on_epoch(done,
    accuracy)` for the progress line (may be None). It returns a `RewardTraining` (feedback.csv's reward_acc,
    reward_epochs, pseudo_label_share). A learner with state of its own gives it to each checkpoint by
    `state_dict()` (data only: tensors, numeric arrays, numbers, strings, lists and dicts of them) and takes it
    back on resume by `load_state_dict(state)`; both optional."""

    def train(self, ensemble: RewardEnsemble, store: PreferenceStore, buffer: ReplayBuffer,
              rng: np.random.Generator, ssl: SemiSupervised | None,
              on_epoch: Callable[[int, float], None] | None) -> RewardTraining: ...


class BradleyTerry:
    """`reward.learner=bradley_terry`: Eq. 2 by `train_reward`, with the `reward` section's epochs, batch size,
    τ crops, early stop and optimiser step. It keeps no state: the ensemble and its optimiser are the session's."""

    def __init__(self, settings: Any, seed: int):
        self.settings = settings

    def train(self, ensemble: RewardEnsemble, store: PreferenceStore, buffer: ReplayBuffer,
              rng: np.random.Generator, ssl: SemiSupervised | None = None,
              on_epoch: Callable[[int, float], None] | None = None) -> RewardTraining:
        rw = self.settings
        return train_reward(ensemble, store, buffer, rw.epochs, rw.batch_size, rw.aug_ratio, rw.time_crop, rng, ssl,
                            rw.stop_accuracy, rw.optimizer_step, on_epoch=on_epoch)


def relabel(ensemble: RewardEnsemble, buffer: ReplayBuffer, start: int | None = None, end: int | None = None,
            chunk: int = 1024) -> int:
    """Overwrite, in place, the reward of every held transition starting in [start, end); returns how many.
    The frames are read from the device mirror when there is one (gathering every held frame on the host is
    many GB late in a run); the rewards go to the host column, and the mirror's follows at its next batch."""
    start = buffer.oldest if start is None else max(start, buffer.oldest)
    end = buffer.total - 1 if end is None else min(end, buffer.total - 1)
    done = 0
    for lo in range(start, end, chunk):
        index = np.arange(lo, min(lo + chunk, end), dtype=np.int64)
        index = index[buffer.has_transition(index)]  # an episode's last step starts none
        if index.size == 0:
            continue
        obs, action = read_window(buffer, index, None, "obs", "action")
        buffer.set_rewards(index, ensemble.predict(obs, action))
        done += index.size
    return done
