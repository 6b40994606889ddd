"""Guarded training: a NaN, a critic past the reward bound or a stuck reward model is logged and trained on
(the default, as the official code trains on), or stops, or rolls back."""
import json
import math
import os
import re
import sys

import pytest
from cli_helpers import one_line_error, rows, run
from tiny_runs import TINY_CLI as TINY

from drq_pref.run.guards import DivergenceGuard, Diverged

GOOD = {"critic_loss": 0.3, "actor_loss": -2.0, "actor_q": 12.0, "batch_reward": 0.1}


@pytest.mark.parametrize("bad, pattern", [
    ({"critic_loss": math.nan}, "critic_loss is nan"),
    ({"actor_loss": math.inf}, "actor_loss is inf"),
    ({"actor_q": 151.0}, r"mean Q 151 is past the reward bound 150"),
    ({"actor_q": -151.0}, r"mean Q -151 is past"),
])
def test_update_guard(bad, pattern):
    guard = DivergenceGuard(q_bound=150.0, min_reward_acc=0.5, reward_patience=2)
    guard.check_update(GOOD, frame=10)
    guard.check_update(GOOD | {"actor_q": 149.0}, frame=10)
    with pytest.raises(Diverged, match=pattern) as caught:
        guard.check_update(GOOD | bad, frame=1234)
    assert caught.value.frame == 1234 and str(caught.value).startswith("training diverged at frame 1234: ")


def test_train_on_notices_a_symptom_once_while_it_lasts():
    seen = []
    guard = DivergenceGuard(q_bound=150.0, min_reward_acc=0.5, reward_patience=2, notice=seen.append)
    for q in (12.0, 151.0, 160.0, math.nan, 12.0, 170.0):
        guard.check_update(GOOD | {"actor_q": q}, frame=int(q) if math.isfinite(q) else 0)
    assert [str(e) for e in seen] == ["training diverged at frame 151: mean Q 151 is past the reward bound 150",
                                      "training diverged at frame 0: actor_q is nan",
                                      "training diverged at frame 170: mean Q 170 is past the reward bound 150"]
    for accuracy in (0.4, 0.3, 0.2, 0.9, 0.1, 0.1):
        guard.check_reward(accuracy, True, 1)
    assert [e.reason.startswith("the reward model has stopped") for e in seen[3:]] == [True, True]
    restored = DivergenceGuard(150.0, 0.5, 2, notice=seen.append)
    restored.load_state_dict(guard.state_dict())  # a resume under way of a symptom does not log it again
    restored.check_update(GOOD | {"actor_q": 170.0}, frame=9)
    assert len(seen) == 5


def test_reward_guard_needs_poor_sessions_in_a_row():
    guard = DivergenceGuard(q_bound=100.0, min_reward_acc=0.5, reward_patience=2)
    guard.check_reward(0.4, True, 100)
    guard.check_reward(0.9, True, 200)  # a good session resets the count
    guard.check_reward(math.nan, True, 300)  # nothing labelled: neither good nor poor
    guard.check_reward(0.5, True, 400)
    with pytest.raises(Diverged, match="stopped learning .*2 sessions"):
        guard.check_reward(0.3, True, 500)
    with pytest.raises(Diverged, match="weights are no longer finite"):
        DivergenceGuard(100.0, 0.5, 2).check_reward(0.9, False, 600)


def test_divergence_stops_the_run_in_one_line_and_logs_it(tmp_path, train_cmd):
    frames = []
    for every in (1, 5):  # metrics read after each update, or five at a time as on a GPU: the same frame
        run_dir = tmp_path / f"run_{every}"
        out = run(train_cmd, *TINY, "num_train_frames=2000", f"run_dir={run_dir}", "guard.q_margin=1e-6",
                  f"metrics_every_updates={every}", "on_divergence=stop")
        one_line_error(out, r"training diverged at frame 10\d\d: mean Q .* is past the reward bound .*; stopped "
                            r"\(on_divergence=stop\); the last checkpoint \(frame 1000\) is kept")
        log = rows(run_dir / "divergence.csv")
        assert len(log) == 1 and log[0]["action"] == "stop" and int(log[0]["frame"]) >= 1000
        assert json.loads((run_dir / "checkpoint" / "meta.json").read_text())["frame"] == 1000
        frames.append(log[0]["frame"])
    assert frames[0] == frames[1]


