"""PLS weights, CER's threshold schedule and its selective reset."""
import numpy as np
import pytest
import torch

from drq_pref import DrqPrefError, DrQV2Agent
from drq_pref.preference.cer import cer_threshold, selective_reset
from drq_pref.preference.pls import pls_probabilities


def test_pls_inverse_rank_weights():
    ll = np.array([-3.0, -1.0, -2.0, -0.5])  # ranks 4, 2, 3, 1
    p = pls_probabilities(ll, alpha=1.0)
    w = np.array([1 / 4, 1 / 2, 1 / 3, 1.0])
    np.testing.assert_allclose(p, w / w.sum())
    np.testing.assert_allclose(pls_probabilities(ll, alpha=0.0), 0.25)  # α = 0: uniform
    p2 = pls_probabilities(ll, alpha=2.0)
    np.testing.assert_allclose(p2, w**2 / (w**2).sum())
    with pytest.raises(DrqPrefError, match="alpha must be non-negative"):
        pls_probabilities(ll, alpha=-1)


def test_pls_equal_likelihoods_share_a_rank():
    # ranks 1, 1, 3: the order in which equally likely candidates sit in the pool does not matter
    np.testing.assert_allclose(pls_probabilities([0.0, 0.0, -1.0]), np.array([1, 1, 1 / 3]) / (7 / 3))
    np.testing.assert_allclose(pls_probabilities([-1.0, 0.0, 0.0]), np.array([1 / 3, 1, 1]) / (7 / 3))


def test_cer_threshold_schedule():
    assert cer_threshold(25, 5.0, 0.9, 0) == 25
    assert cer_threshold(25, 5.0, 0.9, 1) == pytest.approx(30.0)
    assert cer_threshold(25, 5.0, 0.9, 3) == pytest.approx(25 + 5 * (1 + 0.9 + 0.81))
    assert cer_threshold(25, 7.5, 0.9, 10_000) <= 100.0
    assert cer_threshold(95, 30.0, 0.9, 1) == 100.0  # capped
    with pytest.raises(DrqPrefError, match=r"rho must lie in \(0, 1\)"):
        cer_threshold(25, 5.0, 1.5, 1)


def test_selective_reset_changes_exactly_the_last_three_linear_layers_of_a_q_head():
    agent = DrQV2Agent((9, 84, 84), (2,), "cpu", feature_dim=16, hidden_dim=32)
    before = {k: v.clone() for k, v in agent.critic.state_dict().items()}
    names = selective_reset(agent.critic.Q1, 3)
    assert names == ["0", "2", "4"]
    after = agent.critic.state_dict()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert changed == {f"Q1.{i}.weight" for i in (0, 2, 4)}  # biases re-init to zero, as they were
    with pytest.raises(DrqPrefError, match="cannot reset 4 Linear layers"):
        selective_reset(agent.critic.Q1, 4)
