"""Reward models reused: a run starts from another run's trained ensemble, fine-tuned or frozen; one of another
shape, or a run without one, is one line before anything is written."""
import pytest
import torch
from cli_helpers import one_line_error, rows, run
from tiny_runs import TINY

from drq_pref.run.compose import compose
from drq_pref.foundations.errors import DrqPrefError
from drq_pref.run.saved_run import SavedRun
from drq_pref.run.trainer import Trainer

SHORT = [*TINY, "method=pebble", "num_train_frames=1100", "num_eval_episodes=0"]  # one session, at frame 1000


@pytest.fixture(scope="module")
def trained(tmp_path_factory, train_cmd):
    run_dir = tmp_path_factory.mktemp("source") / "pebble"
    out = run(train_cmd, *SHORT, f"run_dir={run_dir}")
    assert out.returncode == 0, out.stderr[-3000:]
    return run_dir, SavedRun(run_dir, device="cpu").reward_ensemble.members.state_dict()


def config(*overrides):
    return compose([*SHORT, *overrides], check=False)


def same(a, b):
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_a_run_starts_from_another_runs_ensemble_and_fine_tunes_it(tmp_path, trained):
    source, weights = trained
    trainer = Trainer(config(f"run_dir={tmp_path / 'tuned'}", f"reward.init_from={source}"))
    assert same(trainer.source.feedback.ensemble.members.state_dict(), weights)
    trainer.train()
    assert [int(r["labels_total"]) for r in rows(tmp_path / "tuned" / "feedback.csv")] == [3]
    assert not same(trainer.source.feedback.ensemble.members.state_dict(), weights)  # the session trained it


def test_a_frozen_ensemble_is_never_trained_and_asks_for_no_labels(tmp_path, trained):
    source, weights = trained
    trainer = Trainer(config(f"run_dir={tmp_path / 'frozen'}", f"reward.init_from={source}",
                             "reward.init_mode=frozen"))
    trainer.train()
    assert rows(tmp_path / "frozen" / "feedback.csv") == []
    assert same(trainer.source.feedback.ensemble.members.state_dict(), weights)
    # the finished episodes' steps carry the frozen model's rewards, not the environment's
    done = trainer.replay.committed
    assert done >= 125 and not (trainer.replay.rewards[1:done] == trainer.replay.true_rewards[1:done]).any()


def test_an_ensemble_of_another_shape_is_one_line(tmp_path, train_cmd, trained):
    source, _ = trained
    out = run(train_cmd, *SHORT, f"reward.init_from={source}", "reward.hidden_dim=8", f"run_dir={tmp_path / 'run'}")
    one_line_error(out, r"reward.init_from=.*: its reward model has another shape \(.* is \(16, .*\) there, \(8, ")
    for extra, pattern in ((["reward.ensemble_size=3"], r"another shape \(2 members there, 3 here"),
                           (["image_size=48"], r"another shape \(.* there, .* here")):
        with pytest.raises(DrqPrefError, match=pattern):
            Trainer(config(f"run_dir={tmp_path / 'other'}", f"reward.init_from={source}", *extra))
    assert not (tmp_path / "run").exists() and not (tmp_path / "other").exists()


def test_what_holds_no_reward_model_is_one_line(tmp_path, train_cmd, trained):
    with pytest.raises(DrqPrefError, match=r"reward.init_from=.*nowhere: no such run directory"):
        Trainer(config(f"reward.init_from={tmp_path / 'nowhere'}", f"run_dir={tmp_path / 'a'}"))
    with pytest.raises(DrqPrefError, match=r"reward.init_mode=frozen keeps another run's reward model: set reward.init"):
        Trainer(config("reward.init_mode=frozen", f"run_dir={tmp_path / 'b'}"))
    with pytest.raises(DrqPrefError, match=r"reward.pretrain_from would train it: drop one of the two"):
        Trainer(config(f"reward.init_from={trained[0]}", "reward.init_mode=frozen", f"reward.pretrain_from={tmp_path}",
                       f"run_dir={tmp_path / 'b'}"))
    with pytest.raises(DrqPrefError, match=r"reward.init_from gives a reward model to a method that learns none "
                                           r"\(method=drqv2\)"):
        Trainer(config("method=drqv2", f"reward.init_from={trained[0]}", f"run_dir={tmp_path / 'b'}"))
    drqv2 = tmp_path / "drqv2"
    assert run(train_cmd, *TINY, "method=drqv2", "num_train_frames=1000", "num_eval_episodes=0",
               f"run_dir={drqv2}").returncode == 0
    one_line_error(run(train_cmd, *SHORT, f"reward.init_from={drqv2}", f"run_dir={tmp_path / 'c'}"),
                   r"that run learned no reward model \(method drqv2\)")
    assert not any((tmp_path / n).exists() for n in "abc")


def test_a_resume_needs_no_longer_the_run_it_started_from(tmp_path, trained):
    import shutil

    from tiny_runs import StopAt

    from drq_pref.foundations.preemption import RunStopped

    source = tmp_path / "source"
    shutil.copytree(trained[0], source)
    stopped = StopAt(config(f"run_dir={tmp_path / 'run'}", f"reward.init_from={source}"))
    stopped.stop_frame = 520
    with pytest.raises(RunStopped):
        stopped.train()
    shutil.rmtree(source)  # moved or deleted since: the checkpoint holds the ensemble
    Trainer(config(f"run_dir={tmp_path / 'run'}", f"reward.init_from={source}", "resume=true")).train()
    assert [int(r["labels_total"]) for r in rows(tmp_path / "run" / "feedback.csv")] == [3]
