"""The wall-clock cost model against hand computations on synthetic unit costs."""
from dataclasses import replace

import pytest

from drq_pref.run.cost_model import Schedule, UnitCosts, project

BASE = dict(frames=100_000, action_repeat=2, seed_frames=4000, update_every=2, eval_every=10_000, eval_episodes=10,
            episode_length=500, capacity=1_000_000)


def test_drqv2_schedule_by_hand():
    s = Schedule(**BASE)
    assert s.steps == 50_000 and s.session_frames() == []
    assert s.updates() == (100_000 - 4000) / 2 / 2  # 24,000
    assert s.evaluations() == 11
    units = UnitCosts(env_step=0.01, act_step=0.002, update=0.1, eval_step=0.005)
    cost = project(units, s)
    assert cost["env"] == pytest.approx(500.0) and cost["act"] == pytest.approx(100.0)
    assert cost["update"] == pytest.approx(2400.0)
    assert cost["eval"] == pytest.approx(11 * 10 * 500 * 0.005)
    assert cost["relabel"] == cost["reward_train"] == cost["reward_inference"] == 0


def test_policer_schedule_by_hand():
    s = Schedule(**BASE, learned=True, every_frames=30_000, max_feedback=40, queries_per_session=10, epochs=20,
                 cer=True, max_replay_ratio=4, reset_rate=1.0)
    assert s.session_frames() == [4000, 34_000, 64_000, 94_000]
    assert s.labels_after() == [10, 20, 30, 40]
    assert s.replay_ratios() == [1.0, 2.0, 3.0, 1.0]  # one reset per session after the first; 1 after the last
    # update steps: 0 before 4k; 30k frames at ratio 1, 2, 3; then 6k frames at 1 — each frame/4 updates
    assert s.updates() == pytest.approx(30_000 / 4 * (1 + 2 + 3) + 6000 / 4)
    assert s.relabelled_transitions() == 2000 + 17_000 + 32_000 + 47_000
    assert s.reward_pair_epochs() == (10 + 20 + 30 + 40) * 20
    assert s.expected_resets() == 3.0
    cost = project(UnitCosts(relabel_transition=1e-3, reward_pair_epoch=0.01, reset=2.0, sampling_session=5.0,
                             inference_step=1e-4), s)
    assert cost["relabel"] == pytest.approx(98.0) and cost["reward_train"] == pytest.approx(20.0)
    assert cost["reset"] == 6.0 and cost["sampling"] == 20.0 and cost["reward_inference"] == pytest.approx(5.0)
    # reward training that stopped early after a quarter of its epochs in the short run: a quarter of the pairs' cost
    early = replace(s, epoch_fraction=0.25)
    assert early.reward_pair_epochs() == (10 + 20 + 30 + 40) * 20 * 0.25
    assert project(UnitCosts(reward_pair_epoch=0.01), early)["reward_train"] == pytest.approx(5.0)


def test_budget_that_ends_before_the_feedback_keeps_the_raised_ratio():
    s = Schedule(**BASE | {"frames": 40_000}, learned=True, every_frames=30_000, max_feedback=200, queries_per_session=10,
                 cer=True, max_replay_ratio=4, reset_rate=1.0)
    assert s.session_frames() == [4000, 34_000] and s.replay_ratios() == [1.0, 2.0]


def test_official_order_retrains_and_relabels_at_each_expected_reset_and_the_first_session_bursts():
    s = Schedule(**BASE, learned=True, every_frames=30_000, max_feedback=40, queries_per_session=10, epochs=20,
                 cer=True, max_replay_ratio=4, reset_rate=0.5, retrain=True, first_session_updates=100)
    assert s.retrains() == [0.0, 0.5, 0.5, 0.5]  # never a reset at the first session
    assert s.reward_pair_epochs() == (10 + 1.5 * (20 + 30 + 40)) * 20
    fresh_heads_slower = replace(s, epoch_fraction=0.25, retrain_fraction=0.5)
    assert fresh_heads_slower.reward_pair_epochs() == pytest.approx((10 + 20 + 30 + 40) * 20 * 0.25
                                                                    + 0.5 * (20 + 30 + 40) * 20 * 0.5)
    assert s.relabelled_transitions() == 2000 + 1.5 * (17_000 + 32_000 + 47_000)
    plain = replace(s, retrain=False, first_session_updates=0)
    assert plain.reward_pair_epochs() == (10 + 20 + 30 + 40) * 20
    assert s.updates() == plain.updates() + 99  # the burst replaces that step's one update
    odd = replace(s, seed_frames=4002)  # the first session falls on a step without an update: nothing replaced
    assert odd.updates() == replace(odd, first_session_updates=0).updates() + 100


def test_surf_minibatches_carry_a_fixed_unlabelled_slice():
    s = Schedule(**BASE, learned=True, every_frames=30_000, max_feedback=40, queries_per_session=10, epochs=20,
                 batch_size=16, unlabeled_batch=16)
    assert [s.pairs_per_epoch(n) for n in (10, 16, 17, 40)] == [26, 32, 49, 88]
    assert s.reward_pair_epochs() == (26 + 20 + 16 * 2 + 30 + 16 * 2 + 40 + 16 * 3) * 20


