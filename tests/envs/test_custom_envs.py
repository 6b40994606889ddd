"""Any Gymnasium env (`gym:<ID>`) and any user factory (`module:callable`) as a pixel environment, for real:
gymnasium's MuJoCo InvertedPendulum, a numpy toy env and dm_control envs from tests/toy_envs.py."""
import cv2
import numpy as np
import pytest
from omegaconf import OmegaConf

from drq_pref import DrqPrefError, make_env
from drq_pref.envs import action_dim, resolve_task

PENDULUM = "gym:InvertedPendulum-v5"


def pendulum(seed=1, **kwargs):
    return make_env(PENDULUM, seed=seed, image_size=32, render_quality="fast", **kwargs)


def balancing(env) -> np.ndarray:
    """An action that keeps the pole up for a few dozen steps (random ones topple it in about seven)."""
    data = env.source._env.unwrapped.data
    return np.clip([2.0 * data.qpos[1] + 0.5 * data.qvel[1]], -1, 1).astype(np.float32)


def test_gym_mujoco_env_frames_actions_and_flags():
    env = pendulum(action_repeat=2)
    assert env.rerenders and env.exact_resume and env.episode_length == 500  # 1000 steps registered
    ts = env.reset()
    assert ts.first() and ts.observation.shape == (9, 32, 32) and ts.observation.dtype == np.uint8
    assert ts.observation.std() > 0 and ts.physics is not None and ts.scene is not None and ts.success is None
    data = env.source._env.unwrapped.data
    for action, ctrl in ((0.25, 0.75), (-0.25, -0.75), (1.0, 3.0), (-1.0, -3.0)):  # [-1, 1] to [-3, 3]
        ts = env.step(np.array([action], np.float32))
        assert data.ctrl[0] == ctrl and ts.physics is not None
    again = pendulum(action_repeat=2).reset().observation
    np.testing.assert_array_equal(again, pendulum(action_repeat=2).reset().observation)
    assert not np.array_equal(again, pendulum(seed=2, action_repeat=2).reset().observation)


def test_gym_termination_ends_with_discount_0_and_a_time_limit_with_discount_1():
    env = pendulum(action_repeat=2)
    ts, steps = env.reset(), 0
    while not ts.last():
        ts = env.step(np.ones(1, np.float32))  # full force topples the pole: terminated
        steps += 1
    assert ts.discount == 0.0 and steps < env.episode_length
    short = pendulum(action_repeat=2, env_kwargs={"max_episode_steps": 5})
    assert short.episode_length == 3  # ceil(5 / 2)
    ts, steps = short.reset(), 0
    while not ts.last():
        ts = short.step(np.zeros(1, np.float32))
        steps += 1
    assert steps == 3 and ts.discount == 1.0  # truncated, not terminated


def test_gym_stored_step_renders_again_at_any_size_in_another_env():
    env, other = pendulum(seed=1), pendulum(seed=2)
    first = ts = env.reset()
    for _ in range(6):
        ts = env.step(balancing(env))
    assert ts.mid() and ts.scene is None
    frame = other.render_state(ts.physics, first.scene, 32)
    np.testing.assert_array_equal(frame, ts.observation[-3:].transpose(1, 2, 0))
    large = other.render_state(ts.physics, first.scene, 96)
    assert large.shape == (96, 96, 3) and large.std() > 0
    np.testing.assert_array_equal(large, env.render(96))
    assert other.render(700).shape == (700, 700, 3)  # beyond the model's 640-pixel offscreen buffer
    with pytest.raises(DrqPrefError, match="stored state of 3 numbers does not fit"):
        other.render_state(np.zeros(3), first.scene, 32)


def test_gym_replayed_episode_puts_the_simulator_back_exactly():
    used, fresh = pendulum(seed=3, action_repeat=2), pendulum(seed=3, action_repeat=2)
    ts = used.reset()
    while not ts.last():
        ts = used.step(np.ones(1, np.float32))
    start_rng = used.get_rng_state()
    used.reset()
    actions = []
    for _ in range(8):
        actions.append(balancing(used))
        ts = used.step(actions[-1])
    assert ts.mid()
    actions = np.stack(actions)
    fresh_rng = fresh.get_rng_state()
    replayed = fresh.replay_episode(start_rng, actions, ts.observation)
    assert replayed.reward == ts.reward and np.array_equal(replayed.physics, ts.physics)
    np.testing.assert_array_equal(fresh.source.physics_state(), used.source.physics_state())
    assert repr(fresh.get_rng_state()) == repr(fresh_rng)
    action = balancing(used)
    a, b = used.step(action), fresh.step(action)
    np.testing.assert_array_equal(a.observation, b.observation)
    np.testing.assert_array_equal(a.physics, b.physics)


