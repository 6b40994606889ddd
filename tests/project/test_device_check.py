"""scripts/device_check.sh cannot come back empty or misleading (issue 24): bad setup is one line, a TERM at any
moment leaves summary.md and the archive, the deadline skips what it cannot fit; the trainer's renderer turns a
libEGL that will not load into one line; a stopped drq-pref-wallclock call still tabulates what finished.
Cheap by design (about 10 s): nothing here trains. scripts/check_device_dry_run.sh is the full dry run."""
import os
import select
import shutil
import signal
import subprocess
import sys
import tarfile
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "device_check.sh"
RECORD = ROOT / "docs" / "results" / "wallclock_intel_runs" / "walker_walk" / "drqv2"


def check_env(tmp_path: Path, **extra: str) -> dict[str, str]:
    """The check's settings, and its working directory under the test's own (TMPDIR), not left in /tmp."""
    env = {k: v for k, v in os.environ.items() if k not in ("DEADLINE_S", "NO_WHEELS", "DEVICE", "PART", "EXTRA")}
    return env | {"PYTHON": sys.executable, "TMPDIR": str(tmp_path)} | extra


def bare_repo(tmp_path: Path) -> Path:
    """The check's two files in a root of their own: this clone's .whl/ and .gl/, if it has them, stay unseen."""
    root = tmp_path / "repo"
    (root / "scripts").mkdir(parents=True)
    for name in ("device_check.sh", "device_summary.py"):
        shutil.copy(ROOT / "scripts" / name, root / "scripts" / name)
    return root


def members(archive: Path) -> set[str]:
    with tarfile.open(archive) as tar:
        return set(tar.getnames())


def one_line(done: subprocess.CompletedProcess) -> str:
    lines = (done.stdout + done.stderr).strip().splitlines()
    assert len(lines) == 1, done.stdout + done.stderr
    return lines[0]


@pytest.mark.parametrize("files, extra, status, message", [
    ((), {}, 1, r"no wheels in .*/\.whl: run scripts/fetch_device_wheels\.sh"),
    ((".whl/mujoco-3.3.0-cp312-cp312-manylinux_2_28_x86_64.whl",), {}, 1, r"no GL packages in .*/\.gl"),
    ((".whl/mujoco-3.3.0-cp312-cp312-manylinux_2_28_x86_64.whl", ".gl/libegl1_1.7.0_amd64.deb",
      ".whl/torch-2.13.0-cp312-cp312-manylinux_2_28_x86_64.whl"), {}, 1,
     r"refusing \.whl/ with torch-2\.13\.0-.*\.whl: it would shadow this machine's own CUDA torch"),
    ((), {"DEADLINE_S": "soon"}, 2, r"DEADLINE_S must be a positive whole number, got 'soon'"),
    ((), {"DEVICE": "tpu"}, 2, r"DEVICE must be cuda, cuda:N or cpu, got 'tpu'"),
])
def test_a_setup_the_check_cannot_use_is_one_line(tmp_path, files, extra, status, message):
    import re

    root = bare_repo(tmp_path)
    for name in files:
        (root / name).parent.mkdir(exist_ok=True)
        (root / name).write_bytes(b"")
    out = tmp_path / "out"
    done = subprocess.run(["bash", str(root / "scripts" / "device_check.sh"), str(out)],
                          env=check_env(tmp_path, **extra), capture_output=True, text=True, timeout=60)
    assert done.returncode == status and re.search(message, one_line(done)), done.stdout + done.stderr
    if status == 1:  # past the settings: the summary says why it stopped, with every step it did not reach
        summary = (out / "summary.md").read_text()
        assert "| preflight | failed |" in summary and "| renderer | not reached |" in summary
        assert {"./summary.md", "./steps.tsv", "./device_check.log"} <= members(out / "device_check.tar.gz")


