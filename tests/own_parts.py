"""A user's own parts, outside the package, as tests/preference/test_own_parts.py plugs them in by import path
(`sampler.name=own_parts:CountingSampler`, ...). Each is built as `Name(settings, seed)`."""
import math

import numpy as np

from drq_pref.preference.cer import selective_reset
from drq_pref.preference.reward_learning import BradleyTerry
from drq_pref.preference.samplers import Query, candidate_pool
from drq_pref.preference.teachers import Labels


class CountingSampler:
    """Uniform pairs from the query buffer; counts the sessions it sampled (its state, checkpointed)."""

    def __init__(self, settings, seed):
        self.sessions = 0

    def __call__(self, ctx, num_queries):
        self.sessions += 1
        pool = candidate_pool(ctx, 2 * num_queries)
        return Query(pool[:num_queries], pool[num_queries:], pool)

    def state_dict(self):
        return {"sessions": self.sessions}

    def load_state_dict(self, state):
        self.sessions = state["sessions"]


class HoldingSampler(CountingSampler):
    """A sampler that holds something from the moment it is built (a file, a connection): each one built is
    listed in HELD until its close()."""

    HELD: list = []

    def __init__(self, settings, seed):
        super().__init__(settings, seed)
        HoldingSampler.HELD.append(self)

    def close(self):
        HoldingSampler.HELD.remove(self)


class TrueRewardTeacher:
    """Prefers the segment with the larger true return (equal returns: 0.5), and looks away from a pair, skipping
    it, with probability `look_away` on a draw of its own generator, whose state it checkpoints."""

    waits_for_people = False
    look_away = 0.4

    def __init__(self, settings, seed):
        self.rng = np.random.default_rng(seed + 99)

    def answer(self, question):
        q = question
        r1 = q.buffer.window(q.starts_1, q.segment, "true_reward")[0].sum(1)
        r2 = q.buffer.window(q.starts_2, q.segment, "true_reward")[0].sum(1)
        away = self.rng.random(len(r1)) < self.look_away
        kept = np.flatnonzero(~away)
        targets = np.where(r1 == r2, 0.5, r2 > r1)[kept].astype(np.float32)
        return q.starts_1, q.starts_2, Labels(targets, kept, np.flatnonzero(away))

    def state_dict(self):
        return {"rng": self.rng.bit_generator.state}

    def load_state_dict(self, state):
        self.rng.bit_generator.state = state["rng"]

    def close(self):
        pass


class CountingLearner:
    """The built-in Bradley–Terry learner, counting the sessions it trained (its state)."""

    def __init__(self, settings, seed):
        self.inner, self.trained = BradleyTerry(settings, seed), 0

    def train(self, ensemble, store, buffer, rng, ssl, on_epoch):
        self.trained += 1
        return self.inner.train(ensemble, store, buffer, rng, ssl, on_epoch)

    def state_dict(self):
        return {"trained": self.trained}

    def load_state_dict(self, state):
        self.trained = state["trained"]


class EverySessionReset:
    """Resets the last layer of the Q and reward heads at every session it is asked about; keeps the ratio at 1."""

    threshold = 0.0
    replay_ratio = 1

    def __init__(self, settings, seed):
        self.q_max, self.resets = -math.inf, 0

    def observe(self, q):
        self.q_max = max(self.q_max, q)

    def check(self):
        self.resets += 1
        return True

    def reset_reward(self, ensemble):
        for member in ensemble.members:
            selective_reset(member.head, 1)

    def reset_critic(self, agent):
        for head in (agent.critic.Q1, agent.critic.Q2):
            selective_reset(head, 1)

    def state_dict(self):
        return {"q_max": self.q_max, "resets": self.resets}

    def load_state_dict(self, state):
        self.q_max, self.resets = state["q_max"], state["resets"]


class Mute:
    """No teacher: it has state but never answers."""

    def __init__(self, settings, seed):
        pass

    def state_dict(self):
        return {}

    def load_state_dict(self, state):
        pass

    def close(self):
        pass


NOT_A_FACTORY = 3


class Boom:
    """A part whose constructor fails, as a user's first draft may."""

    def __init__(self, settings, seed):
        raise ValueError("no such mode: 'fast'")
