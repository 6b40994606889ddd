"""The pixel reward ensemble r̂_ψ(s, a), learned from preferences with the Bradley–Terry model.

Each member has its own DrQ-v2-shaped conv encoder (nothing shared with the agent) and an MLP head
256-256-1 with tanh, fed the 9-channel stack and the action. A pair's logits are the members' summed
rewards over each segment; the loss is cross-entropy against P(second preferred) ∈ {0, 0.5, 1}.
"""
from __future__ import annotations

import contextlib
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from drq_pref.foundations.machine import resolve_precision
from drq_pref.foundations.weights import check_weights
from drq_pref.rl.networks import DRQV2_FILTERS, Encoder, fp32_output, random_shift, weight_init


class RewardMember(nn.Module):
    def __init__(self, obs_shape: tuple[int, ...], action_dim: int, hidden_dim: int = 256,
                 num_filters: int = DRQV2_FILTERS):
        super().__init__()
        self.encoder = Encoder(obs_shape, num_filters)
        self.head = nn.Sequential(
            nn.Linear(self.encoder.repr_dim + action_dim, hidden_dim), nn.ReLU(inplace=True),
            nn.Linear(hidden_dim, hidden_dim), nn.ReLU(inplace=True),
            nn.Linear(hidden_dim, 1), nn.Tanh(),
        )
        self.head.apply(weight_init)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """r̂ in fp32 under any precision: the last Linear and its tanh run outside bf16 autocast."""
        h = self.encoder(obs)
        return fp32_output(self.head, torch.cat([h, action.to(h.dtype)], dim=-1), tail=2).squeeze(-1)