def test_rollback_retries_from_the_checkpoint_then_gives_up(tmp_path, train_cmd):
    run_dir = tmp_path / "run"
    out = run(train_cmd, *TINY, "num_train_frames=2000", f"run_dir={run_dir}", "guard.q_margin=1e-6",
              "on_divergence=rollback", "guard.max_rollbacks=2")
    one_line_error(out, r"training diverged at frame 10\d\d: .*; stopped after 2 rollbacks "
                        r"\(on_divergence=rollback\); the last checkpoint \(frame 1000\) is kept")
    assert [r["action"] for r in rows(run_dir / "divergence.csv")] == ["rollback", "rollback", "stop"]
    train = [int(r["frame"]) for r in rows(run_dir / "train.csv")]
    assert train == [1000]  # the rolled-back steps left no rows behind


def test_train_on_logs_warns_once_and_trains_to_the_end(tmp_path, train_cmd):
    """The default: the event in divergence.csv, one warning line, and the whole curve."""
    run_dir = tmp_path / "run"
    out = run(train_cmd, *TINY, "num_train_frames=2000", f"run_dir={run_dir}", "guard.q_margin=1e-6")
    assert out.returncode == 0, out.stderr[-2000:]
    warnings = [line for line in out.stderr.splitlines() if "diverged" in line]
    assert len(warnings) == 1 and re.match(r"drq-pref-train: warning: training diverged at frame 10\d\d: mean Q .* "
                                           r"training on \(on_divergence=train_on", warnings[0])
    log = rows(run_dir / "divergence.csv")
    assert len(log) == 1 and log[0]["action"] == "train_on"  # the symptom lasted: logged as it began
    assert [int(r["frame"]) for r in rows(run_dir / "eval.csv")] == [0, 1000, 2000]


def poison(trainer, when):
    """The trainer's updates at the frames `when` picks measure a NaN critic loss."""
    update = trainer.agent.update_on_device

    def poisoned(batch, step):
        metrics = update(batch, step)
        if when(trainer.frame):
            metrics["critic_loss"] = metrics["critic_loss"] * float("nan")
        return metrics

    trainer.agent.update_on_device = poisoned


@pytest.mark.parametrize("policy", ["stop", "train_on"])
def test_a_divergence_in_the_last_metrics_read_is_handled_like_any_other(root, tmp_path, policy):
    """Metrics read 32 updates at a time: a run's last updates are first read after the loop. A NaN there is
    the policy's event (a line, a divergence.csv row), never a traceback from the final checkpoint."""
    from drq_pref.run.compose import compose

    from drq_pref.foundations.errors import DrqPrefError
    from drq_pref.run.trainer import Trainer

    cfg = compose([*TINY, "action_repeat=8", "num_train_frames=1400", "num_eval_episodes=0",
                   "metrics_every_updates=32", f"on_divergence={policy}", f"run_dir={tmp_path / policy}"])
    trainer = Trainer(cfg)
    last = cfg.num_train_frames - cfg.action_repeat * cfg.update_every_steps
    poison(trainer, lambda frame: frame >= last)  # the run's last update measures a NaN loss
    if policy == "stop":
        with pytest.raises(DrqPrefError, match=r"training diverged at frame 13\d\d: critic_loss is nan; stopped"):
            trainer.train()
    else:
        trainer.train()
        assert json.loads((tmp_path / policy / "checkpoint" / "meta.json").read_text())["frame"] == 1400
    log = rows(tmp_path / policy / "divergence.csv")
    assert [(r["action"], r["reason"]) for r in log] == [(policy, "critic_loss is nan")]


