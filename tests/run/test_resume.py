"""Exact resume: with deterministic=true, a run stopped (SIGTERM, mid-episode, mid-feedback schedule) and resumed
writes the same eval.csv, feedback.csv and train.csv as the same run unbroken, and ends with the same weights."""
import os
import signal

import numpy as np
import pytest
import torch
from _run_logs import clockless_logs
from tiny_runs import RESUME_FRAMES, StopAt, config

from drq_pref.foundations.preemption import RunStopped
from drq_pref.run.trainer import Trainer

FRAMES = RESUME_FRAMES


def weights(trainer):
    state = {**trainer.agent.state_dict()["critic"], **trainer.source.feedback.ensemble.members.state_dict()}
    return {k: v.clone() for k, v in state.items()}


@pytest.fixture(scope="module")
def unbroken(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("unbroken")
    trainer = Trainer(config(run_dir))
    trainer.train()
    return clockless_logs(run_dir), weights(trainer)


def test_stopped_and_resumed_run_equals_the_unbroken_one(tmp_path, unbroken):
    expected_logs, expected_weights = unbroken
    run_dir = tmp_path / "stopped"
    # before the seed frames end; mid-episode between the sessions; at an episode's end, before the second
    # session; and just after that session and its forced CER reset
    stops = [520, 1480, 2000, 2008]
    for i, frame in enumerate(stops):
        trainer = StopAt(config(run_dir, f"resume={str(i > 0).lower()}"))
        trainer.stop_frame = frame
        with pytest.raises(RunStopped):
            trainer.train()
        assert trainer.frame == frame
    trainer = Trainer(config(run_dir, "resume=true"))
    trainer.train()

    got = clockless_logs(run_dir)
    assert [int(r["frame"]) for r in got["feedback.csv"]] == [1000, 2000]
    assert [int(r["reset"]) for r in got["feedback.csv"]] == [0, 1]
    for name, expected in expected_logs.items():
        assert got[name] == expected, name
    final = weights(trainer)
    assert final.keys() == expected_weights.keys()
    for name, value in final.items():
        assert torch.equal(value, expected_weights[name]), name


def test_the_resumed_episode_is_the_interrupted_one(tmp_path):
    """The replayed simulator gives the frame the agent saw next in the unbroken run, not a new episode."""
    run_dir = tmp_path / "run"
    trainer = StopAt(config(run_dir, "num_train_frames=800", "num_eval_episodes=0", method="drqv2"))
    trainer.stop_frame = 400  # step 50 of a 125-step episode
    with pytest.raises(RunStopped):
        trainer.train()
    env, replay = trainer.train_env, trainer.replay
    resumed = Trainer(config(run_dir, "num_train_frames=800", "num_eval_episodes=0", "resume=true",
                               method="drqv2"))
    time_step = resumed.open_episode.carry_on_or_begin(resumed.frame)
    assert not time_step.first() and resumed.open_episode.stats.length == 50
    assert np.array_equal(time_step.observation, replay.observations(np.array(replay.total - 1)))
    action = np.full(env.action_spec().shape, 0.3, np.float32)
    assert np.array_equal(resumed.train_env.step(action).observation, env.step(action).observation)


def test_a_log_resumed_with_new_columns_keeps_its_header(tmp_path):
    """A run resumed by a version that logs more columns appends rows under the file's own header."""
    import csv

    from drq_pref.foundations.files import CSVLog
    from drq_pref.foundations.folder import Folder

    path, folder = tmp_path / "feedback.csv", Folder.open(tmp_path)
    old = CSVLog(folder, "feedback.csv", ["frame", "reward_acc"])
    old.write({"frame": 1000, "reward_acc": 0.9})
    old.close()
    new = CSVLog(folder, "feedback.csv", ["frame", "reward_acc", "pseudo_label_share"])
    new.write({"frame": 2000, "reward_acc": 0.95, "pseudo_label_share": 0.3})
    new.truncate_after(2000)
    new.close()
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    assert rows == [["frame", "reward_acc"], ["1000", "0.9"], ["2000", "0.95"]]



def stopped_and_resumed(run_dir, stop_frame, *extra):
    """A run with `extra` settings stopped at `stop_frame` and resumed to its end: (its logs, the resumed trainer)."""
    trainer = StopAt(config(run_dir, *extra))
    trainer.stop_frame = stop_frame
    with pytest.raises(RunStopped):
        trainer.train()
    trainer = Trainer(config(run_dir, "resume=true", *extra))
    trainer.train()
    return clockless_logs(run_dir), trainer


def assert_same_run(got_logs, trainer, unbroken):
    expected_logs, expected_weights = unbroken
    for name, expected in expected_logs.items():
        assert got_logs[name] == expected, name
    final = weights(trainer)
    assert all(torch.equal(final[k], expected_weights[k]) for k in expected_weights)


def test_metrics_read_every_few_updates_change_nothing(tmp_path, unbroken):
    """Update metrics read in batches of 7 (as on a GPU) instead of after each update: the guard, CER's Q_max
    (feedback.csv's q_max and its resets) and the episode means (train.csv) see the same values in the same order,
    so the logs and weights equal the unbroken run's, through a stop and resume as well."""
    logs, trainer = stopped_and_resumed(tmp_path / "batched", 1480, "metrics_every_updates=7")
    assert trainer.pending.every == 7
    assert_same_run(logs, trainer, unbroken)


def test_replay_on_the_device_trains_the_same_run(tmp_path, unbroken):
    """replay_device=device (the GPU path; here its tensors live on the CPU): batches gathered from the mirror,
    relabelled rewards copied to it, a resume refilling it: the same logs and weights as the host buffer's run."""
    logs, trainer = stopped_and_resumed(tmp_path / "mirrored", 2000, "replay_device=device")
    assert trainer.replay.mirror is not None
    assert_same_run(logs, trainer, unbroken)


def test_a_warmed_up_run_trains_the_same_run(tmp_path, unbroken):
    """warm_up=true (drq-pref-wallclock's): a twin agent's update, a twin ensemble's reward epoch and relabel on
    blank windows mirrored as the run's replay is, a rendered frame, all before the clock; every random generator
    put back, so the logs and weights equal the unbroken run's, and run_info.json says how long it took."""
    import json

    trainer = Trainer(config(tmp_path / "warm", "warm_up=true", "replay_device=device"))
    trainer.train()
    assert json.loads((tmp_path / "warm" / "run_info.json").read_text())["warm_up_s"] > 0
    assert_same_run(clockless_logs(tmp_path / "warm"), trainer, unbroken)


def test_an_older_checkpoint_is_migrated_on_reading_and_a_newer_one_refused(tmp_path):
    """A format-1 checkpoint (before meta.json carried its format) is read as this version writes one: a part's
    old name, a part it lacked, a key its state lacked; one missing a part a run has fails in one line; one of a
    format newer than this version reads is refused."""
    import json

    from drq_pref.foundations.errors import DrqPrefError
    from drq_pref.run.checkpoint_format import FORMAT
    from drq_pref.run.run_state import RunState, StatePart

    old = RunState(tmp_path, False, {"task_name": "t"}, 10)
    old.register("feedback", StatePart(lambda: {"labels": 4, "teacher_rng": 7}, None))
    old.register("agent", StatePart(lambda: {"w": 1}, None))
    old.prepare(False)
    old.save(3, {"step": 1})
    old.release()
    meta_file = tmp_path / "checkpoint" / "meta.json"
    meta = json.loads(meta_file.read_text())
    assert meta.pop("format") == FORMAT
    meta_file.write_text(json.dumps(meta))  # as format 1 wrote it
    got = {}
    new = RunState(tmp_path, True, {"task_name": "t"}, 10)
    new.register("agent", StatePart(None, lambda s: got.update(agent=s)))
    new.register("reward_source", StatePart(None, lambda s: got.update(source=s)))
    new.register("guard", StatePart(None, lambda s: got.update(guard=s)))
    assert new.restore()["frame"] == 3 and new.last_frame == 3
    assert got == {"agent": {"w": 1}, "guard": {"poor_sessions": 0, "active": []},
                   "source": {"labels": 4, "teacher": {"rng": 7}, "unlabeled": None, "cer": None, "sampler": None,
                              "learner": None, "pretrained": True}}
    strict = RunState(tmp_path, True, {"task_name": "t"}, 10)
    strict.register("critic", StatePart(None, lambda s: None))
    with pytest.raises(DrqPrefError, match="does not fit this run"):
        strict.restore()
    with pytest.raises(DrqPrefError, match="checkpoint has task_name='t' but the config says 'u'"):
        RunState(tmp_path, True, {"task_name": "u"}, 10)
    torch.save({"agent": {"w": 1}, "rng": {"cuda": 5}}, tmp_path / "checkpoint" / "state.pt")  # not a GPU's list
    with pytest.raises(DrqPrefError, match="format 1\\) does not migrate to format .*TypeError"):
        RunState(tmp_path, True, {"task_name": "t"}, 10)
    meta_file.write_text(json.dumps({**meta, "format": FORMAT + 1}))
    with pytest.raises(DrqPrefError, match=f"is of format {FORMAT + 1}; this version of drq_pref reads formats 1"):
        RunState(tmp_path, True, {"task_name": "t"}, 10)


def test_a_row_with_an_undeclared_column_is_refused(tmp_path):
    """The declared fields are the one list of a log's columns: a misspelt key fails instead of vanishing."""
    from drq_pref.foundations.files import CSVLog
    from drq_pref.foundations.folder import Folder

    log = CSVLog(Folder.open(tmp_path), "eval.csv", ["frame", "episode_return"])
    log.write({"frame": 1, "episode_return": 2.0})
    with pytest.raises(KeyError, match="episode_retrun"):
        log.write({"frame": 2, "episode_retrun": 3.0})
    log.close()
    assert (tmp_path / "eval.csv").read_text().splitlines() == ["frame,episode_return", "1,2.0"]


class StopInEval(Trainer):
    """Sends itself SIGTERM after the first episode of the evaluation at `stop_frame`."""

    stop_frame = -1

    def evaluate(self, stoppable=False):
        detail = self.timer.detail

        def on_detail(text):  # said as each episode begins, just before the evaluation asks whether to stop
            if self.frame == self.stop_frame and text.startswith("episode 2 "):
                os.kill(os.getpid(), signal.SIGTERM)
            detail(text)

        self.timer.detail = on_detail
        try:
            return super().evaluate(stoppable)
        finally:
            self.timer.detail = detail


def test_a_stop_during_an_evaluation_abandons_it_and_the_resume_plays_it_whole(tmp_path):
    """Evaluations on a CPU at paper quality outlast a scheduler's grace period: a stop between two of its
    episodes ends the run at once, and the resumed run plays that evaluation again from its first episode, so
    its logs and weights equal the unbroken run's."""
    # the evaluation at 1496 follows that step's feedback session: the checkpoint holds the session, and its
    # feedback.csv row stays
    extra = ["num_eval_episodes=2", "num_train_frames=1600", "eval_every_frames=1496", "feedback.every_frames=496",
             "cer.enabled=false"]  # a quicker run (no raised replay ratio), the same stop
    unbroken = Trainer(config(tmp_path / "unbroken", *extra))
    unbroken.train()
    run_dir = tmp_path / "stopped"
    trainer = StopInEval(config(run_dir, *extra))
    trainer.stop_frame = 1496
    with pytest.raises(RunStopped):
        trainer.train()
    logs = clockless_logs(run_dir)
    assert trainer.frame == 1496 and [r["frame"] for r in logs["eval.csv"]] == ["0"]
    assert [r["frame"] for r in logs["feedback.csv"]] == ["1000", "1496"]
    resumed = Trainer(config(run_dir, *extra, "resume=true"))
    resumed.train()
    assert clockless_logs(run_dir) == clockless_logs(tmp_path / "unbroken")
    expected = weights(unbroken)
    for name, value in weights(resumed).items():
        assert torch.equal(value, expected[name]), name


def test_a_format_1_checkpoint_declaring_more_rows_than_it_holds_is_refused_unallocated(tmp_path):
    """A format-1 checkpoint whose replay state declares 3e8 rows over 1,000 held (a few hundred KB that allocated
    4.9 GB of row indices, then an IndexError): the counts are held to the rows its arrays hold before anything is
    allocated from them, as a resume and as an export read it, in one line."""
    import json
    import tracemalloc

    from drq_pref.foundations.errors import DrqPrefError
    from drq_pref.run import checkpoint
    from drq_pref.run.checkpoint_format import columns_of, replay_arrays
    from drq_pref.run.run_state import RunState, StatePart

    rows, declared = 1000, 300_000_000
    replay = {"capacity": declared, "total": declared, "committed": declared, "scene_starts": []}
    columns = {"step_in_episode": np.arange(rows) % 100, "rewards": np.zeros(rows, np.float32)}  # format 1: no _last
    old = RunState(tmp_path, False, {"task_name": "t"}, 10)
    old.prepare(False)
    old.register("replay", StatePart(lambda: (replay, columns), None), arrays=True)
    old.save(3, {"step": 1})
    old.release()
    meta_file = tmp_path / "checkpoint" / "meta.json"
    meta = json.loads(meta_file.read_text())
    meta.pop("format")
    meta_file.write_text(json.dumps(meta))  # as format 1 wrote it
    pattern = "says capacity 300,000,000 and total 300,000,000, but its step_in_episode holds 1,000 rows"
    tracemalloc.start()
    try:
        with pytest.raises(DrqPrefError, match=f"\\(format 1\\) does not migrate .*{pattern}") as resumed:
            checkpoint.load_at(tmp_path / "checkpoint")
        state, arrays, _ = checkpoint.load_at(tmp_path / "checkpoint", arrays=False)
        with pytest.raises(DrqPrefError, match=pattern) as exported:  # the replay's columns read apart (an export)
            replay_arrays(meta, state["replay"], columns_of("replay", {"replay_" + k: v for k, v in columns.items()}),
                          "theirs")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 50e6, peak
    assert "\n" not in str(resumed.value) and "\n" not in str(exported.value)
