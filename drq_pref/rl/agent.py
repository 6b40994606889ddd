"""The DrQ-v2 agent: a shared encoder trained by the critic, a deterministic actor with scheduled noise,
twin Q with an EMA target, and random-shift augmentation.

Channels-last tensors are a speed knob that does not change the maths. bf16 autocast (`precision=bf16`) is a
speed knob that does: it is opt-in (`auto` is fp32, the official code's numerics), and under it the values
that leave a network as data (Q, the policy's mean) are still computed in fp32 (`networks.fp32_output`).
"""
from __future__ import annotations

import contextlib
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.machine import resolve_precision, warn_once, why_no_cuda
from drq_pref.foundations.weights import check_weights
from drq_pref.rl.networks import DRQV2_FILTERS, Actor, Critic, Encoder, StateEncoder, TruncatedNormal, random_shift, schedule_value
from drq_pref.rl.staging import PinnedStaging



def resolve_device(device: str) -> torch.device:
    if device == "auto":
        if torch.cuda.is_available():
            return torch.device("cuda")
        reason = why_no_cuda()
        if reason:
            warn_once(f"device=auto trains on the CPU although this machine has an NVIDIA GPU: {reason}")
        return torch.device("cpu")
    try:
        resolved = torch.device(device)
    except RuntimeError:
        raise DrqPrefError(f"unknown device {device!r}: use auto, cpu, cuda or cuda:N") from None
    if resolved.type == "cuda" and not torch.cuda.is_available():
        raise DrqPrefError(f"device {device!r} asked for, but torch sees no CUDA GPU here; use device=auto or cpu")
    return resolved


