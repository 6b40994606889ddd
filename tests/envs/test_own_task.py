"""Your own task end to end: a Gymnasium MuJoCo env trained with PEBBLE, stopped and resumed exactly; a toy
non-MuJoCo env reached through `module:factory`, whose resume begins a new episode; people's clips for both; the
Python API on the same runs."""
import json
import os
import subprocess
import time
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import forked_cli
import pytest
from _run_logs import clockless_logs
from cli_helpers import one_line_error, rows
from label_helpers import open_pair, post_label, wait_for
from tiny_runs import StopAt

import drq_pref
from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.preemption import RunStopped
from drq_pref.run import checkpoint
from drq_pref.run.trainer import Trainer

TESTS = Path(__file__).resolve().parents[1]  # its helpers (toy_envs.py) lie in tests/
# InvertedPendulum with a 100-step limit (50 agent steps); a random policy lets the pole fall within a few steps,
# so episodes end early (terminated: discount 0) and sessions may wait for an episode that holds a segment
PENDULUM = dict(action_repeat=2, num_train_frames=1200, num_seed_frames=400, batch_size=16, feature_dim=16,
                hidden_dim=32, eval_every_frames=600, num_eval_episodes=1, checkpoint_every_frames=400,
                render_quality="fast", replay_buffer_size=5000, progress_bar=False, num_threads=1,
                num_expl_steps=100, precision="fp32", image_size=32, num_filters=8, env_kwargs={"max_episode_steps": 100},
                feedback={"every_frames": 400, "segment": 5, "max_feedback": 8, "queries_per_session": 3},
                reward={"epochs": 1, "ensemble_size": 2, "hidden_dim": 16, "num_filters": 8}, sampler={"pool_scale": 2})


def pendulum(run_dir, **extra):
    return drq_pref.compose("gym:InvertedPendulum-v5", "pebble", **{**PENDULUM, "deterministic": True,
                                                                    "run_dir": str(run_dir), **extra})


def test_a_gymnasium_mujoco_env_trains_with_pebble_and_resumes_exactly(tmp_path):
    unbroken = Trainer(pendulum(tmp_path / "unbroken"))
    unbroken.train()
    expected = clockless_logs(tmp_path / "unbroken")
    episodes = [int(r["episode_length"]) for r in expected["train.csv"]]
    assert min(episodes) < 50 and len(episodes) > 20  # the pole falls: episodes end before the time limit
    assert len(expected["feedback.csv"]) >= 2

    run_dir = tmp_path / "stopped"
    # in the seed frames, mid-episode after the first session, and after the evaluation at 600
    for i, frame in enumerate([250, 530, 604]):
        trainer = StopAt(pendulum(run_dir, resume=i > 0))
        trainer.stop_frame = frame
        with pytest.raises(RunStopped):
            trainer.train()
    Trainer(pendulum(run_dir, resume=True)).train()
    got = clockless_logs(run_dir)
    for name, logs in expected.items():
        assert got[name] == logs, name

    # the run read back from Python: its policy acts, its reward ensemble predicts (its env_kwargs go to the env's
    # constructor, so, as for a task that imports code, the caller names the task: docs/sharing.md)
    with pytest.raises(DrqPrefError, match=r"gives task 'gym:InvertedPendulum-v5' the env_kwargs"):
        drq_pref.load(run_dir)
    loaded = drq_pref.load(run_dir, task="gym:InvertedPendulum-v5")
    time_step = loaded.env().reset()
    action = loaded.act(time_step.observation)
    assert action.shape == (1,) and -1 <= action[0] <= 1
    reward = loaded.predict_reward(time_step.observation[None], action[None])
    assert reward.shape == (1,) and -1 <= reward[0] <= 1


TOY = ["task=toy_envs:make_dot", "action_repeat=1", "num_train_frames=400", "num_seed_frames=100",
       "batch_size=16", "feature_dim=16", "hidden_dim=32", "eval_every_frames=100000", "num_eval_episodes=1",
       "checkpoint_every_frames=100", "render_quality=fast", "replay_buffer_size=2000", "num_threads=1",
       "num_expl_steps=50", "precision=fp32", "image_size=32", "num_filters=8", "reward.num_filters=8", "method=pebble", "feedback.every_frames=150",
       "feedback.segment=5", "feedback.max_feedback=6", "feedback.queries_per_session=3", "reward.epochs=1",
       "reward.ensemble_size=2", "reward.hidden_dim=16", "sampler.pool_scale=2", "env_kwargs.max_episode_steps=30"]