@pytest.fixture(scope="module")
def timed_runs(tmp_path_factory):
    """Tiny drqv2 runs (cartpole, 1000-frame episodes, seed frames to 1000, 2500 frames): warmed up or not."""
    from tiny_runs import TINY

    from drq_pref.run.compose import compose
    from drq_pref.run.trainer import Trainer

    runs = {}
    for warm in (True, False):
        run_dir = tmp_path_factory.mktemp(f"warm_{warm}")
        Trainer(compose([*TINY, "method=drqv2", f"run_dir={run_dir}", "checkpoint_every_frames=0",
                         f"warm_up={str(warm).lower()}"], check=False)).train()
        runs[warm] = run_dir
    return runs


def steady_by_hand(run_dir, from_frame):
    from drq_pref.foundations.files import read_rows

    rows = read_rows(run_dir / "timing.csv")
    first, last = next(r for r in rows if int(r["frame"]) == from_frame), rows[-1]
    d = lambda key: float(last[key]) - float(first[key])  # noqa: E731
    return d, int(last["step"]) - int(first["step"]), int(last["updates"]) - int(first["updates"])


@pytest.mark.parametrize("warm, from_frame", [(True, 1000), (False, 2000)])
def test_per_step_units_come_from_the_steady_window(timed_runs, warm, from_frame):
    """Not the seed frames (no update), nor, without a warm-up, the first row that ran updates (their one-time
    costs): the difference of the last timing row and the window's first, divided by the steps and updates
    between them."""
    from drq_pref.run.cost_model import measure

    run = measure(timed_runs[warm], full_frames=100_000)
    d, steps, updates = steady_by_hand(timed_runs[warm], from_frame)
    assert run.window[0] == from_frame and run.window[1] >= 2500 and run.warmed_up is warm and updates > 0
    assert run.units.env_step == pytest.approx(d("env_s") / steps)
    assert run.units.act_step == pytest.approx(d("act_s") / steps)
    assert run.units.update == pytest.approx(d("update_s") / updates)
    assert run.counts["update"] >= updates  # the counts stay the whole run's


@pytest.mark.parametrize("excess, seed_act", [(0.1, "0"), (100.0, "0"), (0.1, None), (100.0, None)])
def test_on_a_gpu_the_actions_wait_moves_to_the_update_and_the_loop_costs_what_it_cost(timed_runs, tmp_path,
                                                                                        excess, seed_act):
    """A record as a GPU run writes it: update_device_s above the host's update_s. The next action waited for what
    was left of the kernels, at most what it took beyond its own cost (the seed rows', where nothing is queued; the
    rest ran beside the env step): that much moves from act to update, and env + act + update over the steady rows
    stays what the loop measured, however large the device time (no double count)."""
    import json
    import shutil

    from drq_pref.foundations.files import read_rows
    from drq_pref.run.cost_model import measure

    run_dir = tmp_path / "gpu"
    shutil.copytree(timed_runs[True], run_dir)
    info = json.loads((run_dir / "run_info.json").read_text())
    (run_dir / "run_info.json").write_text(json.dumps({**info, "device": "cuda:0"}))
    rows = read_rows(run_dir / "timing.csv")
    window = next(r for r in rows if r["frame"] == "1000")
    if seed_act is not None:
        window["act_s"] = seed_act  # the actions' own cost taken as nothing: all of act could be a wait
    rows[-1]["update_device_s"] = str(float(rows[-1]["update_s"]) + excess)
    with open(run_dir / "timing.csv", "w") as f:
        f.write(",".join(rows[0]) + "\n" + "".join(",".join(r.values()) + "\n" for r in rows))
    d, steps, updates = steady_by_hand(run_dir, 1000)
    own = float(window["act_s"]) / int(window["step"]) * steps
    waited = min(excess, max(d("act_s") - own, 0.0))
    gpu = measure(run_dir, 100_000)
    assert gpu.units.update == pytest.approx((d("update_s") + waited) / updates)
    assert gpu.units.act_step == pytest.approx((d("act_s") - waited) / steps)
    assert gpu.units.act_step * steps + gpu.units.update * updates == pytest.approx(d("act_s") + d("update_s"))
    if seed_act is not None:
        assert waited == (excess if excess < d("act_s") else d("act_s"))


def test_a_reset_rate_from_under_two_sessions_is_marked_assumed(timed_runs):
    from drq_pref.run.cost_model import measure

    assert not measure(timed_runs[True], 100_000).reset_rate_assumed  # drqv2: no CER at all


def test_pebble_with_unsupervised_pretraining_by_hand():
    """10,000 unsupervised frames: an update every step strictly between the seed steps and the transition, billed
    at the phase's own unit (an update's when unmeasured); sessions counted from seed + unsup."""
    s = Schedule(**BASE, learned=True, every_frames=30_000, max_feedback=40, queries_per_session=10, epochs=20,
                 first_session_updates=100, unsup_frames=10_000)
    assert s.session_frames() == [14_000, 44_000, 74_000]
    assert s.unsupervised_updates() == 10_000 // 2 - 1  # steps 2001..6999
    # DrQ-v2's updates from the transition on (every 2 steps), the burst in place of the transition step's own
    assert s.updates() == (100_000 - 14_000) / 2 / 2 + 100 - 1
    cost = project(UnitCosts(update=0.1, unsup_update=0.15), s)
    assert cost["unsupervised"] == pytest.approx(4999 * 0.15)
    assert project(UnitCosts(update=0.1), s)["unsupervised"] == pytest.approx(4999 * 0.1)
    assert project(UnitCosts(update=0.1), Schedule(**BASE))["unsupervised"] == 0
