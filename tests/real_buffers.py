"""Real pixel buffers that tests of several parts read: three cartpole swing-up episodes at 84 pixels, and a few
cartpole steps at 32 pixels (label clips are cut from them)."""
import numpy as np

from drq_pref import ReplayBuffer, make_env

EPISODE = 60  # agent steps per episode (cartpole: 1000 frames / action repeat 16 ≈ 63; we cut at 60)


def three_episodes() -> ReplayBuffer:
    env = make_env("cartpole_swingup", seed=1, action_repeat=4, render_quality="fast")
    buffer = ReplayBuffer(1000, (9, 84, 84), (1,), 3, 1, seed=0)
    rng = np.random.default_rng(0)
    for _ in range(3):
        ts = env.reset()
        buffer.add(ts)
        for t in range(EPISODE):
            ts = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
            if t == EPISODE - 1:
                ts = ts._replace(step_type=2)
            buffer.add(ts)
    return buffer


def cartpole_steps():
    env = make_env("cartpole_balance", seed=1, render_quality="fast", image_size=32, action_repeat=8)
    buffer = ReplayBuffer(200, env.observation_spec().shape, env.action_spec().shape)
    rng = np.random.default_rng(0)
    buffer.add(env.reset())
    for _ in range(30):
        buffer.add(env.step(rng.uniform(-1, 1, env.action_spec().shape).astype(np.float32)))
    return env, buffer