def on_path():
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}


def test_a_factory_env_without_simulator_state_trains_and_a_resume_begins_a_new_episode(tmp_path, train_cmd):
    run_dir = tmp_path / "toy"
    proc = subprocess.Popen([*train_cmd, *TOY, f"run_dir={run_dir}", "progress_bar=true"], env=on_path(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # stopped mid-episode (30-step episodes, a checkpoint every 100 frames)
    wait_for(lambda: (run_dir / "train.csv").exists() and len(rows(run_dir / "train.csv")) >= 7, proc)
    proc.send_signal(15)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode != 0 and "no simulator states: clips from the stored frames" in err.splitlines()[0], err
    stopped_at = checkpoint.read_meta(run_dir / "checkpoint")["frame"]
    out = forked_cli.run([*train_cmd, *TOY, f"run_dir={run_dir}", "resume=true", "progress_bar=false"],
                         env=on_path(), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    if stopped_at % 30:  # mid-episode (30-step episodes, one frame a step)
        assert "is not carried on: this environment cannot be put back" in out.stderr
    sessions = rows(run_dir / "feedback.csv")
    assert [int(r["labels_total"]) for r in sessions] == [3, 6]
    assert rows(run_dir / "eval.csv")[-1]["success"] in ("0.0", "1.0")


def served_clip(url, pair, side):
    with urllib.request.urlopen(url.rstrip("/") + pair[f"clip_{side}"], timeout=10) as res:
        return cv2.imdecode(np.frombuffer(res.read(), np.uint8), cv2.IMREAD_COLOR)


@pytest.mark.parametrize("task", ["gym:InvertedPendulum-v5", "toy_envs:make_dot"])
def test_people_label_clips_of_your_own_task(tmp_path, train_cmd, task):
    """The page's clips: re-rendered at clip_size from simulator states (MuJoCo), or the stored frames enlarged."""
    run_dir = tmp_path / "run"
    args = [f"task={task}", "method=pebble", "action_repeat=2", "num_train_frames=300", "num_seed_frames=200",
            "batch_size=16", "feature_dim=16", "hidden_dim=32", "num_eval_episodes=0", "render_quality=fast",
            "replay_buffer_size=2000", "num_threads=1", "num_expl_steps=50", "precision=fp32", "image_size=32",
            "feedback.every_frames=1000", "feedback.segment=3", "feedback.max_feedback=2",
            "feedback.queries_per_session=2", "reward.epochs=1", "reward.ensemble_size=2", "reward.hidden_dim=16",
            "sampler.pool_scale=2", "env_kwargs.max_episode_steps=40", "teacher.name=human", "teacher.human.port=0",
            "teacher.human.clip_size=64", "teacher.human.poll_seconds=0.2", "teacher.human.render_quality=fast",
            "progress_bar=false", f"run_dir={run_dir}"]
    proc = subprocess.Popen([*train_cmd, *args], env=on_path(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    try:
        wait_for(lambda: (run_dir / "labels" / "service.json").exists(), proc)
        url = json.loads((run_dir / "labels" / "service.json").read_text())["url"]
        for _ in range(2):
            pair = None
            while pair is None:
                pair = open_pair(url)
                if pair is None:
                    assert proc.poll() is None, proc.stderr.read()[-3000:]
                    time.sleep(0.2)
            for side in (1, 2):
                clip = served_clip(url, pair, side)
                assert clip.shape == (64, 64 * 3, 3) and clip.std() > 3, clip.shape
            assert post_label(url, pair["id"], "left") == 200
        proc.wait(timeout=240)
        assert proc.returncode == 0, proc.stderr.read()[-3000:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


# every refusal's wording is tested on make_env in test_custom_envs; these take the command line's whole path
@pytest.mark.parametrize("task, extra, pattern", [
    ("gym:CartPole-v1", [], r"has a Discrete action space"),
    ("toy_envs:make_dot", ["env_kwargs.colour=1"], r"the factory raised TypeError: .*colour"),
    ("no_such_module_xyz:make", [], r"cannot import module 'no_such_module_xyz'.*PYTHONPATH"),
])
def test_drq_pref_train_refuses_what_it_cannot_train_in_one_line(tmp_path, train_cmd, task, extra, pattern):
    out = forked_cli.run([*train_cmd, f"task={task}", *extra, f"run_dir={tmp_path / 'run'}"], env=on_path(),
                         capture_output=True, text=True, timeout=120)
    one_line_error(out, pattern)
    assert not (tmp_path / "run").exists()  # refused before anything is written
