"""CER, critic-exploited reset (paper Algorithm 2, pixel variant of Appendix C.2).

Q_max is the running maximum of the critic's batch-mean min(Q1, Q2) since the last reset. After each feedback
session but the first, if Q_max > β_i: raise the replay ratio, β_{i+1} = min(β_i + δ·ρ^i, cap), and reset
(scope `heads`, the paper's C.2) only the last three Linear layers of the Q heads and reward heads, keeping every
encoder, or (scope `critic`, the official code) the whole critic with its target and optimiser. The session then
trains the reward model again (`cer.order`; docs/fidelity.md has the whole comparison).
CER is the built-in `cer.rule=cer`; your own rule (`module.path:Name`) satisfies `ResetRule`.
"""
from __future__ import annotations

import math
from typing import Any, Callable, Protocol, runtime_checkable

import torch
from torch import nn

from drq_pref.foundations.errors import DrqPrefError
from drq_pref.rl.networks import weight_init


def check_rho(rho: float) -> float:
    if not 0.0 < rho < 1.0:
        raise DrqPrefError(f"cer.rho must lie in (0, 1), got {rho}")
    return rho


def cer_threshold(beta0: float, delta: float, rho: float, num_resets: int, cap: float = 100.0) -> float:
    """β after `num_resets` resets: β_{i+1} = min(β_i + δ·ρ^i, cap), β_0 = beta0."""
    check_rho(rho)
    if num_resets < 0:
        raise DrqPrefError(f"num_resets must be non-negative, got {num_resets}")
    beta = beta0
    for i in range(num_resets):
        beta = min(beta + delta * rho**i, cap)
    return beta


def selective_reset(module: nn.Module, num_layers: int = 3,
                    init: Callable[[nn.Module], None] = weight_init) -> list[str]:
    """Re-initialise the last `num_layers` Linear layers of `module` (registration order); return their names."""
    linears = [(name, m) for name, m in module.named_modules() if isinstance(m, nn.Linear)]
    if not 0 < num_layers <= len(linears):
        raise DrqPrefError(f"cannot reset {num_layers} Linear layers of a module that has {len(linears)}")
    chosen = linears[-num_layers:]
    for _, layer in chosen:
        init(layer)
    return [name for name, _ in chosen]


def _forget_optimizer_state(opt: torch.optim.Optimizer, module: nn.Module) -> None:
    """Fresh layers get fresh Adam moments, as a re-created optimizer would give them."""
    for p in module.parameters():
        opt.state.pop(p, None)


def with_delta(settings: Any, action_dim: int) -> Any:
    """The `cer` section with δ filled in where it is null: delta_numerator / ``|A|`` (paper C.2)."""
    if settings.delta is not None:
        return settings
    from omegaconf import OmegaConf

    return OmegaConf.merge(settings, {"delta": settings.delta_numerator / action_dim})


@runtime_checkable
class ResetRule(Protocol):
    """The seam `cer.rule` (with `cer.enabled`): when the critic has exploited the learned reward, and what a
    reset re-initialises.

    `observe(q)` is called after every actor update with the batch mean of min(Q1, Q2); `q_max` is read for
    feedback.csv each session and set to -inf after the first session's burst of updates. `check()` is called
    once a feedback session after the teacher, never at the first: True means reset, and then
    `reset_reward(ensemble)` and `reset_critic(agent)` are called (their return values are not used) and the
    reward model is trained again (`cer.order`). `threshold` (β now) is read for feedback.csv; `replay_ratio`
    (updates per update step) is read every step while feedback lasts (1 afterwards). Its state goes into every
    checkpoint by `state_dict()` (data only: tensors, numeric arrays, numbers, strings, lists and dicts of them)
    and comes back on resume by `load_state_dict(state)`. The session builds it from the `cer` section with a
    null `cer.delta` filled in (delta_numerator / ``|A|``); the run's check, from the section as composed."""

    q_max: float
    replay_ratio: int

    @property
    def threshold(self) -> float: ...

    def observe(self, q: float) -> None: ...

    def check(self) -> bool: ...

    def reset_reward(self, ensemble: Any) -> Any: ...

    def reset_critic(self, agent: Any) -> Any: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


class CER:
    """The reset rule and its state: Q_max since the last reset, resets so far, the raised replay ratio."""

    def __init__(self, beta0: float, delta: float, rho: float, max_replay_ratio: int, reset_layers: int = 3,
                 scope: str = "heads", threshold_cap: float = 100.0):
        """The values as `CERSettings` (preference/settings.py) checks them."""
        self.beta0, self.delta, self.rho, self.cap = beta0, delta, rho, threshold_cap
        self.max_replay_ratio, self.reset_layers, self.scope = max_replay_ratio, reset_layers, scope
        self.q_max = -math.inf
        self.num_resets = 0
        self.replay_ratio = 1

    @classmethod
    def from_settings(cls, settings: Any, seed: int) -> "CER":
        """`cer.rule=cer`, built from the `cer` section like any rule (it draws nothing: the seed is unused)."""
        s = settings
        return cls(s.beta0, s.delta, s.rho, s.max_replay_ratio, s.reset_layers, s.scope, s.threshold_cap)

    @property
    def threshold(self) -> float:
        return cer_threshold(self.beta0, self.delta, self.rho, self.num_resets, self.cap)

    def observe(self, q: float) -> None:
        """Called after each actor update with the batch mean of min(Q1, Q2)."""
        if q > self.q_max:
            self.q_max = q

    def check(self) -> bool:
        """Algorithm 2, lines 3–8 without the reset itself: True when the critic has exploited the reward."""
        if self.q_max <= self.threshold:
            return False
        self.replay_ratio = min(self.replay_ratio + 1, self.max_replay_ratio)
        self.num_resets += 1
        self.q_max = -math.inf
        return True

    def reset_critic(self, agent: Any) -> list[str]:
        """Re-initialise the Q heads' last layers and copy them into the target; or, with scope `critic`, the
        official code's reset: the whole critic, its target and its optimiser re-created."""
        if self.scope == "critic":
            agent.reset_critic()
            return [name for name, _ in agent.critic.named_parameters()]
        names = []
        for head in ("Q1", "Q2"):
            online, target = getattr(agent.critic, head), getattr(agent.critic_target, head)
            names += [f"{head}.{n}" for n in selective_reset(online, self.reset_layers)]
            target.load_state_dict(online.state_dict())
            _forget_optimizer_state(agent.critic_opt, online)
        return names

    def reset_reward(self, ensemble: Any) -> list[str]:
        """The last Linear layers of every member's head; the official code (scope `critic`) keeps their Adam
        moments, the paper's selective reset starts them afresh like the layers."""
        names = []
        for i, member in enumerate(ensemble.members):
            names += [f"members.{i}.head.{n}" for n in selective_reset(member.head, self.reset_layers)]
            if self.scope == "heads":
                _forget_optimizer_state(ensemble.opt, member.head)
        return names

    def state_dict(self) -> dict[str, Any]:
        return {"q_max": self.q_max, "num_resets": self.num_resets, "replay_ratio": self.replay_ratio}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.q_max, self.num_resets, self.replay_ratio = state["q_max"], state["num_resets"], state["replay_ratio"]
