"""PEBBLE's unsupervised pre-training: the state entropy against a brute-force reference, the official running std
by hand, the intrinsic reward on real frames, the timeline of a tiny run, and an exact resume inside the phase."""
from dataclasses import replace

import numpy as np
import pytest
import torch
from _run_logs import clockless_logs
from tiny_runs import StopAt, config

from drq_pref.envs import make_env
from drq_pref.foundations.preemption import RunStopped
from drq_pref.rl.phases import FEEDBACK, SEED, UNSUPERVISED, FeedbackPlan, Timeline
from drq_pref.rl.settings import UnsupervisedSettings
from drq_pref.rl.unsupervised import OfficialRunningStd, RandomEncoder, StateEntropy, kth_nearest_distance
from drq_pref.run.cost_model import measure
from drq_pref.run.trainer import Trainer

SETTINGS = UnsupervisedSettings()  # the settings' own defaults
UNSUP = ["num_unsup_frames=800"]  # seed frames 1000 at action repeat 8: steps 126..224 pre-train, 225 transition


def official_kth(queries: np.ndarray, recorded: np.ndarray, k: int) -> np.ndarray:
    """The official form: every distance by broadcasting, the k-th smallest of each row."""
    dists = np.linalg.norm(queries[:, None, :] - recorded[None, :, :], axis=-1)
    return np.sort(dists, axis=1)[:, k - 1:k]


def test_the_kth_distance_by_matrix_products_matches_the_broadcast_form():
    rng = np.random.default_rng(0)
    recorded = np.tanh(rng.normal(size=(3000, 50))).astype(np.float32)
    queries = np.concatenate([recorded[:200], np.tanh(rng.normal(size=(56, 50)))]).astype(np.float32)
    got = kth_nearest_distance(torch.as_tensor(queries), torch.as_tensor(recorded), 6).numpy()
    expected = official_kth(queries.astype(np.float64), recorded.astype(np.float64), 6)
    np.testing.assert_allclose(got, expected, rtol=1e-4)


def test_the_kth_distance_is_the_same_across_chunks(monkeypatch):
    import drq_pref.rl.unsupervised as unsupervised

    rng = np.random.default_rng(1)
    recorded, queries = (torch.as_tensor(rng.normal(size=s), dtype=torch.float32) for s in ((700, 8), (9, 8)))
    whole = kth_nearest_distance(queries, recorded, 6)
    monkeypatch.setattr(unsupervised, "KNN_CHUNK", 64)
    torch.testing.assert_close(kth_nearest_distance(queries, recorded, 6), whole)


def test_the_running_std_follows_the_official_rule_by_hand():
    stats = OfficialRunningStd()
    first, second = torch.tensor([[1.0], [3.0]]), torch.tensor([[2.0], [6.0], [10.0]])
    stats.update(first)
    # by hand: mean 0, var 1, count 1e-4; batch mean 2, var 2 (unbiased), n 2
    count, n = 1e-4, 2
    total = count + n
    mean = 0 + (2 - 0) + n / total  # the official line: mean + delta + n / total
    var = (1 * count + 2 * n + (2 - 0) ** 2 * count * n / total) / total
    assert stats.mean.item() == pytest.approx(mean) and stats.var.item() == pytest.approx(var)
    stats.update(second)
    delta, n2 = 6 - mean, 3
    total2 = total + n2
    var2 = (var * total + 16 * n2 + delta ** 2 * total * n2 / total2) / total2
    assert stats.mean.item() == pytest.approx(mean + delta + n2 / total2)
    assert stats.std.item() == pytest.approx(var2 ** 0.5)


def test_a_frame_far_from_the_recorded_ones_earns_more_than_one_among_them():
    """A real random encoder on real rendered frames: cartpole's first steps recorded, a cheetah frame far away."""
    env = make_env("cartpole_balance", seed=0, render_quality="fast")
    frames = [env.reset().observation[-3:]]
    for _ in range(40):
        frames.append(env.step(np.zeros(1, np.float32)).observation[-3:])
    far = make_env("cheetah_run", seed=0, render_quality="fast").reset().observation[-3:]

    class Frames:  # what the phase reads of a replay buffer
        total = len(frames)

        @staticmethod
        def newest_frames(first, end):
            return np.stack(frames[first:end])

    entropy = StateEntropy((3, 84, 84), 64, torch.device("cpu"), 8, replace(SETTINGS, normalize=False), seed=0)
    entropy.record(Frames)
    among = np.concatenate([frames[20]] * 3)[None]  # a stacked observation whose newest frame is recorded
    away = np.concatenate([frames[20], frames[20], far])[None]
    rewards, _ = entropy.reward(torch.as_tensor(np.concatenate([among, away])))
    r_among, r_away = rewards[:, 0].tolist()
    assert r_away > 2 * r_among > 0


def test_the_random_encoder_is_frozen_and_its_own_draw():
    torch.manual_seed(3)
    before = torch.rand(1)
    torch.manual_seed(3)
    StateEntropy((3, 32, 32), 8, torch.device("cpu"), 8, SETTINGS, seed=11)
    assert torch.rand(1) == before  # the agent's stream is untouched by building the phase
    encoder = RandomEncoder((3, 32, 32), 8, 50)
    assert not any(p.requires_grad for p in encoder.parameters())


