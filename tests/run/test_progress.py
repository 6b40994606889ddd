"""What a person watching a run sees: the opening line, the phases in a log that is not a terminal, the time
estimate, and `drq-pref-eval` playing a trained run's policy again."""
import io
import json
import re
import shutil
import subprocess
import sys

import imageio.v3 as iio
import forked_cli
import pytest
from cli_helpers import rows, run
from tiny_runs import TINY

from drq_pref.rl.phases import Timeline
from drq_pref.run.progress import Progress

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
    progress = Progress(Timeline(1, 1000, 100, 0, 2), 0, "teacher", stream=stream, plain=True)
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


def test_in_a_terminal_the_bar_names_the_phase_and_counts_training_time_only():
    stream = io.StringIO()
    progress = Progress(Timeline(1, 1000, 0, 0, 2), 0, "people", stream=stream, plain=False)
    progress.enter("update")
    progress.leave("update", 2.0)
    progress.advance(100)  # 100 frames in 2 s of training
    progress.section("feedback session 3")
    progress.enter("labelling")
    progress.leave("labelling", 600.0)  # people take their time: not counted in frames/s
    progress.enter("reward_train")
    progress.detail("epoch 4 of 50, accuracy 0.81")
    progress.close()
    shown = stream.getvalue()
    assert "feedback session 3: labelling (people)" in shown
    assert "feedback session 3: reward training: epoch 4 of 50, accuracy 0.81" in shown
    assert "50.0 frame/s training" in shown


def test_drq_pref_eval_plays_the_trainers_final_evaluation_again(watched, tmp_path):
    run_dir, _ = watched
    video = tmp_path / "policy.mp4"
    out = forked_cli.run([sys.executable, "-m", "drq_pref.cli.eval", str(run_dir), "--episodes", "2", "--video",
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
    again = forked_cli.run([sys.executable, "-m", "drq_pref.cli.eval", str(run_dir), "--episodes", "1", "--seed", "7"],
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
    out = forked_cli.run([sys.executable, "-m", "drq_pref.cli.eval", str(copy), *extra], capture_output=True,
                         text=True, timeout=300)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1 and lines[0].startswith("drq-pref-eval: error:"), out.stderr
    assert {"no checkpoint": "no checkpoint in", "another task's": "of task 'walker_walk'",
            "damaged": "is unreadable", "not a run": "not a run directory"}[damage] in lines[0]
    assert sorted((copy / "evaluations").glob("*")) == before  # nothing written


def test_weights_and_biases_offline_gets_the_scalars_and_the_eval_video(tmp_path, train_cmd):
    """use_wandb=true with no network: an offline W&B run under RUN_DIR/wandb holding the train and eval
    scalars and the eval video; resuming continues the same W&B run."""
    pytest.importorskip("wandb", reason="the W&B path needs the wandb extra (pip install -e '.[wandb]')")
    run_dir = tmp_path / "run"
    args = [*TINY, "method=drqv2", "use_wandb=true", "wandb.mode=auto", "save_video=true", f"run_dir={run_dir}",
            "num_train_frames=2000"]
    env = {**__import__("os").environ, "WANDB_API_KEY": "", "HOME": str(tmp_path)}  # no key: offline
    env.pop("WANDB_MODE", None)
    out = forked_cli.run([*train_cmd, *args], capture_output=True, text=True, timeout=600, env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "W&B ran offline; upload with: wandb sync" in out.stderr and "wandb:" not in out.stderr  # its own chatter
    (offline,) = (run_dir / "wandb").glob("offline-run-*")
    (record,) = offline.glob("*.wandb")
    data = record.read_bytes()
    for key in (b"train/episode_return", b"train/critic_loss", b"eval/episode_return", b"eval/critic_q"):
        assert key in data, key
    assert list((offline / "files" / "media" / "videos").rglob("*.mp4"))
    run_id = (run_dir / "wandb_id").read_text().strip()
    assert run_id in offline.name
    more = forked_cli.run([*train_cmd, *args, "num_train_frames=2100", "resume=true"], capture_output=True, text=True,
                          timeout=600, env=env)
    assert more.returncode == 0, more.stderr[-3000:]
    assert all(run_id in p.name for p in (run_dir / "wandb").glob("offline-run-*"))


def test_the_estimate_takes_each_unit_from_the_run_once_it_has_done_it(root):
    """A run's own cost for every unit it has done, the reference's for the rest; no reference for a GPU."""
    import torch
    from omegaconf import OmegaConf

    from drq_pref.run.cost_estimate import reference_units, units_so_far, whole_and_left
    from drq_pref.run.cost_model import UnitCosts, measure

    record = root / "docs" / "results" / "wallclock_intel_runs" / "walker_walk" / "drqv2"
    reference = UnitCosts(**dict.fromkeys(UnitCosts.__dataclass_fields__, 1.0))
    blended, own = units_so_far(record, 1_000_000, reference), measure(record, 1_000_000).units
    assert blended.update == own.update and blended.env_step == own.env_step  # done: its own
    assert blended.sampling_session == 1.0 and blended.reward_pair_epoch == 1.0  # never done (DrQ-v2): reference
    cfg = OmegaConf.create(json.loads((record / "run_info.json").read_text())["config"])
    assert reference_units(cfg, torch.device("cuda")) is None
    units, basis = reference_units(cfg, torch.device("cpu"))
    assert "walker_walk drqv2 reference run on" in basis and cfg.render_quality == "fast"
    cfg.render_quality = "paper"  # the reference rendered fast: a paper-quality run pays its renders' difference
    paper, paper_basis = reference_units(cfg, torch.device("cpu"))
    assert paper.env_step > units.env_step + 0.005 and paper.update == units.update and "taken as paper" in paper_basis
    cfg.num_train_frames = 1_000_000  # the record ran 5,000 of them
    whole, left = whole_and_left(units, cfg, 500, 500_000)
    assert 0 < left < whole


def test_the_reference_costs_are_what_the_records_give(root, tmp_path):
    out = tmp_path / "costs.json"
    made = subprocess.run([sys.executable, str(root / "scripts" / "make_reference_costs.py"), "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert made.returncode == 0, made.stderr
    assert json.loads(out.read_text()) == json.loads((root / "drq_pref" / "run" / "reference_costs.json").read_text())
