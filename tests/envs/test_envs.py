"""Pixel environments on both suites, rendered for real through EGL."""
import os
import subprocess
import sys

import numpy as np
import pytest

from drq_pref import DrqPrefError, make_env
from drq_pref.envs import resolve_task, task_names


@pytest.mark.parametrize("task, action_dim", [("walker_walk", 6), ("window_open", 4)])
def test_time_step_shapes_and_dtypes(task, action_dim):
    env = make_env(task, seed=1, frame_stack=3, image_size=84, render_quality="fast")
    ts = env.reset()
    assert ts.first() and ts.observation.shape == (9, 84, 84) and ts.observation.dtype == np.uint8
    assert ts.action.shape == (action_dim,) and not ts.action.any()
    assert env.action_spec().minimum == -1.0 and env.action_spec().maximum == 1.0
    ts = env.step(np.ones(action_dim, np.float32) * 0.5)
    assert ts.mid() and isinstance(ts.reward, float) and ts.discount == 1.0
    assert ts.observation.shape == (9, 84, 84) and ts.observation.std() > 0  # a real picture, not a blank
    assert (ts.success is not None) == (task == "window_open")
    env.close()


def test_dmc_reward_summed_over_repeat_and_seeded_like_the_suite():
    from dm_control import suite

    env = make_env("cheetah_run", seed=3, action_repeat=3, render_quality="fast")
    raw = suite.load("cheetah", "run", task_kwargs={"random": 3})
    env.reset()
    raw.reset()
    rng = np.random.default_rng(0)
    for _ in range(5):
        action = rng.uniform(-1, 1, 6).astype(np.float32)
        ts = env.step(action)
        expected = sum(raw.step(action).reward for _ in range(3))
        assert ts.reward == pytest.approx(expected, abs=1e-6)
    np.testing.assert_allclose(env.source._env.physics.data.qpos, raw.physics.data.qpos)


def test_dmc_episode_ends_after_1000_frames_with_repeat():
    env = make_env("cartpole_balance", seed=1, action_repeat=8, render_quality="fast")
    ts, steps = env.reset(), 0
    while not ts.last():
        ts = env.step(np.zeros(1, np.float32))
        steps += 1
    assert steps == 125


def test_metaworld_reward_success_and_episode_length():
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE as envs

    env = make_env("window-open-v3", seed=5, action_repeat=2, render_quality="fast")
    raw = envs["window-open-v3-goal-observable"](seed=5)
    raw._freeze_rand_vec, raw.seeded_rand_vec = False, True
    env.reset()
    raw.reset()
    rng = np.random.default_rng(1)
    steps, best = 0, 0.0
    while True:
        action = rng.uniform(-1, 1, 4).astype(np.float32)
        ts = env.step(action)
        rewards = []
        for _ in range(2):
            _, r, _, _, info = raw.step(action)
            rewards.append(r)
            best = max(best, info["success"])
        steps += 1
        assert ts.reward == pytest.approx(sum(rewards), abs=1e-5)
        assert ts.success == best
        if ts.last():
            break
    assert steps == 250  # 500 simulator steps


def test_frame_stack_repeats_first_frame_at_reset_and_shifts():
    env = make_env("walker_walk", seed=2, frame_stack=3, render_quality="fast")
    first = env.reset().observation
    np.testing.assert_array_equal(first[0:3], first[3:6])
    np.testing.assert_array_equal(first[3:6], first[6:9])
    second = env.step(np.ones(6, np.float32)).observation
    np.testing.assert_array_equal(second[0:6], first[3:9])
    assert not np.array_equal(second[6:9], first[6:9])


@pytest.mark.parametrize("task", ["walker_walk", "window_open"])
def test_same_seed_same_episode_other_seed_differs(task):
    np.random.seed(0)
    a = make_env(task, seed=4, render_quality="fast").reset().observation
    np.random.seed(1)  # numpy's global generator must not matter
    b = make_env(task, seed=4, render_quality="fast").reset().observation
    c = make_env(task, seed=5, render_quality="fast").reset().observation
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("task", ["walker_walk", "window_open"])
def test_replayed_episode_continues_bit_for_bit(task):
    """An exact resume rebuilds an unfinished episode from its start RNG and actions, in a fresh env that has
    not run the episodes before it (Meta-World keeps task state outside the physics)."""
    rng = np.random.default_rng(0)
    used, fresh = (make_env(task, seed=3, render_quality="fast", action_repeat=4) for _ in range(2))
    shape = used.action_spec().shape
    time_step = used.reset()
    while not time_step.last():
        time_step = used.step(rng.uniform(-1, 1, shape).astype(np.float32))
    start_rng = used.get_rng_state()
    used.reset()
    actions = rng.uniform(-1, 1, (20, *shape)).astype(np.float32)
    for action in actions:
        time_step = used.step(action)
    fresh_rng = fresh.get_rng_state()
    replayed = fresh.replay_episode(start_rng, actions, time_step.observation)
    assert replayed.mid() and replayed.reward == time_step.reward and replayed.success == time_step.success
    assert np.array_equal(replayed.observation, time_step.observation)
    assert repr(fresh.get_rng_state()) == repr(fresh_rng)  # its RNG is left where it stood
    for action in rng.uniform(-1, 1, (10, *shape)).astype(np.float32):
        a, b = used.step(action), fresh.step(action)
        assert np.array_equal(a.observation, b.observation) and a.reward == b.reward


