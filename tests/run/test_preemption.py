"""A stop signal (SIGTERM before pre-emption, SIGUSR1 from `sbatch --signal`, SIGUSR2 from submitit) ends a run
with a checkpoint, and resuming it finishes the run with no row lost or repeated."""
import json
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest
from cli_helpers import one_line_error, rows, run
from tiny_runs import StopAt, config
from tiny_runs import TINY_CLI as TINY

from drq_pref.foundations.preemption import RunStopped


def stop_during_training(train_cmd, run_dir, sig, frames=40_000):
    proc = subprocess.Popen([*train_cmd, *TINY, f"num_train_frames={frames}", f"run_dir={run_dir}",
                             "checkpoint_every_frames=100000"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.time() + 300
    while not ((run_dir / "train.csv").exists() and len(rows(run_dir / "train.csv")) >= 1):
        assert proc.poll() is None and time.time() < deadline, proc.communicate()[1][-2000:]
        time.sleep(0.2)
    proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=300)
    return proc.returncode, stderr


def stopped(train_cmd, run_dir, sig):
    status, stderr = stop_during_training(train_cmd, run_dir, sig)
    assert status == 143, stderr[-2000:]
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr[-2000:]
    match = re.fullmatch(rf"drq-pref-train: stopped by {sig.name} at frame (\d+); checkpoint written, continue "
                         r"with the same command and resume=true", lines[0])
    assert match, lines[0]
    stopped_at = int(match.group(1))
    assert 1000 <= stopped_at < 40_000 and stopped_at % 4 == 0  # mid-run, at a step boundary
    assert json.loads((run_dir / "checkpoint" / "meta.json").read_text())["frame"] == stopped_at
    assert int(rows(run_dir / "timing.csv")[-1]["frame"]) == stopped_at
    return stopped_at


def caught(pid, sig):
    """Whether process `pid` has a handler installed for `sig`."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    mask = int(next(line.split()[1] for line in status.splitlines() if line.startswith("SigCgt:")), 16)
    return bool(mask >> (sig - 1) & 1)


def test_sigterm_while_starting_is_one_line_and_no_crash(tmp_path, train_cmd):
    proc = subprocess.Popen([*train_cmd, *TINY, "num_train_frames=4000", f"run_dir={tmp_path / 'run'}"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # as soon as the entry point catches SIGTERM (its bit in /proc's SigCgt mask), well before training begins
    deadline = time.time() + 60
    while not caught(proc.pid, signal.SIGTERM):
        assert proc.poll() is None and time.time() < deadline, proc.communicate()[1][-2000:]
        time.sleep(0.01)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 143, (proc.returncode, stderr[-2000:])
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and re.match(r"drq-pref-train: stopped by SIGTERM (while starting|at frame)", lines[0])


@pytest.mark.parametrize("sig", [signal.SIGUSR1, signal.SIGUSR2])
def test_user_signals_stop_like_sigterm_and_reach_a_handler_set_before(tmp_path, sig):
    """SIGUSR1 (`sbatch --signal`) and SIGUSR2 (submitit's) stop like SIGTERM; a handler that was there before
    (submitit's requeue) gets the signal once the checkpoint is on disk."""
    run_dir = tmp_path / "run"
    seen = []
    previous = signal.signal(sig, lambda signum, frame: seen.append((signum, json.loads(
        (run_dir / "checkpoint" / "meta.json").read_text())["frame"])))
    try:
        trainer = StopAt(config(run_dir, "num_train_frames=800", "num_eval_episodes=0", method="drqv2"))
        trainer.stop_frame, trainer.stop_signal = 320, sig
        with pytest.raises(RunStopped, match=rf"stopped by {sig.name} at frame 320"):
            trainer.train()
    finally:
        signal.signal(sig, previous)
    assert seen == [(sig, 320)]


def test_sigterm_checkpoints_and_the_run_resumes_to_the_end(tmp_path, train_cmd):
    run_dir = tmp_path / "run"
    stopped_at = stopped(train_cmd, run_dir, signal.SIGTERM)

    final = (stopped_at // 1000 + 1) * 1000  # the interrupted episode, finished after the resume
    out = run(train_cmd, *TINY, f"num_train_frames={final}", f"run_dir={run_dir}", "resume=true")
    assert out.returncode == 0, out.stderr[-2000:]
    train_frames = [int(r["frame"]) for r in rows(run_dir / "train.csv")]
    # the interrupted episode is continued where it stood, so every episode still lasts its 1000 frames
    assert train_frames == list(range(1000, final + 1, 1000)) and train_frames[-1] > stopped_at
    eval_frames = [int(r["frame"]) for r in rows(run_dir / "eval.csv")]
    assert eval_frames == sorted(set(eval_frames)) and eval_frames[-1] == final
    timing = [int(r["frame"]) for r in rows(run_dir / "timing.csv")]
    assert timing == sorted(set(timing))

    # and a finished run is not trained again, nor touched
    snapshot = {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}
    one_line_error(run(train_cmd, *TINY, f"num_train_frames={final}", f"run_dir={run_dir}", "resume=true"),
                   r"already reached num_train_frames=\d+ .*nothing to resume")
    assert {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()} == snapshot


def test_a_stop_while_starting_whose_exception_was_swallowed_still_stops(monkeypatch):
    """CPython can drop the exception a signal handler raises while a module is being compiled; the stop is
    recorded as well, and the training loop refuses to start on it."""
    import drq_pref.foundations.preemption as preemption

    monkeypatch.setattr(preemption, "_STARTING_STOPS", [])
    try:
        preemption._stop_while_starting(signal.SIGTERM, None)
    except preemption.StoppedWhileStarting:
        pass  # lost on the way, as in the compile case
    with pytest.raises(preemption.StoppedWhileStarting, match="stopped by SIGTERM while starting"):
        with preemption.StopRequests():
            pass
