"""The baselines as the official pixel code ran them (docs/fidelity.md): each test fails on the behaviour
this project had before it matched that code."""
import copy

import numpy as np
import pytest
import torch

from drq_pref.preference.cer import CER
from drq_pref.run.compose import compose
from drq_pref.preference.preference_store import PreferenceStore
from drq_pref.preference.reward import RewardEnsemble
from drq_pref.preference.reward_learning import train_reward
from drq_pref.preference.surf import SemiSupervised

TINY = ["preset=quick", "save_video=false", "num_eval_episodes=0", "checkpoint_every_frames=100000",
        "num_threads=null", "feedback.every_frames=500", "feedback.max_feedback=4", "feedback.queries_per_session=2",
        "reward.aug_ratio=2", "reward.time_shift=1", "reward.time_crop=1", "reward.ensemble_size=3",
        "sampler.pool_scale=10"]  # the first-run preset, sessions every 500 frames, the paper's ensemble


def compose_cfg(root, *overrides):
    return compose(list(overrides))


@pytest.mark.parametrize("task", ["walker_walk", "cheetah_run", "window_open"])
def test_defaults_are_the_official_pixel_code(root, task):
    pebble, surf, qpa, policer = (compose_cfg(root, f"task={task}", f"method={m}")
                                  for m in ("pebble", "surf", "qpa", "policer"))
    assert pebble.sampler.name == surf.sampler.name == "uniform"  # feed_type 0 in every session
    assert qpa.sampler.name == "recent" and policer.sampler.name == "pls"
    assert [c.sampler.query_buffer_episodes for c in (pebble, surf, qpa, policer)] == [20, 20, 10, 30]
    assert [c.reward.ensemble_size for c in (pebble, surf, qpa, policer)] == [3, 3, 1, 3]
    mu, lam = {"walker_walk": (5, 0.1), "cheetah_run": (5, 1.0), "window_open": (10, 0.1)}[task]
    ss = surf.reward.semi_supervised
    assert (ss.enabled, ss.ratio, ss.batch_ratio, ss.threshold, ss.weight) == (True, mu, 1, 0.99, lam)
    assert surf.reward.stop_accuracy is None  # every epoch runs
    assert pebble.reward.stop_accuracy == qpa.reward.stop_accuracy == policer.reward.stop_accuracy == 0.97
    assert qpa.replay_mixing.recent_ratio == 0.5 and qpa.replay_mixing.until == "feedback_end"
    for cfg in (pebble, surf, qpa, policer):
        assert cfg.feedback.first_session.reset_critic and cfg.feedback.first_session.updates == 100
        assert cfg.reward.optimizer_step == "per_member"
    assert policer.cer.order == "train_reset_retrain" and policer.cer.scope == "heads"


