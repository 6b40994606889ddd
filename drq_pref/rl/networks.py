"""DrQ-v2's networks: conv encoder, actor and twin critic, with its init, noise and schedule.

Shapes and widths are DrQ-v2's, so parameter counts match it for the same observation and action shapes.
"""
from __future__ import annotations

import math
import re

import torch
from torch import nn

from drq_pref.foundations.errors import DrqPrefError


def weight_init(module: nn.Module) -> None:
    """Orthogonal weights, zero biases; convs use the ReLU gain (DrQ-v2's init)."""
    if isinstance(module, nn.Linear):
        nn.init.orthogonal_(module.weight.data)
        if module.bias is not None:
            module.bias.data.fill_(0.0)
    elif isinstance(module, nn.Conv2d):
        nn.init.orthogonal_(module.weight.data, nn.init.calculate_gain("relu"))
        if module.bias is not None:
            module.bias.data.fill_(0.0)


DRQV2_FILTERS = 32  # the encoder's channels in DrQ-v2 (and in the official reward model); `num_filters`


class Encoder(nn.Module):
    """4 × conv 3×3 with 32 channels, the first with stride 2: 84×84 → 32×35×35. `filters` other than 32 is
    not DrQ-v2's network: a smaller one for quick runs (the tests' tiny budgets)."""

    def __init__(self, obs_shape: tuple[int, ...], filters: int = DRQV2_FILTERS):
        super().__init__()
        channels, height, _ = obs_shape
        self.convnet = nn.Sequential(
            nn.Conv2d(channels, filters, 3, stride=2), nn.ReLU(inplace=True),
            nn.Conv2d(filters, filters, 3, stride=1), nn.ReLU(inplace=True),
            nn.Conv2d(filters, filters, 3, stride=1), nn.ReLU(inplace=True),
            nn.Conv2d(filters, filters, 3, stride=1), nn.ReLU(inplace=True),
        )
        side = (height - 3) // 2 + 1 - 6
        self.repr_dim = filters * side * side
        self.apply(weight_init)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Float pixels in [0, 255] → flat features."""
        h = self.convnet(obs.mul(1.0 / 255.0).sub_(0.5))
        return h.flatten(1)


class StateEncoder(nn.Module):
    """No encoder: a flat state vector is its own representation (DrQ-v2's networks on simulator states, used
    by diagnostics that need a policy fast, e.g. scripts/make_behaviour_policies.py)."""

    def __init__(self, obs_shape: tuple[int, ...]):
        super().__init__()
        self.repr_dim = int(obs_shape[0])

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return obs


def trunk(repr_dim: int, feature_dim: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(repr_dim, feature_dim), nn.LayerNorm(feature_dim), nn.Tanh())


def mlp(in_dim: int, hidden_dim: int, out_dim: int) -> nn.Sequential:
    """The three-layer MLP head; CER's selective reset re-creates exactly these layers."""
    return nn.Sequential(
        nn.Linear(in_dim, hidden_dim), nn.ReLU(inplace=True),
        nn.Linear(hidden_dim, hidden_dim), nn.ReLU(inplace=True),
        nn.Linear(hidden_dim, out_dim),
    )


class TruncatedNormal(torch.distributions.Normal):
    """Gaussian whose samples are clipped to (-1, 1) with a straight-through gradient (DrQ-v2's noise)."""

    def __init__(self, loc: torch.Tensor, scale: torch.Tensor, low: float = -1.0, high: float = 1.0, eps: float = 1e-6):
        super().__init__(loc, scale, validate_args=False)
        self.low, self.high, self.eps = low, high, eps

    def _clamp(self, x: torch.Tensor) -> torch.Tensor:
        clamped = torch.clamp(x, self.low + self.eps, self.high - self.eps)
        return x - x.detach() + clamped.detach()

    def sample(self, clip: float | None = None, sample_shape: torch.Size = torch.Size()) -> torch.Tensor:
        shape = self._extended_shape(sample_shape)
        eps = torch.randn(shape, dtype=self.loc.dtype, device=self.loc.device) * self.scale
        if clip is not None:
            eps = torch.clamp(eps, -clip, clip)
        return self._clamp(self.loc + eps)


