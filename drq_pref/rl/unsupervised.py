"""PEBBLE's unsupervised pre-training (Lee et al., 2021; paper Algorithm 3, line 4), as the authors' pixel code runs
it: between the seed frames and the first feedback session the critic learns an intrinsic reward alone, the state
entropy estimate of each batch frame (its distance to the k-th nearest frame recorded so far), so that the policy
explores before anyone is asked a question.

- A frozen random encoder (the agent's conv net on one RGB frame, then Linear, LayerNorm, Tanh; orthogonal
  init, never trained) encodes the newest frame of every stored step, reset frames included, into one
  preallocated buffer, as the replay receives them.
- The intrinsic reward of a batch is the distance, in that space, from each un-augmented newest frame to its
  (k+1)-th nearest recorded feature (itself is the first), divided by the running std of those distances.
- The running statistics follow the official `TorchRunningMeanStd`, including its mean line (`mean + delta +
  n / total` where the textbook has `mean + delta * n / total`): only the std is used, and the odd mean enters it
  through the variance's cross term (`docs/fidelity.md`).

The agent's update is DrQ-v2's with the batch's reward replaced: the actor update and the target EMA unchanged,
the n-step discount as the batch has it.
"""
from __future__ import annotations

from typing import Any

import torch
from torch import nn

from drq_pref.foundations.weights import check_weights
from drq_pref.rl.networks import Encoder, trunk, weight_init

KNN_CHUNK = 16384  # recorded features compared at once: bounds the distance matrix to batch × chunk


class RandomEncoder(nn.Module):
    """The frozen random network the distances are taken in."""

    def __init__(self, frame_shape: tuple[int, ...], filters: int, feature_dim: int):
        super().__init__()
        self.conv = Encoder(frame_shape, filters)
        self.trunk = trunk(self.conv.repr_dim, feature_dim)
        self.trunk.apply(weight_init)
        self.requires_grad_(False)
        self.eval()

    @torch.no_grad()
    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return self.trunk(self.conv(frames.float()))


def kth_nearest_distance(queries: torch.Tensor, recorded: torch.Tensor, k: int) -> torch.Tensor:
    """The distance from each query to its k-th smallest distance among `recorded` (1-based; the official code
    asks for k = topK + 1, the query itself being recorded), by matrix products in fp32, chunk by chunk."""
    queries, recorded = queries.float(), recorded.float()
    q2 = queries.pow(2).sum(1, keepdim=True)
    best = []
    for lo in range(0, len(recorded), KNN_CHUNK):
        chunk = recorded[lo:lo + KNN_CHUNK]
        squared = (q2 + chunk.pow(2).sum(1) - 2.0 * queries @ chunk.T).clamp_min_(0.0)
        best.append(squared.topk(min(k, len(chunk)), dim=1, largest=False).values)
    nearest = torch.cat(best, 1).topk(k, dim=1, largest=False).values
    return nearest[:, k - 1:k].sqrt()


class OfficialRunningStd:
    """The official `TorchRunningMeanStd` (mean 0, var 1, count 1e-4), its update rule as written there."""

    def __init__(self, device: torch.device | str = "cpu"):
        self.mean = torch.zeros(1, device=device)
        self.var = torch.ones(1, device=device)
        self.count = 1e-4

    def update(self, x: torch.Tensor) -> None:
        batch_mean, batch_var, n = x.mean(0), x.var(0), x.shape[0]
        delta = batch_mean - self.mean
        total = self.count + n
        self.mean = self.mean + delta + n / total  # the official line (the textbook: delta * n / total)
        m2 = self.var * self.count + batch_var * n + delta.pow(2) * self.count * n / total
        self.var, self.count = m2 / total, total

    @property
    def std(self) -> torch.Tensor:
        return self.var.sqrt()

    def state_dict(self) -> dict[str, Any]:
        return {"mean": self.mean.cpu(), "var": self.var.cpu(), "count": self.count}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        mean, var, count = state["mean"], state["var"], state["count"]
        if not (all(isinstance(t, torch.Tensor) and t.shape == (1,) and torch.isfinite(t).all() for t in (mean, var))
                and var.item() > 0 and isinstance(count, float) and 0 < count < float("inf")):
            raise ValueError("the intrinsic reward's running statistics are not a mean, a positive variance and a count")
        device = self.mean.device
        self.mean, self.var, self.count = mean.float().to(device), var.float().to(device), count


