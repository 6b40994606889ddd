"""Preference-learning parts on a buffer filled from a real pixel environment."""
import numpy as np
import pytest
import torch

from drq_pref import DrqPrefError, DrQV2Agent, ReplayBuffer, make_env
from drq_pref.preference.cer import CER
from drq_pref.rl.networks import random_shift
from drq_pref.preference.preference_store import PreferenceStore
from drq_pref.preference.preference_store import window_length
from drq_pref.preference.temporal_augmentation import crop_masks, cropped_logits
from drq_pref.preference.reward import RewardEnsemble
from drq_pref.preference.reward_learning import relabel, train_reward
from drq_pref.preference.samplers import SamplerContext, candidate_pool, disagreement, pls, policy_loglik, uniform



def small_agent():
    return DrQV2Agent((9, 84, 84), (1,), "cpu", feature_dim=16, hidden_dim=32, seed=0)


def small_ensemble(members=2, precision="fp32"):
    return RewardEnsemble((9, 84, 84), 1, torch.device("cpu"), members, lr=1e-3, hidden_dim=16, precision=precision)


def test_episodes_are_listed_with_their_transitions(filled):
    assert filled.episodes() == [(0, 60), (61, 60), (122, 60)]
    assert filled.episodes(last=2) == [(61, 60), (122, 60)]


def test_candidate_windows_lie_inside_episodes(filled):
    ctx = SamplerContext(filled, small_agent(), small_ensemble(), 0, np.random.default_rng(1), segment=10,
                         time_shift=3, query_buffer_episodes=2)
    pool = candidate_pool(ctx, 500)
    assert len(pool) == 500
    for begin, n in filled.episodes(last=2):
        inside = (pool >= begin) & (pool < begin + n)
        assert np.all(pool[inside] - 3 >= begin) and np.all(pool[inside] + 10 + 3 <= begin + n)
    assert pool.min() >= 61  # only the 2 most recent episodes
    # 2 episodes x 45 windows: a pool no larger than that holds no segment twice, so none is paired with itself
    assert len(np.unique(candidate_pool(ctx, 40))) == 40
    every = candidate_pool(ctx, 90)
    expected = [begin + 3 + k for begin, n in filled.episodes(last=2) for k in range(n - 16 + 1)]
    np.testing.assert_array_equal(np.sort(every), expected)
    ctx.segment = 61
    with pytest.raises(DrqPrefError, match="longer than any held episode"):
        candidate_pool(ctx, 4)


def test_sampler_sizes_and_disagreement_picks_the_most_contested(filled):
    ensemble = small_ensemble(3)
    ctx = SamplerContext(filled, small_agent(), ensemble, 0, np.random.default_rng(2), segment=8, time_shift=0,
                         query_buffer_episodes=3, pool_scale=4)
    for sampler, pool_size in ((uniform, 6), (disagreement, 24), (pls, 24)):
        q = sampler(ctx, 3)
        assert len(q.starts_1) == len(q.starts_2) == 3 and len(q.pool) == pool_size
        assert set(q.starts_1) | set(q.starts_2) <= set(q.pool)
    ctx.rng = np.random.default_rng(3)
    q = disagreement(ctx, 3)
    s1, s2 = np.split(q.pool, 2)
    o1, a1 = filled.window(s1, 8, "obs", "action")
    o2, a2 = filled.window(s2, 8, "obs", "action")
    spread = ensemble.preference_probabilities(o1, a1, o2, a2).std(0)
    np.testing.assert_array_equal(np.sort(q.starts_1), np.sort(s1[np.argsort(-spread)[:3]]))


def test_pls_favours_likely_segments(filled):
    agent = small_agent()
    ctx = SamplerContext(filled, agent, small_ensemble(), 10**6, np.random.default_rng(4), segment=8, time_shift=0,
                         query_buffer_episodes=3, pool_scale=10, alpha=1.0)
    chosen_ll, pool_ll = [], []
    for _ in range(5):
        q = pls(ctx, 2)
        chosen_ll.append(policy_loglik(agent, filled, np.concatenate([q.starts_1, q.starts_2]), 8, 10**6).mean())
        pool_ll.append(policy_loglik(agent, filled, q.pool, 8, 10**6).mean())
    assert np.mean(chosen_ll) > np.mean(pool_ll)