def test_qpa_mixes_recent_episodes_only_while_feedback_continues_and_the_first_session_resets_the_critic(
        root, tmp_path):
    """A tiny QPA run, watched from inside: every batch after the last session is uniform replay, and the
    first session re-creates the critic and runs its burst of updates in place of that step's one."""
    from drq_pref.run.trainer import Trainer

    cfg = compose_cfg(root, *TINY, "method=qpa", "feedback.first_session.updates=7", f"run_dir={tmp_path / 'qpa'}")
    trainer = Trainer(cfg)
    if True:
        draws, updates_at = [], {}
        sample_indices, update = trainer.replay.sample_indices, trainer.agent.update_on_device

        def watched_sample(n, low=None):
            draws.append((trainer.frame, trainer.source.feedback.active, low is not None, n))
            return sample_indices(n, low=low) if low is not None else sample_indices(n)

        def watched_update(batch, step):
            updates_at[step] = updates_at.get(step, 0) + 1
            return update(batch, step)

        trainer.replay.sample_indices, trainer.agent.update_on_device = watched_sample, watched_update
        opt_before = trainer.agent.critic_opt
        trainer.train()
    # sessions at 1000 frames and at the first frame 500 later (1504: frames come 8 at a time); 2 + 2 queries
    # spend max_feedback=4
    last_session = trainer.source.feedback.last_session_frame
    assert last_session == 1504 and trainer.source.feedback.sessions == 2 and trainer.source.feedback.labels_total == 4
    recent = [d for d in draws if d[2]]
    # on while feedback continues, and on the last session's own step (the official loader is rebuilt after it)
    assert recent and all(active or frame == last_session for frame, active, _, _ in recent)
    assert any(frame == last_session for frame, _, _, _ in recent)
    after = [d for d in draws if d[0] > last_session]
    assert after and not any(d[2] for d in after)  # uniform replay once feedback has ended
    # while on, each sample is recent with probability 0.5: the split varies from batch to batch
    assert len({n for _, _, is_recent, n in recent}) > 1
    assert trainer.agent.critic_opt is not opt_before  # re-created after the first session
    first_step = 1000 // 8
    assert updates_at[first_step] == 7  # the burst, in place of that step's own update
    assert all(n == 1 for step, n in updates_at.items() if step != first_step)


def ensemble(members=2):
    torch.manual_seed(0)
    return RewardEnsemble((9, 84, 84), 1, torch.device("cpu"), members, lr=1e-3, hidden_dim=16)


def labelled(buffer, pairs, segment=4, time_shift=1, seed=0):
    rng = np.random.default_rng(seed)
    starts = np.concatenate([b + time_shift + rng.choice(n - segment - 2 * time_shift, pairs)
                             for b, n in buffer.episodes()])
    rng.shuffle(starts)
    store = PreferenceStore(segment, time_shift)
    store.add(starts[:pairs], starts[pairs:2 * pairs], rng.integers(0, 2, pairs).astype(np.float32))
    return store


