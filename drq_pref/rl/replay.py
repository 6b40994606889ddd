"""Replay buffer in RAM that stores each frame once and stacks at sample time.

Rows are time steps in DrQ-v2's convention: row t holds the newest frame of observation t, the action that
led to it, the reward that came with it and its discount (a first step has a zero action and reward).
A transition starting at t is (obs_t, action_{t+1}, n-step reward of rows t+1..t+n, obs_{t+n}).
Steps are addressed by their absolute index (0, 1, ... since the buffer was made); row = index % capacity.
FIFO eviction overwrites the oldest rows. Stacking never crosses an episode start: earlier frames are
replaced by the episode's first frame.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from drq_pref.envs.timestep import TimeStep
from drq_pref.foundations.errors import DrqPrefError


class ReplayBuffer:
    def __init__(
        self,
        capacity: int,
        obs_shape: tuple[int, ...],
        action_shape: tuple[int, ...],
        frame_stack: int = 3,
        nstep: int = 1,
        discount: float = 0.99,
        seed: int = 0,
    ):
        if capacity <= nstep + frame_stack:
            raise DrqPrefError(f"replay_buffer_size must exceed nstep + frame_stack, got {capacity}")
        channels = obs_shape[0] // frame_stack
        self.capacity = int(capacity)
        self.frame_stack = frame_stack
        self.nstep = nstep
        self.discount = discount
        self.frame_shape = (channels, *obs_shape[1:])
        self.frames = np.zeros((capacity, *self.frame_shape), np.uint8)
        self.actions = np.zeros((capacity, *action_shape), np.float32)
        self.rewards = np.zeros(capacity, np.float32)  # what the agent learns from; relabelled in place
        self.true_rewards = np.zeros(capacity, np.float32)  # the environment's, for scripted teachers and metrics
        self.discounts = np.zeros(capacity, np.float32)
        self.step_in_episode = np.zeros(capacity, np.int32)
        self.valid = np.zeros(capacity, bool)  # a full n-step transition starts at this row
        self._last = np.zeros(capacity, bool)  # this step ended its episode
        self.total = 0  # steps ever added; the next absolute index
        # Samples stop before `committed`: steps after it await their predicted reward (end of episode).
        self.committed = 0
        self.auto_commit = True  # true-reward training: every step is final when added
        self.episode_starts: list[int] = []  # absolute index of each episode's first step
        # the simulator state of each step, to re-render clips for people at their size (made at the first add)
        self.physics: np.ndarray | None = None
        self.scenes: dict[int, np.ndarray] = {}  # episode start -> the model fields its reset set
        self.rng = np.random.default_rng(seed)
        self.mirror: Any = None  # a DeviceReplay when batches are gathered on the training device
        self.rewards_version = 0  # counts relabels, so a mirror knows when to copy the reward column again
        self.loads = 0  # counts restores, so a mirror copies everything again

    def store_on(self, device: Any) -> None:
        """Mirror the columns a batch reads on `device`: batches then come back as tensors there."""
        from drq_pref.rl.replay_device import DeviceReplay

        self.mirror = DeviceReplay(self, device)

    # ------------------------------------------------------------------ writing
    def add(self, time_step: TimeStep) -> None:
        t, row = self.total, self.total % self.capacity
        step = 0 if time_step.first() else int(self.step_in_episode[(t - 1) % self.capacity]) + 1
        if not time_step.first() and t == 0:
            raise DrqPrefError("the first step added to a replay buffer must start an episode")
        self.frames[row] = time_step.observation[-self.frame_shape[0]:]
        self.actions[row] = time_step.action
        self.rewards[row] = time_step.reward
        self.true_rewards[row] = time_step.reward
        self.discounts[row] = time_step.discount
        self.step_in_episode[row] = step
        self.valid[row] = False
        self._last[row] = time_step.last()
        if time_step.physics is not None:
            if self.physics is None:
                self.physics = np.zeros((self.capacity, len(time_step.physics)), np.float64)
            self.physics[row] = time_step.physics
        if step >= self.nstep:
            self.valid[(t - self.nstep) % self.capacity] = True
        if step == 0:
            self.episode_starts.append(t)
            if time_step.scene is not None:
                self.scenes[t] = time_step.scene
            self.prune_episode_starts()
        self.total += 1
        if self.auto_commit:
            self.committed = self.total

    def commit(self) -> None:
        """Steps added so far may be sampled: their rewards are final (called after predicting them)."""
        self.committed = self.total

    def episodes(self, last: int | None = None) -> list[tuple[int, int]]:
        """(first index, number of transitions) of complete episodes still fully held, oldest first."""
        tail = self.episode_starts[-(last + 1):] if last else self.episode_starts  # the hot path asks for few
        starts = [s for s in tail if s >= self.oldest]
        out = []
        for begin, end in zip(starts, starts[1:] + [None]):
            if end is None:
                end = self.total
                if not self._ends_episode(end - 1):
                    break
            out.append((begin, end - 1 - begin))
        return out[-last:] if last else out

    @property
    def episode_open(self) -> bool:
        """The newest step belongs to an episode still under way."""
        return self.total > 0 and not self._ends_episode(self.total - 1)

    def _ends_episode(self, index: int) -> bool:
        return bool(self._last[index % self.capacity])

    # ------------------------------------------------------------------ reading
    def __len__(self) -> int:
        return min(self.total, self.capacity)

    @property
    def oldest(self) -> int:
        """Absolute index of the oldest step still held."""
        return max(0, self.total - self.capacity)

    @property
    def nbytes(self) -> int:
        arrays = (self.frames, self.actions, self.rewards, self.true_rewards, self.discounts, self.step_in_episode,
                  self.valid, self._last, *(() if self.physics is None else (self.physics,)))
        return int(sum(a.nbytes for a in arrays))

    def stack_indices(self, index: np.ndarray) -> np.ndarray:
        """Rows of the frames that make up observation `index` (absolute), oldest first: shape (..., stack)."""
        index = np.asarray(index, np.int64)
        # Never reach past the episode's first frame, nor past the oldest frame still held (FIFO may have
        # overwritten an episode's beginning): those rows now hold the newest steps.
        start = np.maximum(index - self.step_in_episode[index % self.capacity], self.oldest)
        back = np.arange(self.frame_stack - 1, -1, -1)
        absolute = np.maximum(index[..., None] - back, start[..., None])
        return absolute % self.capacity

    def observations(self, index: np.ndarray) -> np.ndarray:
        """Stacked uint8 observations (..., 3 * stack, H, W) for absolute indices."""
        index = np.asarray(index, np.int64)
        frames = self.frames[self.stack_indices(index)]  # (..., stack, C, H, W)
        return frames.reshape(*index.shape, -1, *self.frame_shape[1:])

    def _check_held(self, index: np.ndarray) -> None:
        if np.any(index < self.oldest) or np.any(index >= self.total):
            raise DrqPrefError(f"replay indices outside the held range [{self.oldest}, {self.total})")

    def sample_indices(self, batch_size: int, low: int = 0) -> np.ndarray:
        """Uniform over valid transition starts from `low` on (rejection sampling; invalid starts are rare)."""
        low = max(low, 0 if self.total <= self.capacity else self.oldest + self.frame_stack - 1)
        high = self.committed - self.nstep
        out = np.empty(0, np.int64)
        for _ in range(100):
            if high <= low or out.size >= batch_size:
                break
            draw = self.rng.integers(low, high, size=2 * batch_size - out.size)
            out = np.concatenate([out, draw[self.valid[draw % self.capacity]]])
        if out.size < batch_size:
            raise DrqPrefError("the replay buffer holds no complete transition yet")
        return out[:batch_size]

    def nstep_rows(self, index: np.ndarray) -> np.ndarray:
        """(len(index), nstep) rows of the steps a transition from `index` sums rewards over; the first holds its
        action."""
        return (np.asarray(index, np.int64)[:, None] + np.arange(1, self.nstep + 1)) % self.capacity

    def transitions(self, index: np.ndarray) -> dict[str, np.ndarray]:
        """n-step transitions starting at absolute indices (as DrQ-v2 builds them)."""
        reward = np.zeros(index.shape, np.float32)
        discount = np.ones(index.shape, np.float32)
        steps = self.nstep_rows(index)
        for i in range(self.nstep):
            reward += discount * self.rewards[steps[:, i]]
            discount *= self.discounts[steps[:, i]] * self.discount
        return {
            "obs": self.observations(index),
            "action": self.actions[steps[:, 0]],
            "reward": reward,
            "discount": discount,
            "next_obs": self.observations(index + self.nstep),
        }

    def batch(self, index: np.ndarray) -> dict[str, Any]:
        """The transitions an update trains on: numpy arrays, or tensors on the mirror's device."""
        return self.transitions(index) if self.mirror is None else self.mirror.transitions(index)

    def sample(self, batch_size: int) -> dict[str, Any]:
        return self.batch(self.sample_indices(batch_size))

    def prune_episode_starts(self) -> None:
        """Forget starts of evicted episodes (keeps the list as long as the buffer holds episodes)."""
        while len(self.episode_starts) > 1 and self.episode_starts[1] <= self.oldest:
            self.scenes.pop(self.episode_starts.pop(0), None)

    def episode_start(self, index: int) -> int:
        """Absolute index of the first step of the episode that step `index` belongs to."""
        return int(index - self.step_in_episode[index % self.capacity])

    def newest_frames(self, first: int, end: int) -> np.ndarray:
        """The frame each step of absolute indices [first, end) stored (every step, reset frames included)."""
        if first < self.oldest or end > self.total:
            raise IndexError(f"steps {first}..{end} are not all held (held: {self.oldest}..{self.total})")
        return self.frames[np.arange(first, end) % self.capacity]

    def window(self, starts: Any, length: int | None, *fields: str) -> tuple[np.ndarray, ...]:
        """The transitions from absolute `starts` (any shape) over `length` steps, one array per field asked
        ('obs', 'action', 'reward', 'true_reward', 'physics', and 'frame': the newest frame of the observation the
        action led to), each shaped (*starts.shape, length, ...); with
        `length=None`, one transition per start, (*starts.shape, ...). The one place that reads the row
        convention: transition t is observation t with the action, rewards and simulator state of row t + 1."""
        index, rows = self.window_index(starts, length)
        columns = {"action": self.actions, "reward": self.rewards, "true_reward": self.true_rewards,
                   "physics": self.physics, "frame": self.frames}
        out = []
        for field in fields:
            if field == "obs":
                out.append(self.observations(index))
            elif field in columns and columns[field] is not None:
                out.append(columns[field][rows])
            else:
                raise DrqPrefError(f"the replay buffer holds no {field!r} (fields: obs, {', '.join(columns)})")
        return tuple(out)

    def window_index(self, starts: Any, length: int | None) -> tuple[np.ndarray, np.ndarray]:
        """What `window` reads, checked (held, and inside one episode): the observation index of each transition,
        and the row of its action, rewards and simulator state. The device mirror gathers by the same two."""
        starts = np.asarray(starts, np.int64)
        index = starts if length is None else starts[..., None] + np.arange(length)
        last = starts + (1 if length is None else length)
        self._check_held(np.concatenate([starts.ravel(), last.ravel()]))
        if length is not None and np.any(self.step_in_episode[last % self.capacity]
                                         != self.step_in_episode[starts % self.capacity] + length):
            raise DrqPrefError(f"a window of {length} steps from {starts.ravel()[:4].tolist()} crosses an "
                               f"episode boundary")
        return index, (index + 1) % self.capacity

    def has_transition(self, index: np.ndarray) -> np.ndarray:
        """Where a transition starts at `index`: the next step belongs to the same episode."""
        return self.step_in_episode[(np.asarray(index, np.int64) + 1) % self.capacity] != 0

    def set_rewards(self, index: np.ndarray, values: np.ndarray) -> None:
        """Overwrite the reward of transitions starting at absolute `index` (the reward sits on row index+1)."""
        index = np.asarray(index, np.int64)
        self._check_held(index + 1)
        self.rewards[(index + 1) % self.capacity] = values
        self.rewards_version += 1

    # ------------------------------------------------------------------ checkpoints
    def row_ranges(self, start: int, end: int) -> list[tuple[int, int]]:
        """Rows of absolute indices [start, end) as at most two contiguous ranges (the buffer wraps)."""
        if end <= start:
            return []
        if end - start >= self.capacity:
            return [(0, self.capacity)]
        lo, hi = start % self.capacity, end % self.capacity
        return [(lo, hi)] if lo < hi else [(lo, self.capacity), (0, hi)] if hi else [(lo, self.capacity)]

    def state_dict(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """(small state, arrays of the held rows in row order) so a checkpoint writes only what is filled."""
        n = len(self)
        arrays = {
            "frames": self.frames[:n],
            "actions": self.actions[:n],
            "rewards": self.rewards[:n],
            "true_rewards": self.true_rewards[:n],
            "_last": self._last[:n],
            "discounts": self.discounts[:n],
            "step_in_episode": self.step_in_episode[:n],
            "valid": self.valid[:n],
        }
        if self.physics is not None:
            arrays["physics"] = self.physics[:n]
        if self.scenes:
            arrays["scenes"] = np.stack(list(self.scenes.values()))
        state = {"total": self.total, "committed": self.committed, "capacity": self.capacity,
                 "rng": self.rng.bit_generator.state, "scene_starts": list(self.scenes)}
        return state, arrays

    @classmethod
    def from_windows(cls, frames: np.ndarray, actions: np.ndarray, rewards: np.ndarray, true_rewards: np.ndarray,
                     frame_stack: int, nstep: int = 1, discount: float = 0.99, seed: int = 0,
                     physics: np.ndarray | None = None, scenes: np.ndarray | None = None) -> tuple[ReplayBuffer,
                                                                                                  np.ndarray]:
        """A buffer holding each of E stored windows as an episode of its own (a preference dataset's), and the
        row of each window's first observation. Window e has `frames[e]` (frame_stack - 1 + L + 1 frames: the
        rows its stacked observations reach back to, then its L + 1 observations) and L transitions
        (`actions[e]`, `rewards[e]`, `true_rewards[e]`, `physics[e]`); `scenes[e]` its scene, where it rerenders."""
        episodes, rows = frames.shape[:2]
        length = actions.shape[1]
        stack = rows - length
        step = np.tile(np.arange(rows, dtype=np.int32), episodes)

        def after_prefix(values: np.ndarray) -> np.ndarray:  # a window's transitions are its last L rows
            out = np.zeros((episodes, rows, *values.shape[2:]), values.dtype)
            out[:, stack:] = values
            return out.reshape(episodes * rows, *values.shape[2:])

        arrays = {"frames": frames.reshape(episodes * rows, *frames.shape[2:]), "actions": after_prefix(actions),
                  "rewards": after_prefix(rewards), "true_rewards": after_prefix(true_rewards),
                  "step_in_episode": step, "discounts": np.ones(len(step), np.float32), "_last": step == rows - 1,
                  "valid": step + nstep <= rows - 1}
        state: dict[str, Any] = {"total": len(step), "committed": len(step), "scene_starts": []}
        if physics is not None and scenes is not None:
            arrays["physics"], arrays["scenes"] = after_prefix(physics), scenes.reshape(episodes, -1)
            state["scene_starts"] = [e * rows for e in range(episodes)]
        capacity = max(len(step), frame_stack + nstep + 1)
        buffer = cls(capacity, (frame_stack * frames.shape[2], *frames.shape[3:]), actions.shape[2:], frame_stack,
                     nstep, discount, seed)
        buffer.load_state_dict({**state, "capacity": capacity, "rng": buffer.rng.bit_generator.state}, arrays)
        return buffer, np.arange(episodes, dtype=np.int64) * rows + stack - 1

    def load_state_dict(self, state: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        if state["capacity"] != self.capacity:
            raise DrqPrefError(
                f"checkpoint replay capacity {state['capacity']} differs from replay_buffer_size {self.capacity}"
            )
        arrays = dict(arrays)
        scenes = arrays.pop("scenes", np.zeros((0, 0)))
        self.scenes = dict(zip(state["scene_starts"], scenes))
        if "physics" in arrays and self.physics is None:
            self.physics = np.zeros((self.capacity, arrays["physics"].shape[1]), np.float64)
        for name, value in arrays.items():
            getattr(self, name)[: len(value)] = value
        self.total = int(state["total"])
        self.committed = int(state["committed"])
        index = np.arange(self.oldest, self.total)
        self.episode_starts = [int(i) for i in index[self.step_in_episode[index % self.capacity] == 0]]
        self.rng.bit_generator.state = state["rng"]
        self.loads += 1
