"""The B-Pref scripted teacher against hand-computed labels."""
import numpy as np
import pytest

from drq_pref import DrqPrefError
from drq_pref.preference.teachers import PRESETS, ScriptedTeacher

# four pairs of 3-step segments; second-segment sums: 3 > 2, 1 < 2, equal-ish, both zero
R1 = np.array([[1, 1, 0], [1, 0, 1], [1, 1, 1], [0, 0, 0]], float)
R2 = np.array([[1, 1, 1], [0, 0, 1], [1, 1, 1.05], [0, 0, 0]], float)


def test_presets_are_b_prefs():
    assert set(PRESETS) == {"oracle", "mistake", "noisy", "skip", "myopic", "equal"}
    t = ScriptedTeacher.preset("myopic")
    assert (t.beta, t.gamma, t.eps_mistake, t.eps_skip, t.eps_equal) == (-1, 0.9, 0, 0, 0)


def test_oracle_prefers_the_larger_sum_and_skips_nothing():
    labels = ScriptedTeacher.preset("oracle").label(R1, R2)
    # B-Pref applies its skip rule only for a positive threshold: an all-zero pair is kept (and ties go to 0)
    np.testing.assert_array_equal(labels.kept, [0, 1, 2, 3])
    assert labels.skipped.size == 0
    np.testing.assert_array_equal(labels.targets, [1.0, 0.0, 1.0, 0.0])


def test_skip_threshold_uses_the_margin():
    t = ScriptedTeacher.preset("skip")
    t.set_margin(mean_episode_return=250.0, segment=3, episode_length=25)  # margin 30, threshold 3
    labels = t.label(R1, R2)
    np.testing.assert_array_equal(labels.kept, [2])  # only pair 2 has a sum > 3
    np.testing.assert_array_equal(labels.targets, [1.0])


def test_equal_pairs_get_half():
    t = ScriptedTeacher.preset("equal")
    t.set_margin(mean_episode_return=1000.0, segment=1, episode_length=1000)  # margin 1, threshold 0.1
    labels = t.label(R1, R2)
    np.testing.assert_array_equal(labels.targets, [1.0, 0.0, 0.5, 0.5])  # both-zero: equal


def test_myopic_weights_the_latest_step_most():
    r1 = np.array([[10.0, 0.0, 0.0]])
    r2 = np.array([[0.0, 0.0, 9.5]])
    assert ScriptedTeacher.preset("oracle").label(r1, r2).targets[0] == 0.0  # 10 > 9.5
    # myopic: 10·0.81 = 8.1 < 9.5
    assert ScriptedTeacher.preset("myopic").label(r1, r2).targets[0] == 1.0


def test_mistake_flips_about_a_tenth():
    rng = np.random.default_rng(0)
    r1, r2 = rng.uniform(0, 1, (20_000, 5)), rng.uniform(0, 1, (20_000, 5))
    truth = ScriptedTeacher.preset("oracle").label(r1, r2).targets
    noisy = ScriptedTeacher.preset("mistake", seed=1).label(r1, r2).targets
    assert 0.09 < np.mean(truth != noisy) < 0.11


def test_noisy_follows_the_boltzmann_probability():
    r1 = np.zeros((40_000, 2))
    r2 = np.tile([0.5, 0.5], (40_000, 1))  # sums 0 and 1, β = 1: P(second) = e / (1 + e)
    targets = ScriptedTeacher.preset("noisy", seed=2).label(r1, r2).targets
    assert targets.mean() == pytest.approx(np.e / (1 + np.e), abs=0.01)


def test_bad_teacher_input():
    with pytest.raises(DrqPrefError, match="unknown teacher 'perfect'"):
        ScriptedTeacher.preset("perfect")
    with pytest.raises(DrqPrefError, match="gamma"):
        ScriptedTeacher(gamma=0.0)
    with pytest.raises(DrqPrefError, match="one shape"):
        ScriptedTeacher().label(np.zeros((2, 3)), np.zeros((2, 4)))
