"""Query samplers: which segment pairs a feedback session asks the teacher about.

All draw candidates uniformly from the query buffer (the most recent N complete episodes):
  uniform       K pairs of uniformly drawn segments (what the official pixel code's PEBBLE and SURF ask in every
                session; QPA's `recent` is this over a short query buffer);
  disagreement  L·K candidate pairs, keep the K on which the reward ensemble disagrees most (PEBBLE's own paper);
  pls           2·L·K candidates, drawn by inverse rank of their likelihood under the current policy (PoLiCER).
Your own sampler (`sampler.name=module.path:Name`) satisfies `Sampler`; drq_pref.preference.parts loads it.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np
import torch

from drq_pref.rl.agent import DrQV2Agent
from drq_pref.foundations.errors import DrqPrefError
from drq_pref.preference.preference_store import window_length
from drq_pref.preference.pls import pls_probabilities
from drq_pref.rl.replay import ReplayBuffer
from drq_pref.preference.reward import RewardEnsemble


@dataclass
class SamplerContext:
    buffer: ReplayBuffer
    agent: DrQV2Agent
    ensemble: RewardEnsemble
    step: int
    rng: np.random.Generator
    segment: int
    time_shift: int
    query_buffer_episodes: int
    pool_scale: int = 10
    alpha: float = 1.0


class Query(NamedTuple):
    starts_1: np.ndarray
    starts_2: np.ndarray
    pool: np.ndarray  # every candidate start the sampler looked at


@runtime_checkable
class Sampler(Protocol):
    """The seam `sampler.name`: which segment pairs a feedback session asks its teacher about.

    Called once a session, before the teacher (from `Feedback.session`, when `PreferenceReward.before_step` finds
    a session due), with the session's `SamplerContext` (buffer, agent, ensemble, the agent's step, the session's
    generator `rng`, segment length, query buffer) and the number of queries K. Returns a `Query`: K starts for
    each side and the candidates it looked at (`pool`, at least one; feedback.csv compares the policy's
    likelihood of the pairs with a uniform draw from it). Draws from `ctx.rng` are checkpointed with the session.
    A sampler with state of its own gives it to each checkpoint by `state_dict()` (data only: tensors, numeric
    arrays, numbers, strings, lists and dicts of them) and takes it back on resume by `load_state_dict(state)`;
    both are optional (the built-ins are plain functions and keep none)."""

    def __call__(self, ctx: SamplerContext, num_queries: int) -> Query: ...


def candidate_pool(ctx: SamplerContext, size: int) -> np.ndarray:
    """`size` distinct segment starts drawn uniformly from the query buffer; each window fits inside its episode.

    Distinct, so that no query compares a segment with itself; only a query buffer with fewer windows than
    `size` (a tiny test run) repeats some."""
    episodes = ctx.buffer.episodes(last=ctx.query_buffer_episodes)
    window = window_length(ctx.segment, ctx.time_shift)
    room = [(begin, n - window + 1) for begin, n in episodes if n >= window]
    if not room:
        longest = max((n for _, n in episodes), default=0)
        raise DrqPrefError(f"segment window of {window} steps is longer than any held episode ({longest} steps)")
    begins = np.array([begin for begin, _ in room], np.int64)
    ends = np.cumsum([count for _, count in room])  # windows of episodes 0..i, numbered consecutively
    flat = ctx.rng.choice(int(ends[-1]), size=size, replace=size > ends[-1])
    episode = np.searchsorted(ends, flat, side="right")
    offsets = flat - np.concatenate([[0], ends[:-1]])[episode]
    return begins[episode] + ctx.time_shift + offsets


@torch.no_grad()
def policy_loglik(agent: DrQV2Agent, buffer: ReplayBuffer, starts: np.ndarray, length: int, step: int,
                  chunk: int = 512) -> np.ndarray:
    """Mean log π(a_t|s_t) over action dims and time of each segment, under the current scheduled std. The
    segments are read from the buffer a few at a time (about `chunk` observations), so a pool of 2·L·K long
    segments never sits in memory at once."""
    was_training = agent.training
    agent.train(False)
    per_read = max(1, chunk // length)
    out = np.empty(len(starts), np.float64)
    for first in range(0, len(starts), per_read):
        obs, actions = buffer.window(starts[first:first + per_read], length, "obs", "action")
        n = len(obs)
        obs = obs.reshape(-1, *obs.shape[2:])
        actions = np.clip(actions.reshape(-1, actions.shape[-1]), -1 + 1e-6, 1 - 1e-6)
        loglik = np.empty(len(obs), np.float64)
        for lo in range(0, len(obs), chunk):
            with agent.autocast():
                dist = agent.policy(agent.encode(torch.as_tensor(obs[lo:lo + chunk], device=agent.device)), step)
            a = torch.as_tensor(actions[lo:lo + chunk], device=agent.device)
            loglik[lo:lo + chunk] = dist.log_prob(a).mean(-1).double().cpu().numpy()
        out[first:first + n] = loglik.reshape(n, length).mean(1)
    agent.train(was_training)
    return out


def uniform(ctx: SamplerContext, num_queries: int) -> Query:
    pool = candidate_pool(ctx, 2 * num_queries)
    return Query(pool[:num_queries], pool[num_queries:], pool)


def disagreement(ctx: SamplerContext, num_queries: int) -> Query:
    pool = candidate_pool(ctx, 2 * ctx.pool_scale * num_queries)
    s1, s2 = np.split(pool, 2)
    obs_1, act_1 = ctx.buffer.window(s1, ctx.segment, "obs", "action")
    obs_2, act_2 = ctx.buffer.window(s2, ctx.segment, "obs", "action")
    spread = ctx.ensemble.preference_probabilities(obs_1, act_1, obs_2, act_2).std(0)
    top = np.argsort(-spread, kind="stable")[:num_queries]
    return Query(s1[top], s2[top], pool)


def pls(ctx: SamplerContext, num_queries: int) -> Query:
    """Algorithm 1: rank candidates by policy likelihood, draw 2K by inverse-rank weights, pair at random."""
    pool = candidate_pool(ctx, 2 * ctx.pool_scale * num_queries)
    p = pls_probabilities(policy_loglik(ctx.agent, ctx.buffer, pool, ctx.segment, ctx.step), ctx.alpha)
    chosen = ctx.rng.choice(len(pool), size=2 * num_queries, replace=False, p=p)
    ctx.rng.shuffle(chosen)
    return Query(pool[chosen[:num_queries]], pool[chosen[num_queries:]], pool)


# the built-ins by name (drq_pref.preference.parts loads them as it loads yours)
SAMPLERS: dict[str, Sampler] = {"uniform": uniform, "recent": uniform, "disagreement": disagreement, "pls": pls}