@pytest.mark.parametrize("task", ["walker_walk", "reacher_easy", "window_open"])
def test_a_stored_step_renders_again_in_another_env(task):
    """Clips for people are re-rendered from a step's physics and its episode's scene (reacher moves its target,
    Meta-World its window), in an env with another seed: at the agent's size that is the agent's frame."""
    env, other = make_env(task, seed=1, render_quality="fast"), make_env(task, seed=2, render_quality="fast")
    first = time_step = env.reset()
    rng = np.random.default_rng(0)
    for _ in range(15):
        time_step = env.step(rng.uniform(-1, 1, env.action_spec().shape).astype(np.float32))
    assert first.scene is not None and time_step.scene is None
    frame = other.render_state(time_step.physics, first.scene, 84)
    seen = time_step.observation[-3:].transpose(1, 2, 0)
    if task == "window_open":  # corner view (upright for people) above the top-down view
        assert frame.shape == (168, 84, 3)
        frame = np.flipud(frame[:84])
    assert np.array_equal(frame, seen)


def test_paper_and_fast_quality_render_the_same_scene_differently():
    paper = make_env("walker_walk", seed=1, render_quality="paper").reset().observation.astype(float)
    fast = make_env("walker_walk", seed=1, render_quality="fast").reset().observation.astype(float)
    diff = np.abs(paper - fast).mean()
    assert 0 < diff < 40  # same scene, without shadows, reflections and antialiasing


@pytest.mark.parametrize("quality", ["paper", "fast"])
def test_cached_camera_renders_what_physics_render_does_across_resets(quality):
    from drq_pref.envs.dmc import DMCSource
    from drq_pref.envs.rendering import FAST_OFF_FLAGS

    source = DMCSource("cheetah", "run", seed=3, image_size=84, render_quality=quality)
    flags = {f: False for f in FAST_OFF_FLAGS} if quality == "fast" else None
    for _ in range(2):  # the second episode checks the camera survives env.reset()
        source.reset()
        for _ in range(3):
            source.step(np.full(source.action_dim, 0.5))
            direct = source._env.physics.render(84, 84, camera_id=0, render_flag_overrides=flags)
            np.testing.assert_array_equal(source.render(), direct)
    assert source.render(128).shape == (128, 128, 3)


def test_task_naming():
    assert resolve_task("walker_walk") == ("dmc", "walker_walk")
    assert resolve_task("ball_in_cup_catch") == ("dmc", "ball_in_cup_catch")
    for name in ("window_open", "window-open", "window-open-v3"):
        assert resolve_task(name) == ("metaworld", "window-open-v3")
    names = task_names()
    assert "quadruped_walk" in names and "drawer_open" in names and len(names) > 90


def test_quadruped_uses_camera_2():
    assert make_env("quadruped_walk", seed=1, render_quality="fast").source.camera_id == 2


def test_unknown_task_lists_valid_names():
    with pytest.raises(DrqPrefError, match="unknown task 'walker_wlak'.*did you mean walker_walk.*cheetah_run"):
        make_env("walker_wlak", seed=1)


@pytest.mark.parametrize("kwargs, message", [
    ({"action_repeat": 0}, "action_repeat must be a positive integer"),
    ({"frame_stack": -1}, "frame_stack must be a positive integer"),
    ({"image_size": 0}, "image_size must be a positive integer"),
    ({"render_quality": "ultra"}, "unknown render_quality 'ultra'"),
])
def test_bad_env_arguments(kwargs, message):
    with pytest.raises(DrqPrefError, match=message):
        make_env("walker_walk", seed=1, **kwargs)


def _run_python(code: str, **env) -> subprocess.CompletedProcess:
    full_env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    full_env.update(env)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=full_env, timeout=120)


def test_mujoco_gl_defaults_to_egl():
    out = _run_python("import drq_pref, os; print(os.environ['MUJOCO_GL'])")
    assert out.returncode == 0 and out.stdout.strip() == "egl"