def test_policy_loglik_reads_its_segments_in_bounded_pieces(filled):
    """A few segments per read (here 2 × 8 observations) gives the likelihoods of one read of all of them."""
    agent = small_agent()
    starts = np.array([0, 3, 20, 61, 70, 125, 150])
    whole = policy_loglik(agent, filled, starts, 8, 10**6, chunk=4096)
    np.testing.assert_allclose(policy_loglik(agent, filled, starts, 8, 10**6, chunk=16), whole, rtol=1e-6)
    assert whole.shape == (7,) and np.all(np.isfinite(whole))

def test_relabel_equals_a_direct_forward_pass(filled):
    ensemble = small_ensemble()
    count = relabel(ensemble, filled, chunk=50)
    assert count == 180  # 3 episodes × 60 transitions; first steps end none
    index = np.array([0, 5, 59, 61, 150])
    direct = ensemble.predict(filled.observations(index), filled.actions[index + 1])
    np.testing.assert_allclose(filled.rewards[index + 1], direct, rtol=1e-5, atol=1e-6)
    assert filled.rewards[61] == 0.0 or filled.step_in_episode[61] == 0  # episode start keeps no reward
    np.testing.assert_array_equal(filled.window(np.array([0]), 3, "true_reward")[0][0], filled.true_rewards[1:4])