def test_surf_minibatch_takes_16_unlabelled_pairs_and_every_epoch_runs(filled, monkeypatch):
    import drq_pref.preference.reward_learning as rl

    store = labelled(filled, 20)
    unlabeled = labelled(filled, 90, seed=1)
    ssl = SemiSupervised(unlabeled, ratio=5, threshold=0.5, weight=1.0, batch_ratio=1)
    seen = []
    real = rl.pseudo_label_loss

    def counted(ens, member, ssl_, buffer, chosen, *args, **kwargs):
        seen.append((member, len(chosen), tuple(chosen)))
        return real(ens, member, ssl_, buffer, chosen, *args, **kwargs)

    monkeypatch.setattr(rl, "pseudo_label_loss", counted)
    out = train_reward(ensemble(), store, filled, 3, 16, 1, 1, np.random.default_rng(0), ssl, stop_accuracy=None)
    assert out.epochs == 3
    iterations = 3 * -(-20 // 16)  # epochs × ⌈N/16⌉ minibatches, each member once per minibatch
    assert len(seen) == 2 * iterations
    # 16 a minibatch, not μ·16 = 80 (the pool ratio sizes the pool, not the batch); a member walks its own
    # shuffle of the 90 pairs, so a pass is five slices of 16 and one of the 10 left, then a new shuffle
    for member in (0, 1):
        assert [n for m, n, _ in seen if m == member] == [16, 16, 16, 16, 16, 10]
        one_pass = [c for m, _, chosen in seen if m == member for c in chosen]
        assert sorted(one_pass) == list(range(90))


def test_per_member_steps_move_the_other_members_by_momentum(filled):
    """The official code steps its one Adam once per member with the others' gradients zeroed (not freed):
    after one minibatch the first member has taken two Adam steps, the second one."""
    store = labelled(filled, 8)
    steps = lambda ens, m: {int(ens.opt.state[p]["step"]) for p in ens.members[m].parameters()}  # noqa: E731
    per = ensemble()
    train_reward(per, store, filled, 1, 16, 1, 1, np.random.default_rng(0), optimizer_step="per_member")
    assert steps(per, 0) == {2} and steps(per, 1) == {1}
    joint = ensemble()
    train_reward(joint, store, filled, 1, 16, 1, 1, np.random.default_rng(0), optimizer_step="joint")
    assert steps(joint, 0) == steps(joint, 1) == {1}
    # a momentum-only step moves a member: the first member after a second minibatch differs between the two
    before = [p.detach().clone() for p in per.members[0].parameters()]
    train_reward(per, store, filled, 1, 16, 1, 1, np.random.default_rng(1), optimizer_step="per_member")
    assert steps(per, 0) == {4}
    assert any(not torch.equal(a, p) for a, p in zip(before, per.members[0].parameters()))


def test_per_member_training_resumes_exactly_from_a_state_dict(filled):
    """Which parameters hold a (zeroed) gradient decides whether a momentum-only step happens, so it is saved."""
    store = labelled(filled, 8)
    unbroken = ensemble()
    train_reward(unbroken, store, filled, 1, 16, 1, 1, np.random.default_rng(0))
    resumed = ensemble()
    resumed.load_state_dict(copy.deepcopy(unbroken.state_dict()))  # as from disk: no tensor shared
    for ens in (unbroken, resumed):
        train_reward(ens, store, filled, 1, 16, 1, 1, np.random.default_rng(5))
    for a, b in zip(unbroken.members.parameters(), resumed.members.parameters()):
        assert torch.equal(a, b)


def test_cer_critic_scope_leaves_no_trained_weight_or_moment_behind(filled):
    from drq_pref import DrQV2Agent

    agent = DrQV2Agent((9, 84, 84), (1,), "cpu", feature_dim=16, hidden_dim=32, seed=0)
    for _ in range(3):
        agent.update(filled.sample(8), 10)
    trained = {n: p.detach().clone() for n, p in agent.critic.named_parameters()}
    encoder = [p.detach().clone() for p in agent.encoder.parameters()]
    rewards = ensemble()
    train_reward(rewards, labelled(filled, 8), filled, 1, 16, 1, 1, np.random.default_rng(0))
    moments = {id(p): rewards.opt.state[p]["exp_avg"].clone() for p in rewards.members[0].head.parameters()}
    cer = CER(beta0=25, delta=5.0, rho=0.9, max_replay_ratio=4, scope="critic")
    cer.reset_critic(agent)
    cer.reset_reward(rewards)
    for name, p in agent.critic.named_parameters():
        if "weight" in name and p.dim() == 2:  # every trained matrix re-drawn (LayerNorm's ones are its init)
            assert not torch.equal(p, trained[name]), name
    fresh = type(agent.critic)(agent.encoder.repr_dim, 1, 16, 32)
    for (name, p), q in zip(agent.critic.named_parameters(), fresh.parameters()):
        if p.dim() == 1:  # biases and LayerNorm: exactly a fresh critic's
            assert torch.equal(p, q), name
    for p, t in zip(agent.critic.parameters(), agent.critic_target.parameters()):
        assert torch.equal(p, t)
    assert not agent.critic_opt.state  # a new optimiser: no moment of the old critic
    assert {id(p) for g in agent.critic_opt.param_groups for p in g["params"]} == {id(p) for p in agent.critic.parameters()}
    assert all(torch.equal(a, b) for a, b in zip(encoder, agent.encoder.parameters()))  # encoder kept
    # the official reward reset re-initialises the head layers and keeps their Adam moments
    for p in rewards.members[0].head.parameters():
        assert torch.equal(rewards.opt.state[p]["exp_avg"], moments[id(p)])
    heads = CER(beta0=25, delta=5.0, rho=0.9, max_replay_ratio=4, scope="heads")
    heads.reset_reward(rewards)
    assert not any(p in rewards.opt.state for p in rewards.members[0].head[-2].parameters())