class RewardEnsemble:
    def __init__(self, obs_shape: tuple[int, ...], action_dim: int, device: torch.device, ensemble_size: int = 3,
                 lr: float = 3e-5, hidden_dim: int = 256, precision: str = "fp32", channels_last: bool = True,
                 image_shift: int = 0, num_filters: int = DRQV2_FILTERS):
        self.device = device
        self.image_shift = image_shift  # DrQ's random-shift pad for training inputs; 0 = none
        self.precision = resolve_precision(precision, device)
        self.channels_last = channels_last
        self.members = nn.ModuleList(RewardMember(obs_shape, action_dim, hidden_dim, num_filters)
                                     for _ in range(ensemble_size))
        self.members.to(device)
        if channels_last:
            self.members.to(memory_format=torch.channels_last)
        self.lr = lr
        self.opt = torch.optim.Adam(self.members.parameters(), lr=lr)

    @classmethod
    def from_settings(cls, rw: Any, obs_shape: tuple[int, ...], action_dim: int, device: torch.device,
                      precision: str = "fp32", channels_last: bool = True) -> "RewardEnsemble":
        """The ensemble a `reward` section of the settings asks for: a run's, a reused run's, an offline one."""
        return cls(tuple(obs_shape), int(action_dim), device, rw.ensemble_size, rw.lr, rw.hidden_dim, precision,
                   channels_last, rw.image_shift, rw.num_filters)

    def __len__(self) -> int:
        return len(self.members)

    def autocast(self) -> contextlib.AbstractContextManager:
        if self.precision == "bf16":
            return torch.autocast(self.device.type, dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def _inputs(self, obs: np.ndarray | torch.Tensor, action: np.ndarray | torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        obs_t = torch.as_tensor(obs, device=self.device).float()
        if self.channels_last:
            obs_t = obs_t.contiguous(memory_format=torch.channels_last)
        return obs_t, torch.as_tensor(action, device=self.device).float()

    def member_rewards(self, member: int, obs, action, augment: bool = False) -> torch.Tensor:
        """r̂ of one member for a flat batch of (obs, action), with gradients; `augment` shifts each frame stack
        at random by up to `image_shift` pixels (a regulariser for a conv net fitted to a few hundred labels)."""
        obs_t, action_t = self._inputs(obs, action)
        if augment and self.image_shift > 0:
            obs_t = random_shift(obs_t, self.image_shift)
        with self.autocast():
            return self.members[member](obs_t, action_t)

    @torch.inference_mode()
    def rewards(self, obs: np.ndarray, action: np.ndarray, chunk: int = 128) -> np.ndarray:
        """(members, N) predicted rewards. Each chunk is converted to float once and fed to every member;
        chunks of 128 keep a member's activations in cache (1.6-1.7x faster per transition than 512-1024 on
        the 2-core CPU: see docs/results/README.md)."""
        out = torch.empty((len(self.members), len(obs)), dtype=torch.float32, device=self.device)
        self.members.eval()
        try:
            for i in range(0, len(obs), chunk):
                obs_t, action_t = self._inputs(obs[i:i + chunk], action[i:i + chunk])
                with self.autocast():
                    for m, member in enumerate(self.members):
                        out[m, i:i + chunk] = member(obs_t, action_t)
        finally:
            self.members.train()
        return out.cpu().numpy()  # one read for all chunks and members

    def predict(self, obs: np.ndarray, action: np.ndarray, chunk: int = 128) -> np.ndarray:
        """The ensemble mean: the reward the agent learns from."""
        return self.rewards(obs, action, chunk).mean(0)

    @torch.no_grad()
    def preference_probabilities(self, obs_1, act_1, obs_2, act_2) -> np.ndarray:
        """(members, pairs) P(second preferred) for segments shaped (pairs, steps, ...)."""
        pairs, steps = obs_1.shape[:2]
        flat = lambda x: x.reshape(pairs * steps, *x.shape[2:])  # noqa: E731
        r1 = self.rewards(flat(obs_1), flat(act_1)).reshape(len(self), pairs, steps).sum(-1)
        r2 = self.rewards(flat(obs_2), flat(act_2)).reshape(len(self), pairs, steps).sum(-1)
        return 1.0 / (1.0 + np.exp(r1 - r2))

    def pair_rewards(self, member: int, obs, action, augment: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-step rewards (pairs, steps) of both segments of each pair, in one forward pass, with gradients.
        `obs`, `action`: (2·pairs, steps, ...), the first segments then the second, read side by side (arrays, or
        tensors from the device mirror), so nothing is concatenated on the host."""
        sides, steps = obs.shape[:2]
        r = self.member_rewards(member, obs.reshape(sides * steps, *obs.shape[2:]),
                                action.reshape(sides * steps, -1), augment).reshape(2, sides // 2, steps)
        return r[0], r[1]

    def weights(self) -> dict[str, Any]:
        """What a saved ensemble's weights are loaded into: its members and their optimiser."""
        return {"members": self.members, "opt": self.opt}

    def state_dict(self) -> dict:
        # which parameters hold a gradient: with per-member steps a zeroed gradient still moves Adam's moments,
        # so a resumed run must have gradients where the unbroken one had them (their values are zeroed anyway)
        return {"members": self.members.state_dict(), "opt": self.opt.state_dict(),
                "grads_held": [p.grad is not None for p in self.members.parameters()]}

    def load_state_dict(self, state: dict) -> None:
        """A checkpoint's members and Adam state, checked against this ensemble's before anything is copied (a
        checkpoint may be a stranger's): DrqPrefError names the first tensor that does not fit."""
        check_weights("the reward ensemble", self.weights(), state)
        held = state.get("grads_held", [])
        if not isinstance(held, list) or not all(isinstance(h, bool) for h in held):
            raise ValueError(f"the reward ensemble's grads_held is {str(held)[:40]}, not a list of true and false")
        self.members.load_state_dict(state["members"])
        self.opt.load_state_dict(state["opt"])
        for p, grad in zip(self.members.parameters(), held):
            p.grad = torch.zeros_like(p) if grad else None


def bradley_terry(logits: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Cross-entropy of P(second preferred) = softmax(R̂1, R̂2)[1] against soft targets {0, 0.5, 1}; and the
    hits, a mask over all pairs true where a decided (non-equal) pair is ordered right."""
    log_p = F.log_softmax(logits, dim=-1)
    loss = -((1 - target) * log_p[:, 0] + target * log_p[:, 1]).mean()
    hits = ((logits[:, 1] > logits[:, 0]).float() == target) & (target != 0.5)  # a mask: no sync on a GPU
    return loss, hits
