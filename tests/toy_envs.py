"""Factories for tests/envs/test_custom_envs.py (`task_name="toy_envs:<name>"`): a tiny numpy Gymnasium env that is
not MuJoCo, dm_control envs, and factories that make_env must refuse in one line."""
from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import TimeLimit

TARGET = np.zeros(2)


class DotEnv(gymnasium.Env):
    """A dot on a 48x64 canvas that the action pushes about; success when it is near the centre cross."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, render_mode: str | None = "rgb_array", seed: int | None = None):
        self.render_mode = render_mode
        self.built_with_seed = seed  # what the factory was given, for the seed rule's test
        self.observation_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        # lopsided bounds, so that rescaling from [-1, 1] shows
        self.action_space = spaces.Box(np.array([-0.2, -0.1], np.float32), np.array([0.2, 0.3], np.float32))
        self.pos = np.zeros(2)
        self.last_action: np.ndarray | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.pos = self.np_random.uniform(-0.9, 0.9, 2)
        return self.pos.astype(np.float32), {}

    def step(self, action):
        self.last_action = np.array(action)
        self.pos = np.clip(self.pos + np.asarray(action, np.float64), -1.0, 1.0)
        distance = float(np.linalg.norm(self.pos - TARGET))
        return self.pos.astype(np.float32), -distance, False, False, {"success": float(distance < 0.15)}

    def render(self):
        frame = np.zeros((48, 64, 3), np.uint8)
        frame[24, 28:37] = frame[20:29, 32] = (0, 0, 255)  # the target
        row, col = (int(round((1 - self.pos[1]) * 21 + 2)), int(round((self.pos[0] + 1) * 29 + 2)))
        frame[row - 2:row + 3, col - 2:col + 3] = (255, 200, 0)
        return frame


def make_dot(seed: int | None = None, max_episode_steps: int = 20) -> gymnasium.Env:
    return TimeLimit(DotEnv(seed=seed), max_episode_steps)


def make_dot_unseeded(max_episode_steps: int = 20) -> gymnasium.Env:
    return TimeLimit(DotEnv(), max_episode_steps)


def make_cartpole(seed: int):
    from dm_control import suite

    return suite.load("cartpole", "balance", task_kwargs={"random": seed})


def make_cartpole_unseeded():
    from dm_control import suite

    return suite.load("cartpole", "balance")


def make_cartpole_forever():
    """dm_control's cartpole balance as a control.Environment of one's own, without a time limit."""
    from dm_control.rl import control
    from dm_control.suite import cartpole

    physics = cartpole.Physics.from_xml_string(*cartpole.get_model_and_assets())
    return control.Environment(physics, cartpole.Balance(swing_up=False, sparse=False))


class _DiscreteDot(DotEnv):
    def __init__(self):
        super().__init__()
        self.action_space = spaces.Discrete(4)


class _BlankDot(DotEnv):
    def render(self):
        return None


def make_discrete() -> gymnasium.Env:
    return TimeLimit(_DiscreteDot(), 20)


def make_no_render() -> gymnasium.Env:
    return TimeLimit(DotEnv(render_mode=None), 20)


def make_render_none() -> gymnasium.Env:
    return TimeLimit(_BlankDot(), 20)


def make_unbounded() -> gymnasium.Env:
    env = DotEnv()
    env.action_space = spaces.Box(-np.inf, np.inf, (2,), np.float32)
    return TimeLimit(env, 20)


def make_no_limit() -> gymnasium.Env:
    return DotEnv()


def make_boom(level: int = 7):
    raise ValueError(f"no such level: {level}\n(see the level list)")


def make_not_env():
    return 42


BOX_XML = """<mujoco><worldbody><light pos="0 0 2"/><geom type="plane" size="1 1 .1"/>
<body name="box" pos="0 0 .2"><joint name="slide" type="slide" axis="1 0 0"/><geom type="box" size=".1 .1 .1"
rgba=".8 .2 .2 1"/></body></worldbody><actuator><motor joint="slide" ctrlrange="-1 1"/></actuator></mujoco>"""


def make_box_domain(seed: int):
    """A dm_control domain of one's own, with no camera in its model (the free camera frames it)."""
    from dm_control.rl import control
    from dm_control.suite import base
    from dm_control import mujoco

    class Push(base.Task):
        def initialize_episode(self, physics):
            physics.named.data.qpos["slide"] = self.random.uniform(-0.3, 0.3)

        def get_observation(self, physics):
            return {"position": physics.data.qpos.copy()}

        def get_reward(self, physics):
            return float(abs(physics.data.qpos[0]) < 0.05)

    return control.Environment(mujoco.Physics.from_xml_string(BOX_XML), Push(random=seed), time_limit=2.0)
