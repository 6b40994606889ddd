"""Guarded training: a NaN, a critic past the reward bound or a stuck reward model stops or rolls back."""
import json
import math

import pytest
from cli_helpers import one_line_error, rows, run
from test_train_cli import TINY

from drq_pref.guards import DivergenceGuard, Diverged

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
                  f"metrics_every_updates={every}")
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