def test_a_term_during_the_preflight_leaves_the_summary_and_the_archive(tmp_path):
    """SIGTERM to the check's process group, as a time limit sends it, while the preflight imports torch: the
    step is stopped with it (its `timeout` leads a group of its own), and OUT holds what there was."""
    out = tmp_path / "out"
    proc = subprocess.Popen(["bash", str(SCRIPT), str(out)], env=check_env(tmp_path, DEVICE="cpu", NO_WHEELS="1",
                            DEADLINE_S="60"), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    seen, deadline = "", time.time() + 30
    while "== preflight" not in seen:
        assert time.time() < deadline and proc.poll() is None, seen
        if select.select([proc.stdout], [], [], 1)[0]:
            seen += proc.stdout.readline()
    # OUT holds a summary before the preflight starts: a kill at any moment leaves one
    assert (out / "summary.md").read_text().startswith("# Device check\n\nWritten as the check began, before the")
    time.sleep(1)
    os.killpg(proc.pid, signal.SIGTERM)
    rest, _ = proc.communicate(timeout=40)
    assert proc.returncode == 143, seen + rest
    summary = (out / "summary.md").read_text()
    assert "Written stopped by SIGTERM during step preflight" in summary, summary
    assert "| preflight | stopped by a signal to the check |" in summary and "| resume | not reached |" in summary
    assert {"./summary.md", "./steps.tsv", "./settings.tsv"} <= members(out / "device_check.tar.gz")
    work = next(line.split("\t")[1] for line in (tarfile.open(out / "device_check.tar.gz").extractfile(
        "./settings.tsv").read().decode().splitlines()) if line.startswith("work\t"))
    left = [pid for pid in filter(str.isdigit, os.listdir("/proc")) if work.encode() in _cmdline(pid)]
    assert not left, [_cmdline(pid) for pid in left]


def _cmdline(pid: str) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def test_cuda_asked_for_where_there_is_none_stops_after_the_preflight_in_one_line(tmp_path):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    out = tmp_path / "out"
    done = subprocess.run(["bash", str(SCRIPT), str(out)], env=check_env(tmp_path, DEVICE="cuda", NO_WHEELS="1"),
                          capture_output=True, text=True, timeout=120)
    errors = [line for line in done.stdout.splitlines() if "error" in line]
    assert done.returncode == 1 and len(errors) == 1, done.stdout + done.stderr
    assert errors[0].startswith("device_check: error: DEVICE=cuda but torch ") and "sees no GPU" in errors[0]
    summary = (out / "summary.md").read_text()
    assert "| preflight | failed (exit 1) |" in summary and "| egl | not reached |" in summary
    assert "CUDA available: False" in summary


def test_a_deadline_with_no_time_left_skips_every_step_and_says_so(tmp_path):
    out = tmp_path / "out"
    done = subprocess.run(["bash", str(SCRIPT), str(out)],
                          env=check_env(tmp_path, DEVICE="cpu", NO_WHEELS="1", DEADLINE_S="10"),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 1 and "failed, cut off or skipped: preflight renderer e2e bench resume" in done.stdout
    summary = (out / "summary.md").read_text()
    for name in ("preflight", "renderer", "e2e", "bench", "resume"):
        assert f"| {name} | skipped: no time left before the deadline |" in summary
    assert "| egl | not applicable |" in summary and "Written finished in" in summary


def test_the_summary_rates_training_time_only_and_survives_a_damaged_file(tmp_path):
    """Frames/s over the run's total less its evaluations and checkpoints; a file that cannot be read is one
    line of the summary, never a summary missing."""
    from drq_pref.foundations.files import read_rows

    work = tmp_path / "work"
    shutil.copytree(RECORD, work / "runs" / "walker_walk" / "drqv2")
    (work / "settings.tsv").write_text("FRAMES\t5000\n")
    (work / "plan.txt").write_text("preflight\ne2e\n")
    (work / "steps.tsv").write_text("preflight\t0\t9\t120\t\n")
    (work / "preflight.json").write_text("{not json")
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "device_summary.py"), str(work), "as a test"],
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 0, done.stderr
    last = read_rows(RECORD / "timing.csv")[-1]
    train = float(last["total_time"]) - float(last["eval_s"]) - float(last["checkpoint_s"])
    assert f"| drqv2 | 5000 | 250 | {train:.1f} | {5000 / train:.0f} | – (no table" in done.stdout
    # with the table's steady window (wallclock.csv), the rate over those rows only, named
    timing = read_rows(RECORD / "timing.csv")
    lo = timing[1]
    (work / "runs" / "wallclock.csv").write_text("method,steady_from_frame,steady_to_frame,warmed_up\n"
                                                 f"drqv2,{lo['frame']},5000,False\n")
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "device_summary.py"), str(work), "as a test"],
                          capture_output=True, text=True, timeout=30)
    span = train - (float(lo["total_time"]) - float(lo["eval_s"]) - float(lo["checkpoint_s"]))
    steady = f"{(5000 - int(lo['frame'])) / span:.0f} (frames {lo['frame']}–5000, after the first row with updates)"
    assert f"| drqv2 | 5000 | 250 | {train:.1f} | {5000 / train:.0f} | {steady} |" in done.stdout
    # a window from the run's start (a run too short for a steady one): the whole run's rate, no row needed
    (work / "runs" / "wallclock.csv").write_text("method,steady_from_frame,steady_to_frame,warmed_up\n"
                                                 "drqv2,0,5000,True\n")
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "device_summary.py"), str(work), "as a test"],
                          capture_output=True, text=True, timeout=30)
    assert f"| {5000 / train:.0f} | {5000 / train:.0f} (frames 0–5000, warmed up) |" in done.stdout
    assert "(versions: could not be read: JSONDecodeError" in done.stdout
    assert "| preflight | ok |" in done.stdout and "| e2e | not reached |" in done.stdout