def test_toy_env_frames_are_resized_and_keep_no_states():
    env = make_env("toy_envs:make_dot", seed=3, image_size=32, action_repeat=1)
    assert not env.rerenders and not env.exact_resume and env.episode_length == 20
    assert env.max_step_reward == 1.0  # the default bound: the env does not say
    ts = env.reset()
    assert ts.observation.shape == (9, 32, 32) and ts.physics is None and ts.scene is None and ts.success == 0.0
    raw = env.source._env
    expected = cv2.resize(raw.render(), (32, 32), interpolation=cv2.INTER_AREA)
    np.testing.assert_array_equal(ts.observation[-3:].transpose(1, 2, 0), expected)
    assert env.render(64).shape == (64, 64, 3)
    ts = env.step(np.array([1.0, -1.0], np.float32))
    np.testing.assert_allclose(raw.unwrapped.last_action, [0.2, -0.1])  # [-0.2, 0.2] x [-0.1, 0.3]
    assert ts.physics is None
    with pytest.raises(DrqPrefError, match="not MuJoCo-based.*clips come from the stored frames"):
        env.render_state(np.zeros(3), np.zeros(3), 32)


def test_toy_env_reports_success_when_the_dot_reaches_the_target():
    env = make_env("toy_envs:make_dot", seed=0, image_size=32, action_repeat=2)
    ts, dot = env.reset(), env.source._env.unwrapped
    low, high = np.array([-0.2, -0.1]), np.array([0.2, 0.3])
    seen = [ts.success]
    while not ts.last():
        push = np.clip(-dot.pos, low, high)  # towards the centre as fast as the bounds allow
        ts = env.step((2 * (push - low) / (high - low) - 1).astype(np.float32))
        seen.append(ts.success)
    assert seen[0] == 0.0 and seen[-1] == 1.0  # the episode's best so far, as for Meta-World


def test_factory_seed_rule_and_reward_bound():
    seeded = make_env("toy_envs:make_dot", seed=7, image_size=32)
    assert seeded.source._env.unwrapped.built_with_seed == 7  # a `seed` parameter gets the run's seed
    given = make_env("toy_envs:make_dot", seed=7, image_size=32, env_kwargs={"seed": 3, "max_episode_steps": 4})
    assert given.source._env.unwrapped.built_with_seed == 3 and given.episode_length == 2  # env_kwargs win
    bounded = make_env("toy_envs:make_dot_unseeded", seed=7, image_size=32, reward_bound=2.5, action_repeat=2)
    assert bounded.max_step_reward == 5.0
    np.testing.assert_array_equal(seeded.reset().observation, bounded.reset().observation)  # both reset(seed=7)


@pytest.mark.parametrize("factory", ["toy_envs:make_cartpole", "toy_envs:make_cartpole_unseeded"])
def test_dm_control_factory_is_the_suite_task(factory):
    custom = make_env(factory, seed=4, image_size=32, render_quality="fast", action_repeat=4)
    suite = make_env("cartpole_balance", seed=4, image_size=32, render_quality="fast", action_repeat=4)
    assert custom.rerenders and custom.exact_resume and custom.episode_length == suite.episode_length == 250
    assert custom.max_step_reward == suite.max_step_reward == 4.0
    a, b = custom.reset(), suite.reset()
    np.testing.assert_array_equal(a.observation, b.observation)
    for action in np.random.default_rng(0).uniform(-1, 1, (3, 1)).astype(np.float32):
        a, b = custom.step(action), suite.step(action)
        np.testing.assert_array_equal(a.observation, b.observation)
        assert a.reward == b.reward and np.array_equal(a.physics, b.physics)


def test_suites_take_a_reward_bound_and_ignore_env_kwargs():
    env = make_env("cartpole_balance", seed=1, image_size=32, render_quality="fast", env_kwargs={"anything": 1})
    assert env.max_step_reward == 2.0 and env.rerenders and env.exact_resume
    assert make_env("cartpole_balance", seed=1, image_size=32, reward_bound=3).max_step_reward == 6.0