@pytest.mark.parametrize("policy", ["stop", "train_on"])
def test_no_evaluation_is_played_over_unread_diverged_updates(root, tmp_path, policy):
    """An evaluation due mid-episode reads the pending metrics first, inside the guard: a NaN just before it stops
    the run before the evaluation (so a stop during that evaluation finds nothing left to check in its checkpoint).
    checkpoint_every_frames=0 (device checks, benchmarks) writes no checkpoint at all, not even at the end."""
    from drq_pref.run.compose import compose

    from drq_pref.foundations.errors import DrqPrefError
    from drq_pref.run.trainer import Trainer

    run_dir = tmp_path / policy
    cfg = compose([*TINY, "action_repeat=8", "num_train_frames=1600", "eval_every_frames=1400",
                   "metrics_every_updates=32", f"on_divergence={policy}", f"run_dir={run_dir}",
                   f"checkpoint_every_frames={1000 if policy == 'stop' else 0}"])
    trainer = Trainer(cfg)
    # 1000 < frame < 1400: fewer updates than one metrics read; the episode ends at 2000
    poison(trainer, lambda frame: 1300 <= frame < 1400)
    if policy == "stop":
        with pytest.raises(DrqPrefError, match=r"training diverged at frame 13\d\d: critic_loss is nan; stopped"):
            trainer.train()
        assert [int(r["frame"]) for r in rows(run_dir / "eval.csv")] == [0]
    else:
        trainer.train()
        assert [int(r["frame"]) for r in rows(run_dir / "eval.csv")] == [0, 1400, 1600]
        assert not (run_dir / "checkpoint").exists() and not (run_dir / "checkpoint.old").exists()
    assert [r["action"] for r in rows(run_dir / "divergence.csv")] == [policy]


POLICY_GOES_NAN = '''"""drq-pref-train, whose policy acts NaN in training from agent step {step} on: MuJoCo flags
the control and dm_control raises its own PhysicsError, as it does under a diverged policy."""
import numpy as np

from drq_pref.cli.train import main
from drq_pref.rl.agent import DrQV2Agent

act = DrQV2Agent.act


def diverged_act(self, obs, step, eval_mode):
    action = act(self, obs, step, eval_mode)
    return action * np.nan if step >= {step} and not eval_mode else action


DrQV2Agent.act = diverged_act
main()
'''


def test_a_diverged_simulator_ends_in_one_line_and_keeps_the_last_checkpoint(tmp_path, train_cmd):
    """A real PhysicsError mid-run (a policy gone NaN): one line that says where and why, exit 2, the checkpoint
    from before it untouched (nothing written from the diverged state), and the run resumes from there."""
    run_dir = tmp_path / "run"
    args = [*TINY, f"run_dir={run_dir}", "num_eval_episodes=0"]
    out = run(train_cmd, *args, "num_train_frames=500")  # mid-episode, within the seed frames: quick
    assert out.returncode == 0, out.stderr[-2000:]
    saved = {p.name: p.read_bytes() for p in (run_dir / "checkpoint").iterdir()}
    (tmp_path / "policy_goes_nan.py").write_text(POLICY_GOES_NAN.format(step=150))  # frame 600
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(tmp_path), os.environ.get("PYTHONPATH")]))}
    out = run([sys.executable, "-m", "policy_goes_nan"], *args, "num_train_frames=1000", "resume=true", env=env)
    one_line_error(out, r"training diverged at frame 600: the simulator diverged \(.*mjWARN_BADCTRL\) on a "
                        r"non-finite action \[nan\]: the policy has diverged; stopped: the simulator cannot step on "
                        r"\(on_divergence=train_on\); the last checkpoint \(frame 500\) is kept: resume=true goes "
                        r"on from it")
    assert {p.name: p.read_bytes() for p in (run_dir / "checkpoint").iterdir()} == saved
    assert [(r["frame"], r["action"]) for r in rows(run_dir / "divergence.csv")] == [("600", "stop")]
    out = run(train_cmd, *args, "num_train_frames=700", "resume=true")  # from that checkpoint, past the frame
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads((run_dir / "checkpoint" / "meta.json").read_text())["frame"] == 700
