"""Preference data in: a dataset trains a fresh run's ensemble exactly as the source run's own buffer and store
would, outside the label budget; `drq-pref-reward` judges an ensemble on held-out pairs; what does not fit is one
line."""
import json
import sys
from pathlib import Path

import numpy as np
import forked_cli
import pytest
import torch
from cli_helpers import one_line_error, rows, run
from tiny_runs import TINY

from drq_pref.run.compose import compose
from drq_pref.foundations.errors import DrqPrefError
from drq_pref.preference.dataset_training import SEED_OFFSET
from drq_pref.run.saved_run import SavedRun
from drq_pref.run.trainer import Trainer

BIN = Path(sys.executable).parent
# one session of 12 labels at frame 1000
SOURCE = [*TINY, "method=pebble", "num_eval_episodes=0", "num_train_frames=1100", "feedback.max_feedback=12",
          "feedback.queries_per_session=12"]


def exported(tmp_path_factory, train_cmd, name, *extra):
    run_dir = tmp_path_factory.mktemp(name) / "run"
    out = run(train_cmd, *SOURCE, *extra, f"run_dir={run_dir}")
    assert out.returncode == 0, out.stderr[-3000:]
    dataset = run_dir.parent / "dataset"
    out = forked_cli.run([str(BIN / "drq-pref-label"), str(run_dir), "--export-dataset", str(dataset)],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return run_dir, dataset


@pytest.fixture(scope="module")
def oracle(tmp_path_factory, train_cmd):
    return exported(tmp_path_factory, train_cmd, "oracle")


def config(*overrides):
    return compose([*SOURCE, "deterministic=true", *overrides], check=False)


def test_training_on_a_dataset_equals_training_on_the_source_runs_own_pairs(tmp_path, oracle):
    source, dataset = oracle
    pretrained = Trainer(config(f"run_dir={tmp_path / 'pre'}", f"reward.pretrain_from={dataset}"))
    row = pretrained.source.feedback.train_on_dataset(0)
    assert row["pairs"] == 12 and row["labels"] == 12
    # the same start (same seed, same config) trained by the same learner straight from the source run
    fresh = Trainer(config(f"run_dir={tmp_path / 'fresh'}"))
    saved = SavedRun(source, device="cpu")
    feedback = fresh.source.feedback
    feedback.learner.train(feedback.ensemble, saved.preference_store(), saved.replay(),
                           np.random.default_rng(1 + SEED_OFFSET), None, None)
    a, b = pretrained.source.feedback.ensemble.members.state_dict(), feedback.ensemble.members.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_a_run_trained_on_a_dataset_logs_it_apart_and_keeps_its_label_budget(tmp_path, train_cmd, oracle):
    _, dataset = oracle
    run_dir = tmp_path / "run"
    out = run(train_cmd, *SOURCE, f"reward.pretrain_from={dataset}", f"run_dir={run_dir}")
    assert out.returncode == 0, out.stderr[-3000:]
    (pre,) = rows(run_dir / "dataset_training.csv")
    assert pre["frame"] == "0" and pre["pairs"] == "12" and Path(pre["dataset"]) == dataset
    assert [int(r["labels_total"]) for r in rows(run_dir / "feedback.csv")] == [12]  # the dataset's 12 not counted


def test_a_dataset_that_does_not_fit_the_run_is_one_line(tmp_path, train_cmd, oracle):
    _, dataset = oracle
    out = run(train_cmd, *SOURCE, f"reward.pretrain_from={dataset}", "feedback.segment=5", f"run_dir={tmp_path / 'run'}")
    one_line_error(out, r"does not fit this run: segment 10 \(the run's: 5\)")
    for extra, pattern in ((["task=dmc", "task_name=cartpole_swingup"],
                            r"does not fit this run: task 'cartpole_balance' \(the run's: 'cartpole_swingup'\)"),
                           (["image_size=48"], r"does not fit this run: image_size 32 \(the run's: 48\)"),
                           (["render_quality=paper"],
                            r"does not fit this run: render_quality 'fast' \(the run's: 'paper'\)")):
        with pytest.raises(DrqPrefError, match=pattern):
            Trainer(config(f"reward.pretrain_from={dataset}", *extra, f"run_dir={tmp_path / 'other'}"))
    assert not (tmp_path / "run").exists() and not (tmp_path / "other").exists()


def reward_cmd(*args):
    return forked_cli.run([str(BIN / "drq-pref-reward"), *map(str, args)], capture_output=True, text=True,
                          timeout=300)


def test_the_offline_command_judges_an_ensemble_on_held_out_pairs_of_a_mistaken_teacher(tmp_path_factory, train_cmd):
    _, dataset = exported(tmp_path_factory, train_cmd, "mistake", "teacher.name=mistake")
    out = reward_cmd(dataset, "--holdout", "0.25", "--epochs", "3", "--json", "--device", "cpu")
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout)
    assert result["held_out_pairs"] == 3 and result["trained_pairs"] == 9 and result["epochs"] <= 3
    assert 0 <= result["accuracy"] <= 1 and result["pairs"] <= 3
    assert result["true_reward_pairs"] >= 1 and 0 <= result["true_reward_agreement"] <= 1
    again = reward_cmd(dataset, "--holdout", "0.25", "--epochs", "3", "--json", "--device", "cpu")
    assert json.loads(again.stdout) == result  # seeded: the same split, the same ensemble
    words = reward_cmd(dataset, "--holdout", "0.25", "--epochs", "1")
    assert words.returncode == 0 and words.stdout.startswith("held-out accuracy ")


def test_the_offline_command_refuses_what_is_no_dataset_in_one_line(tmp_path, oracle):
    _, dataset = oracle
    one_line_error(reward_cmd(tmp_path / "none"), r"is not a preference dataset")
    broken = tmp_path / "broken"
    broken.mkdir()
    for f in dataset.iterdir():
        (broken / f.name).write_bytes(f.read_bytes())
    target = next(p for p in broken.iterdir() if p.name.startswith("frames"))
    target.write_bytes(target.read_bytes()[:-100])  # truncated
    one_line_error(reward_cmd(broken), r"drq-pref-reward: error: .*")


def test_a_run_trained_on_a_dataset_stopped_and_resumed_equals_the_unbroken_one(tmp_path, oracle):
    from _run_logs import clockless_logs
    from tiny_runs import StopAt

    from drq_pref.foundations.preemption import RunStopped

    _, dataset = oracle
    Trainer(config(f"run_dir={tmp_path / 'unbroken'}", f"reward.pretrain_from={dataset}")).train()
    stopped = StopAt(config(f"run_dir={tmp_path / 'stopped'}", f"reward.pretrain_from={dataset}"))
    stopped.stop_frame = 520  # after the dataset training, before the first session
    with pytest.raises(RunStopped):
        stopped.train()
    resumed = Trainer(config(f"run_dir={tmp_path / 'stopped'}", f"reward.pretrain_from={dataset}", "resume=true"))
    resumed.train()
    got, expected = clockless_logs(tmp_path / "stopped"), clockless_logs(tmp_path / "unbroken")
    for name, logs in expected.items():
        assert got[name] == logs, name
    assert len(rows(tmp_path / "stopped" / "dataset_training.csv")) == 1  # trained once, not again on the resume