def test_the_timeline_puts_each_step_in_its_phase():
    line = Timeline(action_repeat=8, train_frames=2500, seed_frames=1000, unsup_frames=800, update_every=2,
                    feedback=FeedbackPlan(1000, 8, 3))
    assert [line.phase(f) for f in (992, 1000, 1008, 1792, 1800)] == [SEED, SEED, UNSUPERVISED, UNSUPERVISED,
                                                                      FEEDBACK]
    assert [line.updates_at(f, f // 8) for f in (1000, 1008, 1016, 1800, 1808, 1816)] == [0, 1, 1, 0, 1, 0]
    assert line.unsupervised_updates() == 99  # steps 126..224
    assert line.session_frames(1000) == [1800]  # the next would be 2800, past the budget


def test_a_tiny_run_explores_unsupervised_then_asks_its_first_question_at_the_transition(tmp_path):
    trainer = Trainer(config(tmp_path / "run", *UNSUP, "num_eval_episodes=0", method="pebble"))
    trainer.train()
    logs = clockless_logs(tmp_path / "run")
    assert [int(r["frame"]) for r in logs["feedback.csv"]] == [1800]
    rows = {int(r["frame"]): r for r in logs["train.csv"]}
    assert rows[1000]["state_entropy"] == ""  # the seed episode: no update
    assert float(rows[2000]["state_entropy"]) > 0  # the episode the phase trained in
    # 99 updates of the phase, the first session's burst of 100, then one every 2 steps (226..312, even): 44
    assert trainer.updates == 99 + 100 + 44
    # the cost model reads the phase's updates as their own unit, timed apart (timing.csv's unsupervised_s)
    measured = measure(tmp_path / "run", 1_000_000)
    assert measured.counts["unsup_update"] == 99 and measured.counts["update"] == 144
    assert measured.units.unsup_update > 0 and measured.seconds["unsupervised"] > 0


@pytest.mark.parametrize("method", ["surf", "qpa", "policer"])
def test_each_preference_method_trains_with_an_unsupervised_phase(tmp_path, method):
    trainer = Trainer(config(tmp_path / "run", *UNSUP, "num_eval_episodes=0", "num_train_frames=2000",
                             method=method))
    trainer.train()
    assert trainer.updates == 99 + 100 + 12  # steps 226..248, even
    measured = [float(r["state_entropy"]) for r in clockless_logs(tmp_path / "run")["train.csv"] if r["state_entropy"]]
    assert measured and all(np.isfinite(measured)) and min(measured) > 0


def test_a_run_stopped_inside_the_phase_and_after_the_transition_resumes_into_the_unbroken_one(tmp_path):
    extra = [*UNSUP, "num_train_frames=2000", "num_eval_episodes=1", "eval_every_frames=100000"]
    unbroken = Trainer(config(tmp_path / "unbroken", *extra, method="pebble"))
    unbroken.train()
    run_dir = tmp_path / "stopped"
    for i, frame in enumerate([1400, 1808]):
        trainer = StopAt(config(run_dir, *extra, f"resume={str(i > 0).lower()}", method="pebble"))
        trainer.stop_frame = frame
        with pytest.raises(RunStopped):
            trainer.train()
    trainer = Trainer(config(run_dir, *extra, "resume=true", method="pebble"))
    trainer.train()
    assert clockless_logs(run_dir) == clockless_logs(tmp_path / "unbroken")
    for name, value in unbroken.agent.state_dict()["critic"].items():
        assert torch.equal(trainer.agent.state_dict()["critic"][name], value), name
    assert torch.equal(trainer.unsupervised.entropy.stats.var, unbroken.unsupervised.entropy.stats.var)


def test_a_checkpointed_phase_that_does_not_fit_is_refused_before_anything_is_copied():
    make = lambda: StateEntropy((3, 32, 32), 16, torch.device("cpu"), 8, SETTINGS, seed=0)  # noqa: E731
    good = make()
    good.features[:4] = torch.rand(4, 50)
    good.recorded = good.rows = 4
    state = good.state_dict()
    fresh = make()
    fresh.load_state_dict(state, held=4)
    assert torch.equal(fresh.features[:4], good.features[:4])
    bad = [{**state, "recorded": 5}, {**state, "features": torch.full((4, 50), float("nan"))},
           {**state, "features": state["features"].double()}, {**state, "stats": {**state["stats"], "count": -1.0}},
           {**state, "stats": {**state["stats"], "var": torch.zeros(1)}}]
    for wrong in bad:
        target = make()
        with pytest.raises(ValueError):
            target.load_state_dict(wrong, held=4)
        assert target.recorded == 0 and not target.features.any()
    with pytest.raises(ValueError):
        make().load_state_dict(state, held=3)  # more features than the replay holds steps


def test_steps_the_replay_let_go_of_before_they_were_recorded_are_skipped_not_zeros():
    class Ring:  # a replay smaller than the steps to the transition: the oldest are gone
        total, oldest = 10, 6

        @staticmethod
        def newest_frames(first, end):
            assert first >= 6
            return np.full((end - first, 3, 32, 32), 7, np.uint8)

    entropy = StateEntropy((3, 32, 32), 4, torch.device("cpu"), 8, SETTINGS, seed=0)
    entropy.record(Ring)
    assert entropy.recorded == 4 and entropy.rows == 10 and entropy.features[:4].abs().sum(1).min() > 0


def test_an_episodes_phase_metrics_from_a_checkpoint_are_checked():
    from drq_pref.run.logs import EpisodeStats

    state = EpisodeStats().state_dict()
    for bad in ({"state_entropy": (1.0, 0)}, {"state_entropy": (float("nan"), 2)}):
        with pytest.raises(ValueError):
            EpisodeStats().load_state_dict({**state, "phase_sums": bad})
