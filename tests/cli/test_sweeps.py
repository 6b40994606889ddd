"""A real local sweep of two tiny runs through submitit (`hydra/launcher=local`): each run in its own directory
of the sweep; one job is pre-empted (SIGUSR2, what submitit has SLURM send) and requeued, and resumes."""
import json
import os
import signal
import subprocess
import time
from pathlib import Path

from cli_helpers import rows
import forked_cli

TINY = ["preset=quick", "save_video=false", "num_train_frames=2000", "num_seed_frames=500", "eval_every_frames=1000",
        "replay_buffer_size=4000", "checkpoint_every_frames=100000"]  # the first-run preset, shorter


def children(pid):
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def holds_open(pid, run_dir):
    """Whether process `pid` has the run's train.csv open (the trainer keeps its logs open)."""
    try:
        return any(os.readlink(fd) == str(run_dir / "train.csv") for fd in Path(f"/proc/{pid}/fd").iterdir())
    except OSError:
        return False


def test_local_sweep_runs_each_job_in_its_directory_and_a_preempted_job_resumes(tmp_path, train_cmd):
    sweep = tmp_path / "sweep"
    proc = subprocess.Popen([*train_cmd, "-m", "hydra/launcher=local", "seed=1,2", *TINY, f"hydra.sweep.dir={sweep}"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    runs = [sweep / "cartpole_balance" / "drqv2" / f"seed_{seed}" for seed in (1, 2)]
    deadline = time.time() + 300
    # once a run has logged an episode, its trainer is listening for the signal: pre-empt that job
    while not any((r / "train.csv").exists() and rows(r / "train.csv") for r in runs):
        assert proc.poll() is None and time.time() < deadline, proc.communicate()[1][-3000:]
        time.sleep(0.2)
    started = next(r for r in runs if (r / "train.csv").exists() and rows(r / "train.csv"))
    # a local job's id is the process id of its controller, whose child runs the trainer
    job, task = next((j, t) for j in (sweep / ".submitit").iterdir() if j.name.isdigit()
                     for t in children(int(j.name)) if holds_open(t, started))
    os.kill(task, signal.SIGUSR2)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-3000:]
    for run in runs:
        assert [int(r["frame"]) for r in rows(run / "eval.csv")] == [0, 1000, 2000], run
        assert json.loads((run / "checkpoint" / "meta.json").read_text())["frame"] == 2000
    infos = {run.name: json.loads((run / "run_info.json").read_text()) for run in runs}
    resumes = {name: info["resumes"] for name, info in infos.items()}
    assert resumes[started.name] == 1 and sum(resumes.values()) == 1, resumes
    # the local launcher hands each job the GPU (none here, so the jobs train on the CPU as they must)
    assert all(info["cuda_visible_devices"] == "0" for info in infos.values()), infos
    log = (job / f"{job.name}_0_log.err").read_text()
    assert "Caught signal SIGUSR2" in log and "preempted" in log

    # the same sweep started again finds its runs finished and leaves them as they are
    before = {p: p.read_bytes() for run in runs for p in run.rglob("*") if p.is_file()}
    again = forked_cli.run([*train_cmd, "-m", "seed=1,2", *TINY, f"hydra.sweep.dir={sweep}"], capture_output=True,
                           text=True, timeout=300)
    assert again.returncode == 0 and again.stderr.count("has already finished") == 2, again.stderr[-2000:]
    assert {p: p.read_bytes() for run in runs for p in run.rglob("*") if p.is_file()} == before


def test_a_failing_run_does_not_end_the_sweep(tmp_path, train_cmd):
    sweep = tmp_path / "sweep"
    out = forked_cli.run([*train_cmd, "-m", "discount=1.5,0.99", *TINY, "num_train_frames=500", "num_eval_episodes=0",
                          "hydra.sweep.subdir=${hydra.job.num}", f"hydra.sweep.dir={sweep}"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode != 0 and "drq-pref-train: error: discount must be a number in (0, 1], got 1.5" in out.stderr
    assert json.loads((sweep / "1" / "checkpoint" / "meta.json").read_text())["frame"] >= 500  # the next one ran