def test_reward_training_learns_oracle_preferences(filled):
    """Pairs labelled by true return: after a few epochs the ensemble ranks the training pairs right."""
    rng = np.random.default_rng(5)
    store = PreferenceStore(segment=4, time_shift=1)
    starts = np.array([b + 1 + o for b, _ in filled.episodes() for o in range(0, 54, 6)])
    rng.shuffle(starts)
    s1, s2 = np.split(starts[: len(starts) // 2 * 2], 2)
    r1, r2 = filled.window(s1, 4, "true_reward")[0].sum(1), filled.window(s2, 4, "true_reward")[0].sum(1)
    clear = np.abs(r1 - r2) > np.median(np.abs(r1 - r2)) / 2  # drop near-ties: they teach nothing
    store.add(s1[clear], s2[clear], (r1 < r2)[clear].astype(np.float32))
    torch.manual_seed(0)
    ensemble = small_ensemble()  # fp32: bf16 is tested on its own (it is 10x slower where emulated)
    first = train_reward(ensemble, store, filled, epochs=1, batch_size=8, aug_ratio=1, crop=0, rng=rng)
    last = train_reward(ensemble, store, filled, epochs=10, batch_size=8, aug_ratio=2, crop=1, rng=rng)
    assert first.epochs == 1 and last.epochs == 10
    assert last.accuracy >= 0.75 and last.accuracy >= first.accuracy
    # the official code's early stop: the first epoch above the accuracy ends the session's training
    stopped = train_reward(ensemble, store, filled, epochs=10, batch_size=8, aug_ratio=2, crop=1, rng=rng,
                           stop_accuracy=0.5)
    assert stopped.epochs == 1 and stopped.accuracy > 0.5
    never = train_reward(ensemble, store, filled, epochs=3, batch_size=8, aug_ratio=2, crop=1, rng=rng,
                         stop_accuracy=1.0)  # accuracy cannot exceed 1: every epoch runs
    assert never.epochs == 3


def test_image_shift_augments_only_reward_training_inputs(filled):
    """`image_shift` shifts the frames a member trains on (DrQ's shift, per frame stack) and nothing else:
    inference, relabelling and preference probabilities see the frames as stored."""
    obs, act = filled.window(np.array([5]), 8, "obs", "action")
    obs, act = obs[0], act[0]
    plain = small_ensemble(members=1)
    shifted = small_ensemble(members=1)
    shifted.image_shift = 4
    shifted.members.load_state_dict(plain.members.state_dict())
    with torch.no_grad():
        base = plain.member_rewards(0, obs, act).numpy()
        np.testing.assert_array_equal(plain.member_rewards(0, obs, act, augment=True).numpy(), base)  # pad 0
        np.testing.assert_array_equal(shifted.rewards(obs, act)[0], plain.rewards(obs, act)[0])
        torch.manual_seed(0)
        augmented = shifted.member_rewards(0, obs, act, augment=True).numpy()
        assert not np.allclose(augmented, base)
        torch.manual_seed(0)
        shift = torch.randint(0, 9, (len(obs), 2))  # the draw random_shift makes for pad 4
        expected = plain.members[0](random_shift(torch.as_tensor(obs).float(), 4, shift),
                                    torch.as_tensor(act)).numpy()
    np.testing.assert_allclose(augmented, expected, rtol=1e-5, atol=1e-6)


def test_crop_masks_stay_in_the_window_with_lengths_in_range():
    rng = np.random.default_rng(0)
    m1, m2 = crop_masks(400, segment=50, time_shift=5, crop=5, repeats=3, rng=rng)
    assert m1.shape == m2.shape == (3, 400, 60)
    lengths = m1.sum(-1)
    np.testing.assert_array_equal(lengths, m2.sum(-1))  # one length per crop, both segments
    assert lengths.min() == 45 and lengths.max() == 55
    for m in (m1, m2):  # one contiguous run of ones each
        assert (np.abs(np.diff(m, axis=-1, prepend=0, append=0)).sum(-1) == 2).all()
    first = m1.argmax(-1)
    assert first.min() == 0 and (first + lengths).max() == 60 and len(set(first.ravel())) == 16


def test_masked_window_logits_equal_each_crop_read_on_its_own(filled):
    """One forward pass over the window, then masks, gives what reading every crop separately gives."""
    ensemble = small_ensemble()
    segment, shift, crop = 4, 2, 1
    s1, s2 = np.array([10, 70, 130]), np.array([40, 100, 20])
    window = window_length(segment, shift)
    rng = np.random.default_rng(3)
    m1, m2 = crop_masks(3, segment, shift, crop, repeats=2, rng=rng)
    with torch.no_grad():
        r1, r2 = ensemble.pair_rewards(0, *filled.window(np.concatenate([s1, s2]) - shift, window, "obs", "action"))
        logits = cropped_logits(r1, r2, m1, m2).numpy()
        for k, (rep, pair) in enumerate(np.ndindex(2, 3)):
            for col, (mask, starts) in enumerate(((m1, s1), (m2, s2))):
                offset, length = int(mask[rep, pair].argmax()), int(mask[rep, pair].sum())
                obs, act = filled.window(starts[pair:pair + 1] - shift + offset, length, "obs", "action")
                direct = ensemble.member_rewards(0, obs[0], act[0]).sum().item()
                assert logits[k, col] == pytest.approx(direct, rel=1e-4, abs=1e-4)


def test_cer_resets_exactly_the_named_layers():
    agent, ensemble = small_agent(), small_ensemble()
    cer = CER(beta0=25, delta=30.0, rho=0.9, max_replay_ratio=4)
    before = {n: p.detach().clone() for n, p in agent.critic.named_parameters()}
    target_before = {n: p.detach().clone() for n, p in agent.critic_target.named_parameters()}
    actor_before = {n: p.detach().clone() for n, p in agent.actor.named_parameters()}
    enc_before = {n: p.detach().clone() for n, p in agent.encoder.named_parameters()}
    rew_before = {n: p.detach().clone() for n, p in ensemble.members.named_parameters()}
    names = cer.reset_critic(agent)
    rnames = cer.reset_reward(ensemble)
    assert names == [f"Q{h}.{i}" for h in (1, 2) for i in (0, 2, 4)]
    assert rnames == [f"members.{m}.head.{i}" for m in (0, 1) for i in (0, 2, 4)]
    for n, p in agent.critic.named_parameters():
        reset = n.split(".")[0] in ("Q1", "Q2") and n.endswith("weight")
        assert torch.equal(p, before[n]) != reset, n  # weights re-drawn; biases re-zeroed (they were zero)
        torch.testing.assert_close(dict(agent.critic_target.named_parameters())[n], p)  # target = online heads
        if n.startswith("trunk"):
            assert torch.equal(dict(agent.critic_target.named_parameters())[n], target_before[n])
    assert all(torch.equal(p, actor_before[n]) for n, p in agent.actor.named_parameters())
    assert all(torch.equal(p, enc_before[n]) for n, p in agent.encoder.named_parameters())
    for n, p in ensemble.members.named_parameters():
        reset = ".head." in n and n.endswith("weight")
        assert torch.equal(p, rew_before[n]) != reset, n


def test_cer_rule_and_replay_ratio():
    cer = CER(beta0=25, delta=5.0, rho=0.9, max_replay_ratio=2)
    cer.observe(20.0)
    assert not cer.check() and cer.replay_ratio == 1
    cer.observe(26.0)
    assert cer.check() and cer.replay_ratio == 2 and cer.q_max == -np.inf
    assert cer.threshold == pytest.approx(30.0)
    cer.observe(31.0)
    assert cer.check() and cer.replay_ratio == 2  # capped at the task's maximum
    assert cer.threshold == pytest.approx(30.0 + 4.5)


def test_surf_pseudo_labels_only_confident_pairs(filled):
    from drq_pref.preference.surf import SemiSupervised, UnlabeledBatches, pseudo_label_loss

    ensemble = small_ensemble()
    unlabeled = PreferenceStore(segment=4, time_shift=1)
    starts = np.array([b + 2 + o for b, _ in filled.episodes() for o in range(0, 50, 10)])
    unlabeled.add(starts[:7], starts[7:14], np.full(7, np.nan, np.float32))
    rng = np.random.default_rng(0)
    sure = SemiSupervised(unlabeled, ratio=2, threshold=0.5, weight=1.0)  # every pair is "confident"
    never = SemiSupervised(unlabeled, ratio=2, threshold=1.0, weight=1.0)  # none is
    batches = UnlabeledBatches(sure, filled, members=1, batch=4, rng=rng)
    chosen = np.concatenate([batches(0), (batches.advance(), batches(0))[1]])
    assert len(chosen) == 7 and sorted(chosen) == list(range(7))  # one pass over the pool: 4, then the 3 left
    assert pseudo_label_loss(ensemble, 0, sure, filled, chosen, 1, rng).loss.item() > 0
    assert pseudo_label_loss(ensemble, 0, sure, filled, chosen, 1, rng).confident == 7
    assert pseudo_label_loss(ensemble, 0, never, filled, chosen, 1, rng) == (None, 0)


@pytest.mark.parametrize("expected_share", [0.0, 1.0])  # two passes (label, then the confident) or one
def test_surf_loss_backpropagates_the_confident_pairs_only_with_the_masked_mean_gradient(filled, expected_share):
    """However it is computed, the pseudo-label loss has the gradient of the masked mean over all pairs."""
    import torch.nn.functional as F

    from drq_pref.preference.surf import SemiSupervised, pseudo_label_loss
    from drq_pref.preference.temporal_augmentation import crop_masks, cropped_logits

    ensemble = small_ensemble()
    unlabeled = PreferenceStore(segment=4, time_shift=1)
    starts = np.array([b + 2 + o for b, _ in filled.episodes() for o in range(0, 50, 5)])
    unlabeled.add(starts[:15], starts[15:30], np.full(15, np.nan, np.float32))
    chosen = np.arange(15)
    windows = filled.window(np.concatenate([unlabeled.starts_1, unlabeled.starts_2]) - 1, 6, "obs", "action")
    with torch.no_grad():
        r1, r2 = ensemble.pair_rewards(0, *windows)
        confidence = torch.stack([r1[:, 1:5].sum(-1), r2[:, 1:5].sum(-1)], -1).softmax(-1).max(-1).values
    threshold = confidence.median().item()  # about half the pairs are confident
    ssl = SemiSupervised(unlabeled, ratio=1, threshold=threshold, weight=0.5)
    pseudo = pseudo_label_loss(ensemble, 0, ssl, filled, chosen, 1, np.random.default_rng(3), expected_share)
    pseudo.loss.backward()
    grads = [p.grad.clone() for p in ensemble.members[0].parameters()]
    ensemble.opt.zero_grad()

    rng = np.random.default_rng(3)  # the reference: every pair forwarded with gradients, then masked
    masks = crop_masks(15, 4, 1, 1, 1, rng)
    r1, r2 = ensemble.pair_rewards(0, *windows)
    central = torch.stack([r1[:, 1:5].sum(-1), r2[:, 1:5].sum(-1)], -1).detach()
    sure, label = central.softmax(-1).max(-1)
    assert 0 < int((sure >= threshold).sum()) == pseudo.confident < 15
    loss = 0.5 * (F.cross_entropy(cropped_logits(r1, r2, *masks), label, reduction="none")
                  * (sure >= threshold).float()).mean()
    loss.backward()
    for got, want in zip(grads, ensemble.members[0].parameters()):
        torch.testing.assert_close(got, want.grad, rtol=1e-4, atol=1e-7)


def test_cer_critic_scope_recreates_the_whole_critic():
    agent = small_agent()
    cer = CER(beta0=25, delta=30.0, rho=0.9, max_replay_ratio=4, scope="critic")
    trunk = agent.critic.trunk[0].weight.detach().clone()
    old_opt = agent.critic_opt
    cer.reset_critic(agent)
    assert not torch.equal(agent.critic.trunk[0].weight, trunk) and agent.critic_opt is not old_opt
    for p, t in zip(agent.critic.parameters(), agent.critic_target.parameters()):
        assert torch.equal(p, t)


def test_no_true_reward_reaches_a_learned_reward_run(root):
    """Every step a learned-reward run may sample carries the ensemble's reward, never the environment's."""
    from drq_pref.run.build import build_feedback
    from drq_pref.run.compose import compose

    cfg = compose(["task=cartpole_balance", "method=pebble", "reward.ensemble_size=2", "reward.hidden_dim=16"])
    env = make_env("cartpole_balance", seed=2, action_repeat=8, render_quality="fast")
    buffer = ReplayBuffer(500, (9, 84, 84), (1,), 3, 1)
    buffer.auto_commit = False
    feedback = build_feedback(cfg, buffer, small_agent())
    for cut_short in (True, False):  # an episode stopped half-way (as by a final checkpoint), then a whole one
        ts = env.reset()
        buffer.add(ts)
        for _ in range(60 if cut_short else 125):
            ts = env.step(np.array([0.3], np.float32))
            buffer.add(ts)
        if not cut_short:
            feedback.finish_episode()
    assert buffer.committed == buffer.total
    index = np.arange(0, buffer.total - 1)
    index = index[buffer.step_in_episode[index + 1] != 0]
    expected = feedback.ensemble.predict(buffer.observations(index), buffer.actions[index + 1])
    np.testing.assert_allclose(buffer.rewards[index + 1], expected, rtol=1e-5, atol=1e-6)
    assert not np.allclose(buffer.rewards[index + 1], buffer.true_rewards[index + 1])


def test_under_bf16_what_leaves_a_network_as_data_is_fp32(filled):
    """precision=bf16 (opt-in): the reward members' last Linear and tanh, the relabelled rewards, PLS's
    log-likelihoods and the ensemble's preference probabilities are fp32. A member's output equals the fp32 head
    applied to the same bf16 features, and a pre-activation of 3.5 is not rounded to a saturated 1.0."""
    torch.manual_seed(0)
    ensemble = small_ensemble(members=1, precision="bf16")
    member = ensemble.members[0]
    obs, act = filled.window(np.arange(5, 13), None, "obs", "action")
    obs_t, act_t = ensemble._inputs(obs, act)
    with ensemble.autocast():
        hidden = member.head[:-2](torch.cat([member.encoder(obs_t), act_t.bfloat16()], dim=-1))
        out = member(obs_t, act_t)
    assert hidden.dtype == torch.bfloat16 and out.dtype == torch.float32
    torch.testing.assert_close(out, member.head[-2:](hidden.float()).squeeze(-1), rtol=0, atol=0)
    with torch.no_grad():  # the last layer puts every pre-activation at 3.5: tanh 0.99818, never exactly 1.0
        member.head[-2].weight.zero_()
        member.head[-2].bias.fill_(3.5)
    rewards = ensemble.rewards(obs, act)
    assert rewards.dtype == np.float32 and np.allclose(rewards, np.tanh(np.float32(3.5)), rtol=0, atol=1e-7)
    assert np.all(rewards < 1.0)
    member.head[-2].bias.requires_grad_(True)
    member.zero_grad()
    ensemble.member_rewards(0, obs, act).sum().backward()
    assert member.head[-2].bias.grad.abs().item() > 0  # bf16's saturated tanh would give exactly zero
    relabel(ensemble, filled, 5, 13)
    assert filled.rewards.dtype == np.float32 and np.allclose(filled.window(np.arange(5, 12), None, "reward")[0],
                                                              np.tanh(np.float32(3.5)), atol=1e-7)
    probs = ensemble.preference_probabilities(obs[None, :4], act[None, :4], obs[None, 4:], act[None, 4:])
    assert probs.dtype in (np.float32, np.float64) and np.allclose(probs, 0.5)
    agent = DrQV2Agent((9, 84, 84), (1,), "cpu", feature_dim=16, hidden_dim=32, seed=0, precision="bf16")
    loglik = policy_loglik(agent, filled, np.array([5, 70]), 4, step=100)
    assert loglik.dtype == np.float64 and np.all(np.isfinite(loglik))
    with torch.no_grad(), agent.autocast():
        mean = agent.policy(agent.encode(torch.as_tensor(obs[:2])), 100).mean
        q1, q2 = agent.critic(agent.encode(torch.as_tensor(obs[:2])), torch.as_tensor(act[:2]))
    assert mean.dtype == q1.dtype == q2.dtype == torch.float32
