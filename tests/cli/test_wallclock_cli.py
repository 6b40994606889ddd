"""drq-pref-wallclock end to end on a tiny budget for two methods."""
import csv
import subprocess
import sys
from pathlib import Path

from cli_helpers import one_line_error
import forked_cli

# not the first-run preset: its 2,500-frame budget would become the full budget the table projects
TINY = ["action_repeat=8", "num_seed_frames=1000", "batch_size=16", "feature_dim=16", "hidden_dim=32",
        "num_eval_episodes=1", "eval_every_frames=1000", "render_quality=fast", "replay_buffer_size=5000",
        "num_threads=1", "num_expl_steps=100", "feedback.every_frames=1000", "feedback.segment=10",
        "feedback.max_feedback=6", "feedback.queries_per_session=3", "reward.epochs=1", "reward.ensemble_size=2",
        "reward.hidden_dim=16", "sampler.pool_scale=2", "precision=fp32", "cer.beta0=-1000", "image_size=32",
        "num_filters=8", "reward.num_filters=8"]
CMD = str(Path(sys.executable).with_name("drq-pref-wallclock"))


def test_wallclock_table_for_two_methods(tmp_path):
    records = tmp_path / "records"
    out = forked_cli.run([CMD, "--frames", "2500", "--tasks", "walker_walk", "--methods", "drqv2", "policer",
                          "--out", str(tmp_path), "--records", str(records), "--", *TINY], capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    with open(tmp_path / "wallclock.csv", newline="") as f:
        rows = {r["method"]: r for r in csv.DictReader(f)}
    assert set(rows) == {"drqv2", "policer"}
    assert float(rows["drqv2"]["ratio_to_drqv2"]) == 1.0
    assert float(rows["policer"]["paper_h"]) == 5.88 and float(rows["policer"]["paper_ratio"]) == 5.88 / 3.47
    for row in rows.values():
        assert int(row["full_frames"]) == 1_000_000
        phases = sum(float(row[k]) for k in row if k.endswith("_h") and k not in ("measured_h", "projected_h",
                                                                                  "paper_h", "projected_no_reset_h"))
        assert abs(phases - float(row["projected_h"])) < 1e-9 and float(row["projected_h"]) > 0
    assert float(rows["policer"]["relabel_h"]) > 0 and float(rows["drqv2"]["relabel_h"]) == 0
    assert float(rows["policer"]["reset_rate"]) == 1.0  # the forced resets were seen and projected
    assert float(rows["policer"]["projected_no_reset_h"]) < float(rows["policer"]["projected_h"])
    assert rows["policer"]["update_s_pooled"] == rows["drqv2"]["update_s_pooled"]  # one update cost per task
    md = (tmp_path / "wallclock.md").read_text()
    assert "| walker_walk | policer | 2500 |" in md and "CPU " in md
    assert 0 < float(rows["policer"]["reward_epoch_fraction"]) <= 1
    # --table-only trains nothing: the finished runs are tabulated again, the one never run is listed as missing
    again = forked_cli.run([CMD, "--frames", "2500", "--tasks", "walker_walk", "--methods", "drqv2", "policer", "qpa",
                            "--out", str(tmp_path), "--table-only", "--", *TINY], capture_output=True, text=True,
                           timeout=300)
    assert again.returncode == 0, again.stderr[-3000:]
    assert not (tmp_path / "walker_walk" / "qpa").exists()
    assert "Not measured yet: walker_walk qpa." in (tmp_path / "wallclock.md").read_text()
    # the records (logs and timing, no checkpoint) are enough to draw the same table again
    assert not any(records.rglob("*.pt")) and not any(records.rglob("*.npy"))
    redrawn = forked_cli.run([CMD, "--frames", "2500", "--tasks", "walker_walk", "--methods", "drqv2", "policer",
                              "--out", str(records), "--table-only", "--", *TINY], capture_output=True, text=True,
                             timeout=300)
    assert redrawn.returncode == 0, redrawn.stderr[-3000:]
    with open(records / "wallclock.csv", newline="") as f:
        again_rows = {r["method"]: r for r in csv.DictReader(f)}
    assert {m: r["projected_h"] for m, r in again_rows.items()} == {m: r["projected_h"] for m, r in rows.items()}


def test_wallclock_bad_input(tmp_path):
    one_line_error(forked_cli.run([CMD, "--tasks", "hopper_hop", "--out", str(tmp_path)], capture_output=True,
                                  text=True), r"unknown task 'hopper_hop' for the wall-clock table")
    one_line_error(forked_cli.run([CMD, "--methods", "ppo", "--out", str(tmp_path)], capture_output=True,
                                  text=True), r"unknown method 'ppo'")
    one_line_error(forked_cli.run([CMD, "--reset-rate", "2", "--out", str(tmp_path)], capture_output=True,
                                  text=True), r"--reset-rate must lie in \[0, 1\], got 2.0")


def test_table_only_over_damaged_records_is_one_line(tmp_path):
    """A committed record whose timing.csv frame is not a number: one line naming the file, exit 2."""
    run = tmp_path / "walker_walk" / "drqv2"
    run.mkdir(parents=True)
    (run / "run_info.json").write_text("{}")
    (run / "timing.csv").write_text("frame,step,updates,total_time\nfive thousand,1,1,1.0\n")
    one_line_error(forked_cli.run([CMD, "--table-only", "--tasks", "walker_walk", "--methods", "drqv2", "--out",
                                   str(tmp_path)], capture_output=True, text=True),
                   r"timing.csv: its last row has no frame count \('five thousand'\)")


def test_a_stop_reaches_the_training_run_and_leaves_no_orphan(tmp_path):
    """SIGTERM to drq-pref-wallclock (a `timeout`, a scheduler) is passed on to its training run, which
    checkpoints and ends: nothing trains on, orphaned, beside what comes next."""
    import os
    import signal
    import time

    proc = subprocess.Popen([CMD, "--frames", "20000", "--tasks", "walker_walk", "--methods", "drqv2", "--out",
                             str(tmp_path), "--", *TINY], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    run_dir = tmp_path / "walker_walk" / "drqv2"
    deadline = time.time() + 120
    while not (run_dir / "train.csv").exists() or len((run_dir / "train.csv").read_text().splitlines()) < 2:
        # the run is under way: its first episode is logged
        assert time.time() < deadline and proc.poll() is None, proc.stderr.read() if proc.poll() is not None else ""
        time.sleep(0.2)

    def trainers():
        found = []
        for pid in filter(str.isdigit, os.listdir("/proc")):
            try:
                cmdline = open(f"/proc/{pid}/cmdline", "rb").read()
            except OSError:
                continue
            if b"drq_pref.cli.train" in cmdline and str(run_dir).encode() in cmdline:
                found.append(pid)
        return found

    assert trainers()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    lines = err.strip().splitlines()
    assert proc.returncode == 2 and "was stopped at a checkpoint" in lines[-1], err[-2000:]
    assert not trainers() and (run_dir / "checkpoint" / "meta.json").exists()


def test_a_record_with_hostile_values_is_tabulated_or_refused_in_one_line(root, tmp_path):
    """A record from elsewhere: a device that is no string still tabulates (it is only read as text); a timing
    cell that is no number is one line naming the run, never a traceback."""
    import json
    import shutil

    run = tmp_path / "walker_walk" / "drqv2"
    shutil.copytree(root / "docs" / "results" / "wallclock_intel_runs" / "walker_walk" / "drqv2", run)
    info = json.loads((run / "run_info.json").read_text())
    (run / "run_info.json").write_text(json.dumps({**info, "device": 7}))
    args = [CMD, "--table-only", "--frames", "5000", "--tasks", "walker_walk", "--methods", "drqv2", "--out",
            str(tmp_path)]
    done = forked_cli.run(args, capture_output=True, text=True)
    assert done.returncode == 0 and "| walker_walk | drqv2 | 5000 |" in done.stdout, done.stderr
    rows = list(csv.DictReader(open(run / "timing.csv")))
    rows[-1]["act_s"] = "abc"
    with open(run / "timing.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    one_line_error(forked_cli.run(args, capture_output=True, text=True),
                   r"drqv2: its logs cannot be read for the table \(ValueError: ")
