"""Your own parts at preference learning's seams, by import path: a sampler, a teacher, a reward learner and a
reset rule defined outside the package (tests/own_parts.py) train a real run that, stopped and resumed, writes
the logs of the same run unbroken and ends with the same state in each part; each way of naming one wrongly is
one line from drq-pref-train."""
import os
from pathlib import Path

import forked_cli
import pytest
from _run_logs import clockless_logs
from cli_helpers import one_line_error
from tiny_runs import TINY
from tiny_runs import StopAt

from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.preemption import RunStopped
from drq_pref.human.teacher import HumanTeacher
from drq_pref.preference.cer import CER, ResetRule
from drq_pref.preference.parts import missing_members
from drq_pref.preference.reward_learning import BradleyTerry, RewardLearner
from drq_pref.preference.samplers import SAMPLERS, Sampler
from drq_pref.preference.teachers import ScriptedTeacher, Teacher
from drq_pref.run.compose import compose
from drq_pref.run.settings import validate
from drq_pref.run.trainer import Trainer

OWN = ["method=pebble", "sampler.name=own_parts:CountingSampler", "teacher.name=own_parts:TrueRewardTeacher",
       "reward.learner=own_parts:CountingLearner", "cer.enabled=true", "cer.rule=own_parts:EverySessionReset",
       "deterministic=true", "num_eval_episodes=0", "num_train_frames=2100"]


def config(run_dir, *extra):
    return compose([*TINY, *OWN, f"run_dir={run_dir}", *extra], check=False)


def part_states(trainer):
    feedback = trainer.source.feedback
    parts = {"sampler": feedback.query_sampler, "teacher": feedback.teacher, "learner": feedback.learner,
             "rule": feedback.cer}
    return {name: part.state_dict() for name, part in parts.items()}


def test_the_built_ins_and_the_human_teacher_satisfy_their_protocols():
    assert all(isinstance(f, Sampler) for f in SAMPLERS.values())
    assert isinstance(ScriptedTeacher.preset("oracle"), Teacher) and missing_members(Teacher, HumanTeacher) == []
    assert isinstance(BradleyTerry(None, 0), RewardLearner)
    assert isinstance(CER(25, 5.0, 0.9, 4), ResetRule)


def test_a_part_that_holds_something_is_closed_when_done_with(tmp_path):
    """The settings' check builds each part once to hold it against its Protocol and lets go of it again; a run
    closes its own parts as it closes."""
    import own_parts

    cfg = config(tmp_path / "run", "sampler.name=own_parts:HoldingSampler")
    validate(cfg)
    assert own_parts.HoldingSampler.HELD == []
    trainer = Trainer(cfg)
    assert own_parts.HoldingSampler.HELD == [trainer.source.feedback.query_sampler]
    trainer.close()
    assert own_parts.HoldingSampler.HELD == []


def test_cer_rule_is_read_only_with_cer(tmp_path):
    validate(config(tmp_path, "cer.enabled=false", "cer.rule=always"))
    with pytest.raises(DrqPrefError, match="unknown cer.rule 'always'"):
        validate(config(tmp_path, "cer.rule=always"))


def test_own_parts_train_a_run_that_resumes_exactly(tmp_path):
    unbroken = Trainer(config(tmp_path / "unbroken"))
    unbroken.train()
    expected = part_states(unbroken)
    assert expected["sampler"] == {"sessions": 2} and expected["learner"] == {"trained": 3}  # and once after a reset
    assert expected["rule"]["resets"] == 1

    stopped = StopAt(config(tmp_path / "stopped"))
    stopped.stop_frame = 1480  # between the sessions, mid-episode
    with pytest.raises(RunStopped):
        stopped.train()
    resumed = Trainer(config(tmp_path / "stopped", "resume=true"))
    resumed.train()

    got, want = clockless_logs(tmp_path / "stopped"), clockless_logs(tmp_path / "unbroken")
    assert [r["sampler"] for r in got["feedback.csv"]] == ["own_parts:CountingSampler"] * 2
    assert [int(r["reset"]) for r in got["feedback.csv"]] == [0, 1]
    for name, rows in want.items():
        assert got[name] == rows, name
    assert part_states(resumed) == expected


@pytest.mark.parametrize("args, pattern", [
    (["method=pebble", "sampler.name=nowhere.at_all:Sampler"],
     r"sampler.name='nowhere.at_all:Sampler': cannot import module 'nowhere.at_all' \(ModuleNotFoundError.*PYTHONPATH"),
    (["method=pebble", "reward.learner=own_parts:Nobody"],
     r"reward.learner='own_parts:Nobody': cannot import 'Nobody' from module 'own_parts': it has no 'Nobody'"),
    (["method=pebble", "sampler.name=own_parts:NOT_A_FACTORY"], r"'NOT_A_FACTORY' in module 'own_parts' is a \w+, not a callable that builds the part"),
    (["method=pebble", "sampler.name=own_parts:Boom"],
     r"sampler.name='own_parts:Boom': building it as own_parts:Boom\(settings, seed\) raised ValueError: no such mode"),
    (["method=pebble", "teacher.name=own_parts:Mute"],
     r"teacher.name='own_parts:Mute' builds a Mute, which is no Teacher: it lacks waits_for_people, answer$"),
    (["method=policer", "cer.rule=own_parts:CountingSampler"],
     r"cer.rule=.* is no ResetRule: it lacks q_max, replay_ratio"),
    (["method=pebble", "reward.learner=maximum_likelihood"],
     r"unknown reward.learner 'maximum_likelihood': choose one of bradley_terry, or your own as reward.learner=module"),
    (["method=policer", "cer.rule=always"], r"unknown cer.rule 'always': choose one of cer, or your own"),
    (["method=pebble", "teacher.name=perfect"],
     r"unknown teacher 'perfect': choose one of oracle, .*, equal, human, or"),
])
def test_a_part_named_wrongly_is_one_line(tmp_path, train_cmd, args, pattern):
    # the console script's sys.path does not hold the working directory: your own parts' folder goes on PYTHONPATH
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).resolve().parents[1]), os.environ.get("PYTHONPATH", "")])}
    out = forked_cli.run([*train_cmd, "task=cartpole_balance", *args, f"run_dir={tmp_path / 'run'}"],
                         capture_output=True, text=True, timeout=300, env=env)
    one_line_error(out, pattern)
    assert not (tmp_path / "run").exists()  # refused before the run directory is made