def test_egl_devices_are_listed_in_egl_order_with_the_cuda_device_each_is():
    """EGL's device list, read for real (Mesa's software device here: no CUDA device); the one that is CUDA
    device 0 is where frames render when a driver says so, else the first that initialises."""
    from drq_pref.envs.rendering import egl_devices, egl_index_of_cuda_device, is_software_renderer

    devices = egl_devices()
    assert devices and devices[0]["egl_index"] == 0 and all(d["cuda_device"] is None for d in devices)
    assert egl_index_of_cuda_device(0, devices) is None
    nvidia = [{"egl_index": 0, "cuda_device": 1}, {"egl_index": 1, "cuda_device": 0}, {"egl_index": 2,
              "cuda_device": None}]  # what a two-GPU node whose EGL order is not CUDA's reports
    assert egl_index_of_cuda_device(0, nvidia) == 1 and egl_index_of_cuda_device(1, nvidia) == 0
    assert is_software_renderer("llvmpipe (LLVM 15.0.6, 256 bits)") and not is_software_renderer("NVIDIA H100/PCIe")


def test_a_gpu_run_that_renders_in_software_stops_in_one_line():
    """Training on CUDA while Mesa draws the frames (a container without the NVIDIA EGL library) is refused at
    start unless allow_software_rendering=true; on the CPU software rendering is what there is."""
    import torch

    from drq_pref.envs.rendering import check_renderer_fits, gl_strings

    make_env("cartpole_balance", seed=1, render_quality="fast")
    assert "llvmpipe" in gl_strings()["renderer"]
    with pytest.raises(DrqPrefError, match="rendering in software .*allow_software_rendering=true"):
        check_renderer_fits(torch.device("cuda"), allow_software=False)
    check_renderer_fits(torch.device("cuda"), allow_software=True)
    check_renderer_fits(torch.device("cpu"), allow_software=False)


@pytest.mark.parametrize("env, message", [
    ({"MUJOCO_GL": "egl", "MUJOCO_EGL_DEVICE_ID": "7"}, "could not start egl rendering.*MUJOCO_EGL_DEVICE_ID"),
    ({"MUJOCO_GL": "egl", "MUJOCO_EGL_DEVICE_ID": "gpu0"}, "MUJOCO_EGL_DEVICE_ID must be a GPU index"),
    ({"MUJOCO_GL": "nope"}, "MUJOCO_GL='nope' is not a renderer"),
])
def test_rendering_that_cannot_start_is_one_line(env, message):
    import re

    code = ("import sys, drq_pref\n"
            "try:\n    drq_pref.make_env('walker_walk', 1)\n"
            "except drq_pref.DrqPrefError as e:\n    print(e); sys.exit(2)\n")
    out = _run_python(code, **env)
    assert out.returncode == 2
    assert re.search(message, out.stdout) and len(out.stdout.strip().splitlines()) == 1


def test_fast_quality_thins_what_is_drawn_and_leaves_the_simulation_alone():
    """`fast` draws Meta-World's 68k-face Sawyer arm with about a tenth of its faces and coarser primitives;
    the simulation (which reads vertices, never faces, here) steps exactly as with `paper`."""
    paper, fast = (make_env("window_open", seed=1, render_quality=q) for q in ("paper", "fast"))
    full, thin = paper.source._env.model, fast.source._env.model
    assert thin.vis.quality.numslices < full.vis.quality.numslices
    assert thin.mesh_facenum.sum() < 0.2 * full.mesh_facenum.sum()
    np.testing.assert_array_equal(thin.mesh_vert, full.mesh_vert)
    for i in np.flatnonzero(thin.mesh_facenum < full.mesh_facenum):
        first, count = thin.mesh_faceadr[i], thin.mesh_facenum[i]
        faces = thin.mesh_face[first:first + count]
        assert faces.max() < thin.mesh_vertnum[i] and len(np.unique(np.sort(faces, 1), axis=0)) == count
        assert (faces[:, 0] != faces[:, 1]).all() and (faces[:, 1] != faces[:, 2]).all()
    rng = np.random.default_rng(0)
    a, b = paper.reset().observation.astype(float), fast.reset().observation.astype(float)
    for _ in range(20):
        action = rng.uniform(-1, 1, fast.source.action_dim).astype(np.float32)
        a, b = paper.step(action).observation.astype(float), fast.step(action).observation.astype(float)
    np.testing.assert_array_equal(paper.source.physics_state(), fast.source.physics_state())
    assert 0 < np.abs(a - b).mean() < 40  # the same scene, drawn more cheaply
    paper.close(), fast.close()


def test_an_egl_loader_failure_of_any_kind_is_one_line(monkeypatch):
    """A libEGL that loads but lacks a function (eglGetProcAddress: AttributeError, as a foreign or stub
    library), or one that will not load (OSError), stops in one line naming what failed, not a traceback."""
    from drq_pref.envs import rendering

    for error in (AttributeError("function 'eglGetProcAddress' not found"), OSError("libEGL.so.1: bad ELF")):
        def broken():
            raise error

        monkeypatch.setattr(rendering, "_checked", False)
        monkeypatch.setattr(rendering, "egl_devices", broken)
        monkeypatch.setenv("MUJOCO_GL", "egl")
        monkeypatch.delenv("MUJOCO_EGL_DEVICE_ID", raising=False)
        with pytest.raises(DrqPrefError, match=f"could not start egl rendering \\({type(error).__name__}: "):
            rendering.check_gl()
