"""CER, critic-exploited reset (paper Algorithm 2, pixel variant of Appendix C.2).

Q_max is the running maximum of the critic's batch-mean min(Q1, Q2) since the last reset. After each feedback
session but the first, if Q_max > β_i: raise the replay ratio, β_{i+1} = min(β_i + δ·ρ^i, cap), and reset
only the last three Linear layers of the Q heads and reward heads, keeping every encoder.
"""
from __future__ import annotations

from typing import Callable

from torch import nn

from drq_pref.errors import DrqPrefError
from drq_pref.networks import weight_init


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
