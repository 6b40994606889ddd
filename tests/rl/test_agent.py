"""The DrQ-v2 agent: architecture as published, who trains what, augmentation, noise, precision."""
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from drq_pref import DrqPrefError, DrQV2Agent
from drq_pref.rl.networks import TruncatedNormal, random_shift, schedule_value

OBS = (9, 84, 84)


def linear(i, o):
    return i * o + o


def drqv2_counts(action_dim, feature_dim=50, hidden=1024):
    """Parameter counts of DrQ-v2's published networks, from its layer list."""
    encoder = (9 * 9 * 32 + 32) + 3 * (32 * 9 * 32 + 32)
    repr_dim = 32 * 35 * 35
    trunk = linear(repr_dim, feature_dim) + 2 * feature_dim
    actor = trunk + linear(feature_dim, hidden) + linear(hidden, hidden) + linear(hidden, action_dim)
    q = linear(feature_dim + action_dim, hidden) + linear(hidden, hidden) + linear(hidden, 1)
    return {"encoder": encoder, "actor": actor, "critic": trunk + 2 * q}


@pytest.mark.parametrize("action_dim", [1, 4, 6])
def test_parameter_counts_equal_drqv2(action_dim):
    agent = DrQV2Agent(OBS, (action_dim,), "cpu")
    assert agent.encoder.repr_dim == 32 * 35 * 35
    assert agent.param_counts() == drqv2_counts(action_dim)


def test_num_filters_narrows_every_conv_and_the_trunk_reads_what_is_left():
    """num_filters=8 (the tests' quick runs): 8 channels in each of the four convolutions, agent and reward model."""
    from drq_pref.preference.reward import RewardMember

    agent = DrQV2Agent((9, 32, 32), (2,), "cpu", feature_dim=16, hidden_dim=32, num_filters=8)
    assert [m.out_channels for m in agent.encoder.convnet if isinstance(m, torch.nn.Conv2d)] == [8] * 4
    assert agent.encoder.repr_dim == 8 * 9 * 9 and agent.actor.trunk[0].in_features == 8 * 9 * 9
    assert agent.param_counts()["encoder"] == (9 * 9 * 8 + 8) + 3 * (8 * 9 * 8 + 8)
    member = RewardMember((9, 32, 32), 2, 16, num_filters=8)
    assert member.encoder.repr_dim == 8 * 9 * 9 and member.head[0].in_features == 8 * 9 * 9 + 2


def batch(n=8, action_dim=2, seed=0):
    rng = np.random.default_rng(seed)
    return {"obs": rng.integers(0, 256, (n, *OBS), dtype=np.uint8),
            "next_obs": rng.integers(0, 256, (n, *OBS), dtype=np.uint8),
            "action": rng.uniform(-1, 1, (n, action_dim)).astype(np.float32),
            "reward": rng.uniform(0, 1, n).astype(np.float32), "discount": np.full(n, 0.99, np.float32)}


def small_agent(**kw):
    return DrQV2Agent(OBS, (2,), "cpu", feature_dim=16, hidden_dim=32, **kw)


def snapshot(module):
    return [p.detach().clone() for p in module.parameters()]


def changed(before, module):
    return any(not torch.equal(a, b) for a, b in zip(before, module.parameters()))


def test_encoder_is_trained_by_critic_loss_only():
    agent = small_agent()
    b = agent.to_batch(batch())
    obs = agent.encode(random_shift(b["obs"]))
    enc, act = snapshot(agent.encoder), snapshot(agent.actor)
    agent.update_actor(obs.detach(), step=10_000)
    assert not changed(enc, agent.encoder) and changed(act, agent.actor)
    with torch.no_grad():
        next_obs = agent.encode(b["next_obs"])
    critic = snapshot(agent.critic)
    agent.update_critic(obs, b["action"], b["reward"], b["discount"], next_obs, step=10_000)
    assert changed(enc, agent.encoder) and changed(critic, agent.critic)
    assert all(id(p) not in {id(q) for g in agent.actor_opt.param_groups for q in g["params"]}
               for p in agent.encoder.parameters())


def test_target_critic_is_an_ema_of_the_critic():
    agent = small_agent(critic_target_tau=0.01)
    before = snapshot(agent.critic_target)
    agent.update(batch(), step=10_000)
    for old, target, online in zip(before, agent.critic_target.parameters(), agent.critic.parameters()):
        torch.testing.assert_close(target, 0.99 * old + 0.01 * online)


