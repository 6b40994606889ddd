"""drq-pref-train end to end: a real (tiny) run, resume, and every bad input ending in one line."""
import json

import pytest
from cli_helpers import one_line_error, rows, run

from tiny_runs import TINY_CLI as TINY


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory, train_cmd):
    run_dir = tmp_path_factory.mktemp("runs") / "cartpole"
    out = run(train_cmd, *TINY, "num_train_frames=2000", f"run_dir={run_dir}", "save_video=true", "use_tb=true")
    assert out.returncode == 0, out.stderr[-3000:]
    return run_dir, out


def test_train_writes_csvs_checkpoint_and_run_info(finished_run):
    run_dir, out = finished_run
    train = rows(run_dir / "train.csv")
    assert [int(r["frame"]) for r in train] == [1000, 2000]
    for key in ("frame", "step", "episode", "episode_return", "fps", "total_time"):
        assert train[-1][key] != ""
    assert float(train[-1]["critic_loss"]) > 0  # updates ran after the seed frames
    evals = rows(run_dir / "eval.csv")
    assert [int(r["frame"]) for r in evals] == [0, 1000, 2000]
    assert all(0 <= float(r["episode_return"]) <= 1000 for r in evals)
    meta = json.loads((run_dir / "checkpoint" / "meta.json").read_text())
    assert meta["frame"] == 2000 and meta["task_name"] == "cartpole_balance"
    info = json.loads((run_dir / "run_info.json").read_text())
    # num_filters=8: four 3×3 convolutions of 8 channels on a stack of three RGB frames
    assert info["config"]["batch_size"] == 16 and info["parameters"]["encoder"] == (9 * 9 * 8 + 8) + 3 * (8 * 9 * 8 + 8)
    assert info["versions"]["mujoco"] == "3.3.0" and info["device"] == "cpu"
    # what it ran on: the precision as resolved, the CPU's flags, no GPU, and the renderer that drew the frames
    assert info["precision"] == "fp32" and "sse2" in info["cpu_flags"] and info["gpu"] is None
    assert info["tf32_matmul"] is True and info["tf32_cudnn"] is True  # torch 1.11's defaults, as the paper ran
    assert info["gl"]["renderer"] and info["gl"]["vendor"]
    assert list((run_dir / "videos").glob("eval_*.mp4")) and list((run_dir / "tb").iterdir())
    assert "final eval at frame 2000" in out.stdout
    timing = rows(run_dir / "timing.csv")[-1]
    phases = {k: float(v) for k, v in timing.items() if k.endswith("_s") and not k.endswith("_device_s")}
    assert float(timing["update_device_s"]) == phases["update_s"]  # on a CPU nothing is queued
    assert phases["env_s"] > 0 and phases["update_s"] > 0 and phases["eval_s"] > 0 and phases["relabel_s"] == 0
    # the phases account for the run's wall time (what is left is CSV writing and bookkeeping)
    assert 0.95 * float(timing["total_time"]) <= sum(phases.values()) <= 1.001 * float(timing["total_time"])


def test_resume_continues_from_the_checkpoint(finished_run, train_cmd):
    run_dir, _ = finished_run
    before = rows(run_dir / "train.csv")
    out = run(train_cmd, *TINY, "num_train_frames=3000", f"run_dir={run_dir}", "resume=true")
    assert out.returncode == 0, out.stderr[-3000:]
    after = rows(run_dir / "train.csv")
    assert [int(r["frame"]) for r in after] == [1000, 2000, 3000]
    assert after[:2] == before  # history kept as it was
    assert int(after[-1]["episode"]) == 3 and int(after[-1]["step"]) == 750
    assert float(after[-1]["total_time"]) > float(before[-1]["total_time"])
    assert json.loads((run_dir / "checkpoint" / "meta.json").read_text())["frame"] == 3000
    assert json.loads((run_dir / "run_info.json").read_text())["resumes"] == 1


