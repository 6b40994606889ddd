"""Every method end to end on real pixel cartpole with tiny budgets; bad preference settings in one line."""
import json
import subprocess
import sys
from pathlib import Path

import pytest
from cli_helpers import rows, run

from tiny_runs import TINY


@pytest.mark.parametrize("method, extra", [
    ("pebble", []),
    ("surf", ["reward.semi_supervised.ratio=1", "reward.time_shift=1", "reward.time_crop=1"]),
    ("qpa", ["reward.aug_ratio=2", "reward.time_shift=1", "reward.time_crop=1"]),
    # PoLiCER with the speed and regularisation switches on: a compiled agent through PLS, a forced reset and
    # checkpoints (its eager path runs end to end in test_progress's watched run and in test_resume)
    ("policer", ["reward.aug_ratio=2", "reward.time_shift=1", "reward.time_crop=1", "cer.beta0=-1000",
                 "compile=true", "reward.image_shift=2"]),
])
def test_method_runs_two_feedback_sessions(tmp_path, train_cmd, method, extra):
    run_dir = tmp_path / method
    out = run(train_cmd, *TINY, f"method={method}", *extra, f"run_dir={run_dir}")
    assert out.returncode == 0, out.stderr[-3000:]
    sessions = rows(run_dir / "feedback.csv")
    assert [int(r["frame"]) for r in sessions] == [1000, 2000]
    assert [int(r["labels_total"]) for r in sessions] == [3, 6]
    # PEBBLE and SURF query uniformly in every session, as the official pixel code ran them
    expected_sampler = {"pebble": "uniform", "surf": "uniform", "qpa": "recent", "policer": "pls"}[method]
    assert [r["sampler"] for r in sessions] == [expected_sampler] * 2
    assert all(int(r["reward_epochs"]) == 1 for r in sessions)  # reward.epochs=1
    assert all(float(r["reward_acc"]) >= 0 or r["reward_acc"] == "nan" for r in sessions)
    info = json.loads((run_dir / "run_info.json").read_text())["config"]
    if method == "policer":
        # the forced reset happens at the second session (never at the first), then the ratio goes up
        assert [int(r["reset"]) for r in sessions] == [0, 1]
        assert [int(r["replay_ratio"]) for r in sessions] == [1, 2]
        # the official order: the session trains the reward, then the reset trains it again
        assert [int(r["retrain_epochs"]) for r in sessions] == [0, 1]
        assert info["cer"]["enabled"] and info["sampler"]["query_buffer_episodes"] == 30
    if method == "surf":
        assert info["reward"]["semi_supervised"] == {"enabled": True, "ratio": 1, "batch_ratio": 1, "threshold": 0.99,
                                                     "weight": 0.1}
        assert info["reward"]["stop_accuracy"] is None
        assert all(0 <= float(r["pseudo_label_share"]) <= 1 for r in sessions)
    else:
        assert all(r["pseudo_label_share"] == "nan" for r in sessions)
    if method == "qpa":
        assert info["replay_mixing"]["recent_ratio"] == 0.5 and info["replay_mixing"]["until"] == "feedback_end"
    meta = json.loads((run_dir / "checkpoint" / "meta.json").read_text())
    assert meta["method"] == method
    final_eval = rows(run_dir / "eval.csv")[-1]
    assert float(final_eval["critic_q"]) == float(final_eval["critic_q"])  # a number, not NaN
    assert abs(float(final_eval["reward_overestimation"])) < 1000
    if method == "pebble":  # the diagnosis script reads the finished run's buffer and refits a tiny ensemble
        script = Path(__file__).resolve().parents[2] / "scripts" / "check_reward_diagnosis.py"
        out = subprocess.run([sys.executable, str(script), str(run_dir), "--pairs", "40", "--refit", "4:1"],
                             capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stderr[-2000:]
        report = json.loads(out.stdout)
        assert report["method"] == "pebble" and 0 <= report["stored_reward_agreement"] <= 1
        assert [r["labels"] for r in report["refits"]] == [4] and 0 <= report["refits"][0]["held_out_agreement"] <= 1
        (run_dir / "checkpoint" / "replay_frames.npy").unlink()  # a checkpoint without its buffer: one line
        out = subprocess.run([sys.executable, str(script), str(run_dir)], capture_output=True, text=True, timeout=120)
        assert out.returncode == 2 and out.stderr.count("\n") == 1 and "holds no replay buffer" in out.stderr


def test_paper_settings_resolve_per_task(train_cmd):
    out = run(train_cmd, "task=window_open", "method=policer", "--cfg", "job", "--resolve")
    assert out.returncode == 0, out.stderr
    import yaml

    cfg = yaml.safe_load(out.stdout)
    assert cfg["feedback"] == {"max_feedback": 800, "queries_per_session": 20, "every_frames": 10000, "segment": 25,
                               "first_session": {"reset_critic": True, "updates": 100}}
    assert cfg["reward"]["epochs"] == 40 and cfg["reward"]["aug_ratio"] == 10 and cfg["reward"]["lr"] == 3e-5
    assert cfg["cer"]["max_replay_ratio"] == 2 and cfg["batch_size"] == 512 and cfg["num_train_frames"] == 800000
    assert cfg["cer"]["delta"] == 7.5  # 30 / |A|, Meta-World's 4 action dimensions
    walker = yaml.safe_load(run(train_cmd, "task=walker_walk", "method=policer", "--cfg", "job", "--resolve").stdout)
    assert walker["cer"]["delta"] == 5.0 and walker["cer"]["max_replay_ratio"] == 4
    pebble = yaml.safe_load(run(train_cmd, "task=cheetah_run", "method=pebble", "--cfg", "job").stdout)
    assert pebble["reward"]["time_shift"] == 0 and pebble["sampler"]["name"] == "uniform"
    assert pebble["feedback"]["max_feedback"] == 1000 and pebble["nstep"] == 3


def test_the_method_list_is_the_method_configs(root):
    from drq_pref.run.methods import METHODS

    assert sorted(METHODS) == sorted(p.stem for p in (root / "configs" / "method").glob("*.yaml"))