def drqv2_shift_by_grid_sample(x, pad, shift):
    """DrQ-v2's formulation: replicate pad, then bilinear grid_sample on an integer-shifted grid."""
    n, _, h, w = x.shape
    x = F.pad(x, (pad,) * 4, mode="replicate")
    eps = 1.0 / (h + 2 * pad)
    arange = torch.linspace(-1.0 + eps, 1.0 - eps, h + 2 * pad)[:h]
    base = torch.stack([arange.unsqueeze(0).repeat(h, 1), arange.unsqueeze(1).repeat(1, h)], dim=2)
    offset = torch.stack([shift[:, 1], shift[:, 0]], dim=1).float() * 2.0 / (h + 2 * pad)
    grid = base.unsqueeze(0) + offset[:, None, None, :]
    return F.grid_sample(x, grid, padding_mode="zeros", align_corners=False)


def test_random_shift_equals_drqv2_grid_sample():
    x = torch.randint(0, 256, (6, 9, 84, 84), dtype=torch.uint8)
    shift = torch.tensor([[0, 0], [8, 8], [4, 4], [0, 8], [3, 7], [8, 1]])
    ours = random_shift(x, 4, shift).float()
    theirs = drqv2_shift_by_grid_sample(x.float(), 4, shift)
    torch.testing.assert_close(ours, theirs, atol=1e-2, rtol=0)  # grid_sample adds float rounding
    assert torch.equal(ours[2], x[2].float())  # offset (4, 4) is the identity


def test_truncated_normal_clips_noise_and_actions():
    dist = TruncatedNormal(torch.full((10_000,), 0.9), torch.full((10_000,), 1.0))
    sample = dist.sample(clip=0.3)
    assert sample.max() < 1.0 and sample.min() >= 0.6 - 1e-6
    assert (sample.max() - 1.0).abs() < 1e-5 + 1e-6


def test_std_schedule():
    assert schedule_value("linear(1.0,0.1,100000)", 0) == 1.0
    assert schedule_value("linear(1.0,0.1,100000)", 50_000) == pytest.approx(0.55)
    assert schedule_value("linear(1.0,0.1,100000)", 10**7) == pytest.approx(0.1)
    assert schedule_value(0.2, 5) == 0.2
    with pytest.raises(DrqPrefError, match="stddev_schedule"):
        schedule_value("cosine(1,2)", 0)


def test_uniform_actions_during_exploration_then_policy():
    agent = small_agent(num_expl_steps=100)
    obs = batch(1)["obs"][0]
    early = np.array([agent.act(obs, step=5, eval_mode=False) for _ in range(200)])
    assert early.min() < -0.8 and early.max() > 0.8  # uniform over [-1, 1]
    a, b = agent.act(obs, step=1000, eval_mode=True), agent.act(obs, step=1000, eval_mode=True)
    np.testing.assert_array_equal(a, b)  # eval is the deterministic mean


@pytest.mark.parametrize("precision, channels_last", [("fp32", False), ("fp32", True), ("bf16", True)])
def test_precisions_and_layouts_agree(precision, channels_last):
    torch.manual_seed(0)
    ref = small_agent(precision="fp32", channels_last=False, seed=3)
    other = small_agent(precision=precision, channels_last=channels_last, seed=3)
    obs = torch.as_tensor(batch(4)["obs"])
    with torch.no_grad():
        f_ref, f_other = ref.encode(obs).float(), other.encode(obs).float()
    tol = 1e-4 if precision == "fp32" else 5e-2
    torch.testing.assert_close(f_other, f_ref, atol=tol * f_ref.abs().max().item(), rtol=0)
    metrics = other.update(batch(), step=10_000)
    assert all(np.isfinite(v) for v in metrics.values())


def test_bad_precision_and_device():
    with pytest.raises(DrqPrefError, match="unknown precision 'fp8'"):
        small_agent(precision="fp8")
    if not torch.cuda.is_available():
        with pytest.raises(DrqPrefError, match="no CUDA GPU"):
            DrQV2Agent(OBS, (2,), "cuda")


def test_compiled_agent_learns_like_the_eager_one_without_recompiling():
    """compile=true: same state_dict keys (checkpoints interchange), the same updates up to float error, and
    no new graph while the exploration std moves along its schedule (a float std would cost a recompile)."""
    from torch._dynamo.utils import counters

    eager, compiled = small_agent(seed=3), small_agent(seed=3, compile=True)
    assert list(compiled.state_dict()["critic"]) == list(eager.state_dict()["critic"])
    graphs = []
    for step in (10_000, 10_002):
        torch.manual_seed(step)
        m_eager = eager.update(batch(seed=step), step)
        torch.manual_seed(step)
        m_compiled = compiled.update(batch(seed=step), step)
        graphs.append(counters["stats"]["unique_graphs"])
        assert m_compiled["critic_loss"] == pytest.approx(m_eager["critic_loss"], rel=1e-3, abs=1e-5)
    for p_eager, p_compiled in zip(eager.critic.parameters(), compiled.critic.parameters()):
        torch.testing.assert_close(p_compiled, p_eager, atol=1e-4, rtol=1e-3)
    for step in (20_000, 60_000):
        compiled.update(batch(seed=step), step)
        graphs.append(counters["stats"]["unique_graphs"])
    assert graphs[0] > 0 and len(set(graphs)) == 1, graphs