def test_hydra_run_dir_places_a_single_run(tmp_path, train_cmd):
    """As in DrQ-v2, `hydra.run.dir=D` puts a run in D; an explicit run_dir still wins."""
    short = [*TINY, "num_train_frames=1000", "num_eval_episodes=0"]
    out = run(train_cmd, *short, f"hydra.run.dir={tmp_path / 'here'}", cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    assert (tmp_path / "here" / "checkpoint" / "meta.json").exists() and not (tmp_path / "runs").exists()
    out = run(train_cmd, *short, f"hydra.run.dir={tmp_path / 'ignored'}", f"run_dir={tmp_path / 'given'}", cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    assert (tmp_path / "given" / "train.csv").exists() and not (tmp_path / "ignored" / "train.csv").exists()


def test_metaworld_run_logs_success(tmp_path, train_cmd):
    out = run(train_cmd, "task=window_open", "action_repeat=4", "num_train_frames=500", "num_seed_frames=500",
              "eval_every_frames=500",
              "num_eval_episodes=1", "render_quality=fast", "replay_buffer_size=2000", "progress_bar=false",
              "feature_dim=16", "hidden_dim=32", "num_threads=1", f"run_dir={tmp_path / 'mw'}")
    assert out.returncode == 0, out.stderr[-3000:]
    train, evals = rows(tmp_path / "mw" / "train.csv"), rows(tmp_path / "mw" / "eval.csv")
    assert int(train[0]["episode_length"]) == 125 and train[0]["success"] in ("0.0", "1.0")
    assert evals[0]["success"] in ("0.0", "1.0")


def test_any_suite_task_by_name_reaches_the_config(tmp_path, train_cmd):
    # hopper_hop has no task file: it goes through task=dmc, resolves, and then fails on the bad frame count
    one_line_error(run(train_cmd, "task=hopper_hop", "num_train_frames=-5", f"run_dir={tmp_path / 'r'}"),
                   r"num_train_frames must be a positive integer, got -5")


def test_resume_without_checkpoint(tmp_path, train_cmd):
    one_line_error(run(train_cmd, *TINY, f"run_dir={tmp_path / 'empty'}", "resume=true"),
                   r"no checkpoint to resume from")
    assert not (tmp_path / "empty").exists()


def test_corrupted_checkpoint_and_existing_run_are_left_alone(finished_run, train_cmd, tmp_path):
    import shutil

    run_dir = tmp_path / "copy"
    shutil.copytree(finished_run[0], run_dir)
    snapshot = {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}
    out = run(train_cmd, *TINY, "num_train_frames=3000", f"run_dir={run_dir}")  # no resume=true
    one_line_error(out, r"already holds a run: pass resume=true")
    one_line_error(run(train_cmd, *[a for a in TINY if not a.startswith("task=")], "task=cartpole_swingup",
                       f"run_dir={run_dir}", "resume=true"), r"checkpoint has task_name='cartpole_balance'")
    one_line_error(run(train_cmd, *TINY, "method=pebble", f"run_dir={run_dir}", "resume=true"),
                   r"checkpoint is of method 'drqv2', not 'pebble'")
    (run_dir / "checkpoint" / "state.pt").write_bytes(b"not a checkpoint")
    snapshot[run_dir / "checkpoint" / "state.pt"] = b"not a checkpoint"
    one_line_error(run(train_cmd, *TINY, "num_train_frames=3000", f"run_dir={run_dir}", "resume=true"),
                   r"checkpoint .* is unreadable")
    assert {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()} == snapshot


def test_a_second_trainer_on_a_live_run_is_refused(tmp_path, train_cmd):
    """`resume=true` while the run's own trainer is still going: one line naming the holder, exit 2; the live run
    finishes with every row of its own."""
    import subprocess
    import time

    run_dir = tmp_path / "run"
    live = subprocess.Popen([*train_cmd, *TINY, "num_train_frames=3000", f"run_dir={run_dir}"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 300
    while not (run_dir / "checkpoint" / "meta.json").exists():  # the first checkpoint: a resume would start
        assert live.poll() is None and time.time() < deadline, live.communicate()[1][-2000:]
        time.sleep(0.2)
    second = run(train_cmd, *TINY, "num_train_frames=3000", f"run_dir={run_dir}", "resume=true")
    one_line_error(second, rf"{run_dir} is in use by pid {live.pid} \(.*drq-pref-train .*\): one trainer per run "
                           r"directory")
    _, err = live.communicate(timeout=600)
    assert live.returncode == 0, err[-2000:]
    assert [int(r["frame"]) for r in rows(run_dir / "eval.csv")] == [0, 1000, 2000, 3000]
    assert json.loads((run_dir / "run_info.json").read_text())["resumes"] == 0


def test_help_is_a_usage_of_its_own_whose_tasks_and_methods_compose(train_cmd):
    """`drq-pref-train --help` says what it does and how (no Hydra dump), and every task and method it names
    composes; the base files that need a task_name are not offered as tasks."""
    import re

    from drq_pref.run.compose import compose

    out = run(train_cmd, "--help")
    assert out.returncode == 0 and out.stdout.startswith("usage: drq-pref-train"), out.stderr
    assert "powered by Hydra" not in out.stdout and "--help-settings" in out.stdout and "resume=true" in out.stdout
    tasks = re.search(r"settings of its own: ([a-z_, ]+);", out.stdout).group(1).split(", ")
    methods = re.search(r"method=NAME +([a-z0-9, ]+) \(default", out.stdout).group(1).split(", ")
    assert "walker_walk" in tasks and not {"dmc", "metaworld", "custom"} & set(tasks)
    assert set(methods) == {"drqv2", "pebble", "surf", "qpa", "policer"}
    for task in tasks:
        assert compose([f"task={task}"], check=False).task_name == task