def test_a_libegl_that_does_not_load_is_one_line_not_a_traceback(tmp_path):
    """A libEGL.so.1 that the loader finds first but cannot load (here: not an ELF file, through
    LD_LIBRARY_PATH in a child process, so this process's EGL is untouched)."""
    import ctypes.util

    if ctypes.util.find_library("EGL") is None:
        pytest.skip("no libEGL on this machine")
    (tmp_path / "libEGL.so.1").write_bytes(b"not a shared library")
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_EGL_DEVICE_ID"}
    code = ("import sys\nfrom drq_pref.foundations.errors import DrqPrefError\nfrom drq_pref.envs.rendering import check_gl\n"
            "try:\n    check_gl()\nexcept DrqPrefError as exc:\n    print(exc)\n    sys.exit(3)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                          env=env | {"MUJOCO_GL": "egl", "LD_LIBRARY_PATH": str(tmp_path)})
    assert done.returncode == 3 and "Traceback" not in done.stderr, done.stderr
    assert done.stdout.startswith(f"could not start egl rendering (OSError: {tmp_path}/libEGL.so.1")
    assert "libnvidia-egl" in done.stdout


@pytest.mark.parametrize("status, stderr, said, error", [
    (143, "", "stopped", "the policer run on walker_walk was stopped at a checkpoint; run the same command to resume"),
    (1, "drq-pref-train: error: boom\n", "failed", "the policer run on walker_walk failed: drq-pref-train: error: boom"),
])
def test_a_wallclock_call_ended_by_a_run_still_tabulates_the_runs_that_finished(tmp_path, monkeypatch, capsys,
                                                                                 status, stderr, said, error):
    """drqv2 finished (a committed record), policer's run is stopped or fails: the table has drqv2's row and
    names policer, no run starts after it, and the stop or failure is still the call's one error line."""
    import subprocess as sp

    from drq_pref.cli import wallclock

    shutil.copytree(RECORD, tmp_path / "walker_walk" / "drqv2")
    launched = []

    def ended_run(cmd):
        launched.append(cmd)
        return sp.CompletedProcess(cmd, status, "", stderr)

    monkeypatch.setattr(wallclock, "run_forwarding_stops", ended_run)
    monkeypatch.setattr(sys, "argv", ["drq-pref-wallclock", "--frames", "5000", "--tasks", "walker_walk", "--methods",
                                      "drqv2", "policer", "qpa", "--out", str(tmp_path), "--", "precision=bf16",
                                      "render_quality=fast", "num_threads=1"])
    with pytest.raises(SystemExit) as exit_:
        wallclock.main()
    assert exit_.value.code == 2 and len(launched) == 1 and "method=policer" in launched[0]
    assert capsys.readouterr().err.strip().splitlines()[-1] == f"drq-pref-wallclock: error: {error}"
    table = (tmp_path / "wallclock.md").read_text()
    assert "| walker_walk | drqv2 | 5000 |" in table and "| walker_walk | policer |" not in table
    assert f"Not measured yet: walker_walk policer ({said}), walker_walk qpa." in table