def test_task_forms_and_action_dims():
    assert resolve_task(PENDULUM) == ("gym", "InvertedPendulum-v5")
    assert resolve_task("gym:InvertedPendulum") == ("gym", "InvertedPendulum")  # gymnasium takes the latest
    assert resolve_task("toy_envs:make_dot") == ("factory", "toy_envs:make_dot")
    assert action_dim(PENDULUM) == 1 and action_dim("toy_envs:make_cartpole") == 1
    assert action_dim("toy_envs:make_dot", {"max_episode_steps": 5}) == 2
    hits = action_dim.cache_info().hits
    assert action_dim("toy_envs:make_dot", OmegaConf.create({"max_episode_steps": 5})) == 2  # Hydra's mapping
    assert action_dim.cache_info().hits == hits + 1


@pytest.mark.parametrize("task, kwargs, message", [
    ("toy_envs:make_discrete", {}, "has a Discrete action space.*Box with finite bounds"),
    ("gym:CartPole-v1", {}, "'gym:CartPole-v1' has a Discrete action space"),
    ("toy_envs:make_no_render", {}, "render_mode=None.*render_mode='rgb_array'"),
    ("toy_envs:make_render_none", {}, r"render\(\) returned None"),
    ("toy_envs:make_unbounded", {}, "unbounded action space"),
    ("toy_envs:make_no_limit", {}, "no time limit: wrap its env in gymnasium.wrappers.TimeLimit"),
    ("toy_envs:make_cartpole_forever", {}, "no time limit.*finite time_limit"),
    ("toy_envs:make_boom", {}, "the factory raised ValueError: no such level: 7 \\(see the level list\\)"),
    ("toy_envs:make_dot", {"colour": 1}, "the factory raised TypeError: .*colour"),
    ("toy_envs:make_not_env", {}, "the factory returned a int, not a gymnasium.Env"),
    ("no_such_module_xyz:make", {}, "cannot import module 'no_such_module_xyz'.*PYTHONPATH"),
    ("toy_envs:make_dott", {}, "cannot import 'make_dott' from module 'toy_envs'.*did you mean make_dot"),
    ("my-envs:make", {}, "is not <module.path>:<callable>"),
    ("gym:InvertedPendulm-v5", {}, "unknown Gymnasium env in task 'gym:InvertedPendulm-v5'.*InvertedPendulum"),
    ("gym:InvertedPendulum-v9", {}, "unknown Gymnasium env.*v5"),
    (PENDULUM, {"no_such_arg": 1}, "gymnasium.make raised TypeError: .*no_such_arg"),
])
def test_each_refusal_is_one_line(task, kwargs, message):
    with pytest.raises(DrqPrefError, match=message) as caught:
        make_env(task, seed=1, image_size=32, env_kwargs=kwargs)
    assert "\n" not in str(caught.value)


def test_action_dim_refuses_as_make_env_does_and_bad_arguments_are_one_line():
    with pytest.raises(DrqPrefError, match="has a Discrete action space"):
        action_dim("toy_envs:make_discrete")
    with pytest.raises(DrqPrefError, match="reward_bound must be a positive number"):
        make_env("toy_envs:make_dot", seed=1, reward_bound=-1.0)
    with pytest.raises(DrqPrefError, match="env_kwargs must be a mapping"):
        make_env("toy_envs:make_dot", seed=1, env_kwargs=[1, 2])


def test_a_dm_control_domain_of_ones_own_without_a_camera_renders_and_rerenders():
    env = make_env("toy_envs:make_box_domain", seed=3, image_size=32, action_repeat=2, render_quality="fast")
    first = env.reset()
    assert first.observation.shape == (9, 32, 32) and first.observation.std() > 0
    assert env.rerenders and env.exact_resume and env.episode_length == 500  # 2 s of 2 ms steps, repeat 2
    step = env.step(np.ones(1, np.float32))
    again = make_env("toy_envs:make_box_domain", seed=3, image_size=32, action_repeat=2, render_quality="fast")
    again.reset()
    frame = again.render_state(step.physics, first.scene, 32)
    assert np.array_equal(frame.transpose(2, 0, 1), step.observation[-3:])
