"""What a person watching a run sees: the opening line, the phases in a log that is not a terminal, the time
estimate, and `drq-pref-eval` playing a trained run's policy again."""
import io
import json
import re
import shutil
import subprocess
import sys

import imageio.v3 as iio
import pytest
from cli_helpers import rows, run
from test_methods import TINY

from drq_pref.progress import Progress

WATCHED = [*TINY, "method=policer", "progress_bar=true", "num_eval_episodes=2", "cer.beta0=-1000"]  # a reset


@pytest.fixture(scope="module")
def watched(tmp_path_factory, train_cmd):
    run_dir = tmp_path_factory.mktemp("watched") / "run"
    out = run(train_cmd, *WATCHED, f"run_dir={run_dir}")
    assert out.returncode == 0, out.stderr[-3000:]
    return run_dir, out.stderr


def test_the_opening_line_says_what_runs_where_and_for_how_long(watched):
    run_dir, err = watched
    first = err.splitlines()[0]
    for field in ("cartpole_balance", "policer", "seed 1", f"run_dir {run_dir}", "cpu (", "fp32", "renderer llvmpipe"):
        assert field in first, (field, first)
    assert re.search(r"whole run about \d+[hms]\S* \(estimate from the \S+ \S+ reference run on .+\)", first), first
    assert "OpenGL" not in err and "\r" not in err  # no third-party notice; plain lines, not a bar's redraws


def test_a_log_that_is_not_a_terminal_names_every_phase(watched):
    _, err = watched
    lines = err.splitlines()[1:]
    assert all(line.startswith("drq-pref-train: frame ") for line in lines), lines
    phases = [line.split(" · ")[1] for line in lines]
    for phase in ("seed frames", "evaluation", "feedback session 1: sampling", "feedback session 1: labelling (teacher)",
                  "feedback session 1: reward training", "feedback session 1: relabelling", "training",
                  "feedback session 2: reset", "checkpoint"):
        assert phase in phases, (phase, phases)
    assert any(re.search(r" · [\d.]+ frame/s training", line) for line in lines)
    assert any(re.search(r" · about \d+[hms]\S* left \(estimate\)", line) for line in lines)
    # phase changes only: the same label never twice in a row
    assert all(a != b for a, b in zip(phases, phases[1:])), phases


def test_plain_lines_come_at_phase_changes_and_at_most_once_a_minute_within_one():
    stream = io.StringIO()
    progress = Progress(1000, 0, 100, "teacher", stream=stream, plain=True)
    for frame in range(0, 300, 8):  # seed frames, then training: one line at each change
        for phase in ("act", "update", "env"):
            progress.enter(phase)
            progress.leave(phase, 0.01)
        progress.advance(frame)
    progress.enter("eval")
    for k in range(10):
        progress.detail(f"episode {k + 1} of 10")  # within a minute of the phase's line: not shown
    text = stream.getvalue().splitlines()
    assert [line.split(" · ")[1] for line in text] == ["seed frames", "training", "evaluation"], text
    assert "frame/s training" in text[-1]


def test_drq_pref_eval_plays_the_trainers_final_evaluation_again(watched, tmp_path):
    run_dir, _ = watched
    video = tmp_path / "policy.mp4"
    out = subprocess.run([sys.executable, "-m", "drq_pref.cli.eval", str(run_dir), "--episodes", "2", "--video",
                          str(video), "--size", "64"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    final = rows(run_dir / "eval.csv")[-1]
    written = rows(run_dir / "evaluations" / f"frame_{final['frame']}.csv")
    returns = [float(r["episode_return"]) for r in written]
    assert len(returns) == 2 and abs(sum(returns) / 2 - float(final["episode_return"])) < 1e-6, (returns, final)
    assert f"episodes of the trainer's evaluation at frame {final['frame']}" in out.stdout
    frames = iio.imread(video)
    assert frames.shape[1:3] == (64, 64) and len(frames) == sum(int(r["length"]) + 1 for r in written)
    # --seed draws other episodes; a second evaluation writes beside the first, never over it
    again = subprocess.run([sys.executable, "-m", "drq_pref.cli.eval", str(run_dir), "--episodes", "1", "--seed", "7"],
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and (run_dir / "evaluations" / f"frame_{final['frame']}_2.csv").exists()
    assert rows(run_dir / "evaluations" / f"frame_{final['frame']}.csv") == written


@pytest.mark.parametrize("damage", ["no checkpoint", "another task's", "damaged", "not a run"])
def test_drq_pref_eval_refuses_what_it_cannot_use_in_one_line(watched, tmp_path, damage):
    run_dir, _ = watched
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy, ignore=shutil.ignore_patterns("replay_*.npy"))
    extra = []
    if damage == "no checkpoint":
        shutil.rmtree(copy / "checkpoint")
    elif damage == "another task's":
        meta = copy / "checkpoint" / "meta.json"
        meta.write_text(json.dumps({**json.loads(meta.read_text()), "task_name": "walker_walk"}))
        extra = ["--checkpoint", str(copy / "checkpoint")]
    elif damage == "damaged":
        state = copy / "checkpoint" / "state.pt"
        state.write_bytes(state.read_bytes()[:2000])
    else:
        (copy / "run_info.json").unlink()
    before = sorted((copy / "evaluations").glob("*"))
    out = subprocess.run([sys.executable, "-m", "drq_pref.cli.eval", str(copy), *extra], capture_output=True,
                         text=True, timeout=300)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1 and lines[0].startswith("drq-pref-eval: error:"), out.stderr
    assert {"no checkpoint": "no checkpoint in", "another task's": "of task 'walker_walk'",
            "damaged": "is unreadable", "not a run": "not a run directory"}[damage] in lines[0]
    assert sorted((copy / "evaluations").glob("*")) == before  # nothing written