def test_state_vector_agent_has_no_encoder_and_learns():
    """A 1-d obs_shape (simulator states, for diagnostics) uses the same actor and critic with no conv encoder
    and no image shift."""
    agent = DrQV2Agent((5,), (2,), "cpu", feature_dim=16, hidden_dim=32, seed=0)
    assert agent.param_counts()["encoder"] == 0 and agent.encoder.repr_dim == 5
    rng = np.random.default_rng(0)
    states = {"obs": rng.normal(size=(8, 5)).astype(np.float32), "next_obs": rng.normal(size=(8, 5)).astype(np.float32),
              "action": rng.uniform(-1, 1, (8, 2)).astype(np.float32), "reward": np.ones(8, np.float32),
              "discount": np.full(8, 0.99, np.float32)}
    before = snapshot(agent.critic)
    metrics = agent.update(states, step=10_000)
    assert all(np.isfinite(v) for v in metrics.values())
    assert any(not torch.equal(a, b) for a, b in zip(before, snapshot(agent.critic)))
    assert agent.act(states["obs"][0], step=10_000, eval_mode=True).shape == (2,)


def test_precision_auto_is_fp32_everywhere_and_bf16_is_opt_in(monkeypatch, capsys):
    """auto is the official code's fp32 on every device, native bf16 or not; bf16 asked for where it is emulated
    is kept with one warning (it is about 10x slower than fp32 on an AVX2-only CPU)."""
    from drq_pref.foundations import machine

    assert machine.bf16_emulated("cpu", ["sse2", "avx2", "amx_bf16"]) is None
    assert machine.bf16_emulated("cpu", ["sse2", "avx512f", "avx512_bf16"]) is None
    assert "neither AMX-BF16 nor AVX512-BF16" in machine.bf16_emulated("cpu", ["sse2", "avx2", "avx512f"])
    monkeypatch.setattr(machine, "_warned", set())
    monkeypatch.setattr(machine, "cpu_flags", lambda: ["sse2", "avx512f", "amx_bf16"])  # bf16 native
    assert DrQV2Agent(OBS, (1,), "cpu", feature_dim=8, hidden_dim=16, precision="auto").precision == "fp32"
    assert machine.resolve_precision("bf16", "cpu") == "bf16" and not capsys.readouterr().err
    monkeypatch.setattr(machine, "cpu_flags", lambda: ["sse2", "avx2"])  # bf16 emulated
    assert machine.resolve_precision("auto", "cpu") == "fp32"
    assert machine.resolve_precision("bf16", "cpu") == "bf16" and machine.resolve_precision("bf16", "cpu") == "bf16"
    warnings = capsys.readouterr().err.strip().splitlines()
    assert len(warnings) == 1 and "precision=bf16 is emulated here" in warnings[0] and "fp32 is faster" in warnings[0]
    with pytest.raises(DrqPrefError, match="unknown precision 'fp8'"):
        machine.resolve_precision("fp8", "cpu")


def test_tf32_follows_the_setting_and_is_reported():
    """tf32=true is torch 1.11's default (TF32 in CUDA matmuls and cuDNN convolutions); false is strict fp32."""
    from drq_pref.foundations.machine import set_tf32

    before = torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32
    try:
        assert set_tf32(True) == {"tf32_matmul": True, "tf32_cudnn": True}
        assert set_tf32(False) == {"tf32_matmul": False, "tf32_cudnn": False}
        assert not torch.backends.cuda.matmul.allow_tf32 and not torch.backends.cudnn.allow_tf32
    finally:
        torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32 = before


def test_device_auto_says_so_when_it_trains_on_the_cpu_beside_a_gpu(monkeypatch, capsys):
    """A GPU the driver knows of but torch cannot use (a CPU build, a hidden device) is one warning line at
    start, never a silent CPU run; device=cuda without CUDA is refused."""
    from drq_pref.rl import agent as agent_module
    from drq_pref.foundations import machine

    monkeypatch.setattr(machine, "_warned", set())
    if not machine.nvidia_gpus():
        assert machine.why_no_cuda() is None  # no GPU on this machine: nothing to say
    if torch.cuda.is_available():
        pytest.skip("torch sees a GPU here")
    monkeypatch.setattr(machine, "nvidia_gpus", lambda: ["0000:01:00.0"])
    assert agent_module.resolve_device("auto").type == "cpu" and agent_module.resolve_device("auto").type == "cpu"
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "device=auto trains on the CPU although this machine has an NVIDIA GPU" in lines[0]
    with pytest.raises(DrqPrefError, match="torch sees no CUDA GPU here"):
        agent_module.resolve_device("cuda")