class DrQV2Agent:
    def __init__(
        self,
        obs_shape: tuple[int, ...],
        action_shape: tuple[int, ...],
        device: str | torch.device = "cpu",
        lr: float = 1e-4,
        feature_dim: int = 50,
        hidden_dim: int = 1024,
        critic_target_tau: float = 0.01,
        num_expl_steps: int = 2000,
        update_every_steps: int = 2,
        stddev_schedule: str | float = "linear(1.0,0.1,100000)",
        stddev_clip: float = 0.3,
        precision: str = "fp32",
        channels_last: bool = True,
        compile: bool = False,
        seed: int = 0,
        num_filters: int = DRQV2_FILTERS,
    ):
        self.device = device if isinstance(device, torch.device) else resolve_device(device)
        # host-replay batches reach a GPU through page-locked buffers, without blocking (staging.py)
        self.staging = PinnedStaging(self.device) if self.device.type == "cuda" else None
        self.action_dim = int(action_shape[0])
        self.critic_target_tau = critic_target_tau
        self.num_expl_steps = num_expl_steps
        self.update_every_steps = update_every_steps
        self.stddev_schedule = stddev_schedule
        self.stddev_clip = stddev_clip
        self.precision = resolve_precision(precision, self.device)
        self.pixels = len(obs_shape) == 3  # a 1-d obs_shape is a state vector: no conv encoder, no image shift
        self.channels_last = channels_last and self.pixels
        self.augment = random_shift if self.pixels else (lambda obs: obs)  # DrQ's shift is for images only
        self.lr = lr
        self.feature_dim, self.hidden_dim = feature_dim, hidden_dim
        schedule_value(stddev_schedule, 0)  # a bad schedule fails here, not mid-run

        torch.manual_seed(seed)
        self.encoder = (Encoder(obs_shape, num_filters) if self.pixels else StateEncoder(obs_shape)).to(self.device)
        self.actor = Actor(self.encoder.repr_dim, self.action_dim, feature_dim, hidden_dim).to(self.device)
        self.critic = Critic(self.encoder.repr_dim, self.action_dim, feature_dim, hidden_dim).to(self.device)
        self.critic_target = Critic(self.encoder.repr_dim, self.action_dim, feature_dim, hidden_dim).to(self.device)
        self.critic_target.load_state_dict(self.critic.state_dict())
        if self.channels_last:
            self.encoder.to(memory_format=torch.channels_last)
        # a state encoder has nothing to learn; an empty stand-in keeps the update code one path
        self.encoder_opt = torch.optim.Adam(list(self.encoder.parameters()) or [nn.Parameter(torch.zeros(0))], lr=lr)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=lr)
        self.compiled = compile
        if compile:  # in place (state_dict keys unchanged), so checkpoints and CER's resets work as they are
            for module in (self.encoder, self.actor, self.critic, self.critic_target):
                module.compile()
        self.train()
        self.critic_target.train()

    # ------------------------------------------------------------------ helpers
    def train(self, training: bool = True) -> None:
        self.training = training
        for module in (self.encoder, self.actor, self.critic):
            module.train(training)

    def autocast(self) -> contextlib.AbstractContextManager:
        if self.precision == "bf16":
            return torch.autocast(self.device.type, dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def _layout(self, obs: torch.Tensor) -> torch.Tensor:
        obs = obs.float()
        return obs.contiguous(memory_format=torch.channels_last) if self.channels_last else obs.contiguous()

    def encode(self, obs: torch.Tensor) -> torch.Tensor:
        with self.autocast():
            return self.encoder(self._layout(obs))

    def stddev(self, step: int) -> float:
        return schedule_value(self.stddev_schedule, step)

    def policy(self, features: torch.Tensor, step: int) -> TruncatedNormal:
        """π(·|s) at the scheduled std of `step` (a tensor when compiled: a float would recompile each step)."""
        std = self.stddev(step)
        return self.actor(features, torch.tensor(std, device=self.device) if self.compiled else std)

    def param_counts(self) -> dict[str, int]:
        count = lambda m: sum(p.numel() for p in m.parameters())  # noqa: E731
        return {"encoder": count(self.encoder), "actor": count(self.actor), "critic": count(self.critic)}

    # ------------------------------------------------------------------ acting
    @torch.no_grad()
    def act(self, obs: np.ndarray, step: int, eval_mode: bool) -> np.ndarray:
        obs_t = torch.as_tensor(obs, device=self.device).unsqueeze(0)
        with self.autocast():
            dist = self.policy(self.encode(obs_t), step)
        if eval_mode:
            action = dist.mean
        else:
            action = dist.sample(clip=None)
            if step < self.num_expl_steps:
                action.uniform_(-1.0, 1.0)
        return action[0].float().cpu().numpy()

    @torch.no_grad()
    def q_values(self, obs: np.ndarray, action: np.ndarray, chunk: int = 256) -> np.ndarray:
        """min(Q1, Q2) of (obs, action) pairs, in chunks: the critic output CER and eval.csv report."""
        out = []
        for lo in range(0, len(obs), chunk):
            with self.autocast():
                features = self.encode(torch.as_tensor(obs[lo:lo + chunk], device=self.device))
                q1, q2 = self.critic(features, torch.as_tensor(action[lo:lo + chunk], device=self.device))
            out.append(torch.min(q1, q2).squeeze(-1).float().cpu().numpy())
        return np.concatenate(out)

    # ------------------------------------------------------------------ learning
    def update_critic(self, obs, action, reward, discount, next_obs, step: int) -> dict[str, torch.Tensor]:
        with torch.no_grad(), self.autocast():
            dist = self.policy(next_obs, step)
            next_action = dist.sample(clip=self.stddev_clip)
            target_q1, target_q2 = self.critic_target(next_obs, next_action)
            target_q = reward + discount * torch.min(target_q1, target_q2)
        with self.autocast():
            q1, q2 = self.critic(obs, action)
        loss = F.mse_loss(q1, target_q) + F.mse_loss(q2, target_q)
        self.encoder_opt.zero_grad(set_to_none=True)
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_opt.step()
        self.encoder_opt.step()
        return {"critic_loss": loss.detach(), "critic_q1": q1.detach().mean(), "critic_target_q": target_q.mean()}

    def update_actor(self, obs: torch.Tensor, step: int) -> dict[str, torch.Tensor]:
        with self.autocast():
            dist = self.policy(obs, step)
            action = dist.sample(clip=self.stddev_clip)
            q1, q2 = self.critic(obs, action)
        q = torch.min(q1, q2)
        loss = -q.mean()
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_opt.step()
        # actor_q is the batch mean of min(Q1, Q2): the quantity CER's Q_max tracks.
        loss = loss.detach()
        return {"actor_loss": loss, "actor_q": -loss, "actor_ent": dist.entropy().detach().sum(-1).mean()}

    def to_batch(self, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        """A replay batch as tensors on the device: the mirror's are there already; host arrays are staged."""
        host = {k: v for k, v in batch.items() if isinstance(v, np.ndarray)}
        staged = self.staging.to_device(host) if self.staging is not None and host else {}
        out = {k: staged[k] if k in staged else torch.as_tensor(v, device=self.device) for k, v in batch.items()}
        out["reward"] = out["reward"].float().reshape(-1, 1)
        out["discount"] = out["discount"].float().reshape(-1, 1)
        return out

    def update(self, batch: dict[str, np.ndarray], step: int) -> dict[str, float]:
        """One DrQ-v2 update from a replay batch (the caller decides when: every `update_every_steps`)."""
        metrics = self.update_on_device(batch, step)
        return dict(zip(metrics, torch.stack([v.float() for v in metrics.values()]).tolist()))  # one host read

    def update_on_device(self, batch: dict[str, Any], step: int) -> dict[str, torch.Tensor]:
        """`update`, with its metrics left on the device as 0-dim tensors: nothing waits for the GPU."""
        b = self.to_batch(batch)
        obs = self.encode(self.augment(b["obs"]))
        with torch.no_grad():
            next_obs = self.encode(self.augment(b["next_obs"]))
        metrics = self.update_critic(obs, b["action"], b["reward"], b["discount"], next_obs, step)
        metrics.update(self.update_actor(obs.detach(), step))
        self.soft_update_target()
        metrics["batch_reward"] = b["reward"].mean()
        return metrics

    @torch.no_grad()
    def soft_update_target(self) -> None:
        # one fused kernel launch per group of tensors instead of one per tensor (torch's optimisers do the same)
        torch._foreach_lerp_(list(self.critic_target.parameters()), list(self.critic.parameters()),
                             self.critic_target_tau)

    def reset_critic(self) -> None:
        """The official code's critic reset: a freshly initialised critic, its target a copy of it, a new Adam.

        Loaded into the modules in place, so a compiled critic stays compiled; the encoder and actor are kept."""
        fresh = Critic(self.encoder.repr_dim, self.action_dim, self.feature_dim, self.hidden_dim).to(self.device)
        self.critic.load_state_dict(fresh.state_dict())
        self.critic_target.load_state_dict(fresh.state_dict())
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=self.lr)

    # ------------------------------------------------------------------ checkpoints
    PARTS = ("encoder", "actor", "critic", "critic_target", "encoder_opt", "actor_opt", "critic_opt")

    def state_dict(self) -> dict[str, Any]:
        return {name: getattr(self, name).state_dict() for name in self.PARTS}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """A checkpoint's networks and optimisers, checked whole against this agent's before anything is copied
        (a checkpoint may be a stranger's): DrqPrefError names the first tensor that does not fit."""
        check_weights("the agent", {name: getattr(self, name) for name in self.PARTS}, state)
        for name in self.PARTS:
            getattr(self, name).load_state_dict(state[name])