def fp32_output(head: nn.Sequential, x: torch.Tensor, tail: int = 1) -> torch.Tensor:
    """A head whose last `tail` modules (its output Linear, and a squashing tanh after it) run in fp32 even under
    bf16 autocast: what leaves a network as data is fp32. In bf16, Q values of a few hundred round to whole units
    (coarser than the TD errors they learn from), and tanh(3.5) rounds to exactly 1.0, where its gradient is
    exactly zero and a relabelled reward is quantised to 2^-8. The heavy encoder and trunks stay bf16; this costs
    one small layer per head."""
    hidden = head[:-tail](x)
    with torch.autocast(hidden.device.type, enabled=False):
        return head[-tail:](hidden.float())


class Actor(nn.Module):
    def __init__(self, repr_dim: int, action_dim: int, feature_dim: int, hidden_dim: int):
        super().__init__()
        self.trunk = trunk(repr_dim, feature_dim)
        self.policy = mlp(feature_dim, hidden_dim, action_dim)
        self.apply(weight_init)

    def forward(self, features: torch.Tensor, std: float | torch.Tensor) -> TruncatedNormal:
        """`std` may be a 0-dim tensor: a compiled actor then keeps one graph while the schedule moves."""
        mu = torch.tanh(fp32_output(self.policy, self.trunk(features)))
        return TruncatedNormal(mu, torch.ones_like(mu) * std)


class Critic(nn.Module):
    def __init__(self, repr_dim: int, action_dim: int, feature_dim: int, hidden_dim: int):
        super().__init__()
        self.trunk = trunk(repr_dim, feature_dim)
        self.Q1 = mlp(feature_dim + action_dim, hidden_dim, 1)
        self.Q2 = mlp(feature_dim + action_dim, hidden_dim, 1)
        self.apply(weight_init)

    def forward(self, features: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.trunk(features)
        h_action = torch.cat([h, action.to(h.dtype)], dim=-1)
        return fp32_output(self.Q1, h_action), fp32_output(self.Q2, h_action)


def random_shift(obs: torch.Tensor, pad: int = 4, shift: torch.Tensor | None = None) -> torch.Tensor:
    """DrQ's augmentation: replicate-pad by `pad`, then crop back at a random integer offset per image.

    Done as one gather with clamped indices (clamping an index is replicate padding), so it works on
    uint8 and returns a channels-last tensor without building the padded copy.
    """
    n, _, h, w = obs.shape
    if shift is None:  # (n, 2): row and column offsets into the padded image, in [0, 2 * pad]
        shift = torch.randint(0, 2 * pad + 1, (n, 2), device=obs.device)
    rows = (torch.arange(h, device=obs.device) + shift[:, :1] - pad).clamp_(0, h - 1)  # (n, h)
    cols = (torch.arange(w, device=obs.device) + shift[:, 1:] - pad).clamp_(0, w - 1)  # (n, w)
    batch = torch.arange(n, device=obs.device)[:, None, None]
    shifted = obs[batch, :, rows[:, :, None], cols[:, None, :]]  # (n, h, w, c)
    return shifted.permute(0, 3, 1, 2)


_LINEAR = re.compile(r"^linear\(\s*([^,]+),\s*([^,]+),\s*([^,]+)\)$")


def parse_schedule(schedule: str | float) -> None:
    """Fail early, with one line, on a schedule string `schedule_value` cannot read."""
    schedule_value(schedule, 0)


def schedule_value(schedule: str | float, step: int) -> float:
    """A constant, or DrQ-v2's `linear(init, final, duration)` over agent steps."""
    if isinstance(schedule, (int, float)):
        return float(schedule)
    try:
        return float(schedule)
    except ValueError:
        pass
    match = _LINEAR.match(str(schedule).strip())
    if not match:
        raise DrqPrefError(f"stddev_schedule must be a number or linear(init,final,duration), got {schedule!r}")
    try:
        init, final, duration = (float(g) for g in match.groups())
    except ValueError:
        raise DrqPrefError(f"stddev_schedule's linear(init,final,duration) takes three numbers, got {schedule!r}") from None
    if not 0 < duration < math.inf:
        raise DrqPrefError(f"stddev_schedule's duration must be a positive number of steps, got {schedule!r}")
    mix = min(max(step / duration, 0.0), 1.0)
    return (1.0 - mix) * init + mix * final