class StateEntropy:
    """The intrinsic reward of the unsupervised phase, with the features it is measured against."""

    def __init__(self, frame_shape: tuple[int, ...], capacity: int, device: torch.device, filters: int,
                 settings: Any, seed: int):
        """`capacity`: the steps the buffer starts with room for (it doubles when they are more); `settings`: the
        `unsupervised` section (top_k, normalize, feature_dim)."""
        feature_dim = settings.feature_dim
        with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
            torch.manual_seed(seed)  # its own draw: the agent's random stream is the same with or without it
            self.encoder = RandomEncoder(frame_shape, filters, feature_dim).to(device)
        self.channels, self.device = frame_shape[0], device
        self.features = torch.zeros(capacity, feature_dim, device=device)
        self.recorded = 0  # features held
        self.rows = 0  # the replay's steps seen so far (absolute indices)
        self.top_k, self.normalize = settings.top_k, settings.normalize
        self.stats = OfficialRunningStd(device)

    def record(self, replay: Any) -> None:
        """Encode the replay's steps added since the last call (their newest frames; a step the replay has already
        let go is skipped). The buffer doubles in the rare run whose episodes end earlier than the capacity
        assumed (a Gymnasium task that terminates)."""
        first, end = max(self.rows, getattr(replay, "oldest", 0)), replay.total
        need = self.recorded + max(end - first, 0)
        if need > len(self.features):
            grown = torch.zeros(max(2 * len(self.features), need), self.features.shape[1], device=self.device)
            grown[:self.recorded] = self.features[:self.recorded]
            self.features = grown
        for lo in range(first, end, 256):
            hi = min(lo + 256, end)
            frames = torch.as_tensor(replay.newest_frames(lo, hi), device=self.device)
            self.features[self.recorded:self.recorded + hi - lo] = self.encoder(frames)
            self.recorded += hi - lo
        self.rows = max(self.rows, end)

    def reward(self, obs: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The batch's intrinsic reward (B, 1), normalised as set, and what it was before normalising."""
        newest = obs[:, -self.channels:]
        entropy = kth_nearest_distance(self.encoder(newest), self.features[:self.recorded], self.top_k + 1)
        self.stats.update(entropy)  # with the raw distances, before normalising, as the official code
        normalized = entropy / self.stats.std
        reward = normalized if self.normalize else entropy
        return reward, {"state_entropy": entropy.mean(), "state_entropy_normalized": normalized.mean()}

    def state_dict(self) -> dict[str, Any]:
        return {"encoder": self.encoder.state_dict(), "features": self.features[:self.recorded].cpu(),
                "recorded": self.recorded, "rows": self.rows, "stats": self.stats.state_dict()}

    def load_state_dict(self, state: dict[str, Any], held: int | None = None) -> None:
        """A checkpoint's phase, checked before anything is copied (a checkpoint may be a stranger's): the encoder
        as this one, features of at most the `held` steps the restored replay has seen, all finite."""
        check_weights("the unsupervised phase's encoder", self.encoder, state["encoder"])
        features, recorded, rows = state["features"], state["recorded"], state["rows"]
        held = rows if held is None else held
        if (type(recorded) is not int or type(rows) is not int or not 0 <= recorded <= rows <= held
                or not isinstance(features, torch.Tensor) or features.dtype != torch.float32
                or tuple(features.shape) != (recorded, self.features.shape[1]) or not torch.isfinite(features).all()):
            raise ValueError("the unsupervised phase's recorded features do not fit the replay it resumes with")
        self.stats.load_state_dict(state["stats"])
        self.encoder.load_state_dict(state["encoder"])
        if recorded > len(self.features):
            self.features = torch.zeros(recorded, self.features.shape[1], device=self.device)
        self.recorded, self.rows = recorded, rows
        self.features[:recorded] = features.to(self.device)


COLUMNS = ("state_entropy", "state_entropy_normalized")  # what the phase adds to train.csv


class UnsupervisedPhase:
    """The phase as the loop runs it: which frames it covers, and its update."""

    def __init__(self, timeline: Any, entropy: StateEntropy, agent: Any, replay: Any):
        self.timeline, self.entropy, self.agent, self.replay = timeline, entropy, agent, replay

    def covers(self, frame: int) -> bool:
        return self.timeline.in_unsupervised(frame)

    def update(self, batch: dict[str, Any], step: int) -> dict[str, Any]:
        """One update of the phase: DrQ-v2's, on the intrinsic reward alone (the frames stored since the last one
        recorded first)."""
        self.entropy.record(self.replay)
        obs = torch.as_tensor(batch["obs"], device=self.agent.device)
        reward, measured = self.entropy.reward(obs)
        stored = torch.as_tensor(batch["reward"], device=self.agent.device).float().mean()
        metrics = self.agent.update_on_device({**batch, "reward": reward}, step)
        return {**metrics, **measured, "batch_reward": stored}

    def state_dict(self) -> dict[str, Any]:
        return self.entropy.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.entropy.load_state_dict(state, held=self.replay.total)
