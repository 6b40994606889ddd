"""Does the pixel reward ensemble learn the oracle's preferences?

Fills a replay buffer with pixel episodes (random actions, as the seed frames of a run), draws `--labels`
training pairs and as many held-out pairs of `--segment`-step segments, labels both with the oracle teacher,
trains the ensemble for `--epochs` passes on the training pairs, and reports how often the ensemble's preference
agrees with the oracle on the held-out pairs (equal-preference pairs left out), every `--eval-every` epochs and
split by how far apart the two true returns lie. Target: >= 80 %.

`--behaviour FILE` (from `scripts/make_behaviour_policies.py`) fills the buffer from a mix of random episodes and
episodes of state-based policies saved at several points of their training, like the replay of a run whose
policy has started to move; without it every episode is random actions. `--state-reference` also fits a small
MLP Bradley–Terry model on the simulator states of the same pairs: an estimate of how learnable the labelled
set is for a learner that sees everything the reward depends on.

Training regularisers, each a flag: the paper's temporal augmentation (`--aug-ratio` τ crops of a window
`--time-shift` wider on each side, `--crop` steps of length jitter) and DrQ's random image shift
(`--image-shift` pad, the trainer's `reward.image_shift`); `--optimizer-step` picks how the members share their
Adam (`reward.optimizer_step`). With `--checkpoint FILE` the ensemble, its optimizer
and the RNG are saved at every evaluation and a rerun with the same arguments continues from there (the buffer
and the pairs are rebuilt bit for bit from the seed).

    python scripts/make_behaviour_policies.py --task walker_walk --steps 60000 --out runs/behaviour/walker_walk.pt
    python scripts/check_reward_agreement.py --behaviour runs/behaviour/walker_walk.pt --image-shift 0 \
        --out docs/results/reward_agreement.json                       # the paper's setting, mixed replay
    python scripts/check_reward_agreement.py --epochs 0 --state-reference    # random episodes: how learnable?
    python scripts/check_reward_agreement.py --labels 20 --episodes 4 --epochs 2   # a quick look
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from drq_pref import ReplayBuffer, ScriptedTeacher, make_env
from drq_pref.rl.agent import resolve_device
from drq_pref.run.allocator import keep_freed_memory
from drq_pref.run.checkpoint import load_data
from drq_pref.preference.preference_store import PreferenceStore
from drq_pref.preference.reward import RewardEnsemble, bradley_terry
from drq_pref.preference.reward_learning import train_reward
from _random_episodes import fill_with_random_episodes


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="walker_walk")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--labels", type=int, default=200)
    parser.add_argument("--held-out", type=int, help="held-out pairs (default: as many as --labels); more pairs "
                        "cost only inference and narrow the agreement's error")
    parser.add_argument("--segment", type=int, default=50)
    parser.add_argument("--epochs", type=int, default=20, help="0: only collect, label and --state-reference")
    parser.add_argument("--eval-every", type=int, default=5, help="epochs between held-out evaluations")
    parser.add_argument("--members", type=int, default=3)
    parser.add_argument("--optimizer-step", default="per_member", choices=["per_member", "joint"],
                        help="reward.optimizer_step: one Adam step per member (the official code) or one for all")
    parser.add_argument("--aug-ratio", type=int, default=10, help="tau; 1 with shift and crop 0 = no temporal aug")
    parser.add_argument("--time-shift", type=int, default=2)
    parser.add_argument("--crop", type=int, default=2)
    parser.add_argument("--image-shift", type=int, default=0, help="random-shift pad (reward.image_shift); 0 = none")
    parser.add_argument("--precision", default="bf16")
    parser.add_argument("--device", default="auto")
    parser.add_argument("--threads", type=int, default=0, help="torch threads; 0 = torch's default")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--behaviour", type=Path, help="policy snapshots from scripts/make_behaviour_policies.py")
    parser.add_argument("--state-reference", action="store_true")
    parser.add_argument("--checkpoint", type=Path)
    parser.add_argument("--out", type=Path)
    return parser.parse_args()


def agreement_by_gap(p_second: np.ndarray, targets: np.ndarray, gaps: np.ndarray) -> dict:
    """Agreement on decided pairs, overall and per quartile of the true-return gap |R1 - R2|."""
    decided = targets != 0.5
    hits = (p_second[decided] > 0.5) == (targets[decided] == 1.0)
    gaps = gaps[decided]
    edges = np.quantile(gaps, [0, 0.25, 0.5, 0.75, 1.0])
    quartiles = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        inside = (gaps >= lo) & (gaps <= hi)
        quartiles.append({"gap_from": float(lo), "gap_to": float(hi), "agreement": float(hits[inside].mean())})
    return {"agreement": float(hits.mean()), "pairs": int(decided.sum()), "by_gap_quartile": quartiles}


def episode_returns(buffer: ReplayBuffer) -> list[float]:
    return [float(buffer.window(start, length, "true_reward")[0].sum()) for start, length in buffer.episodes()]


def state_reference(buffer: ReplayBuffer, store: PreferenceStore, test_1: np.ndarray, test_2: np.ndarray,
                    test_targets: np.ndarray, segment: int, seed: int, epochs: int = 20) -> dict:
    """Held-out agreement of an MLP (256-256-1, tanh) Bradley–Terry model fitted to the same training pairs from
    the simulator state after each transition (what the true reward is computed from)."""
    torch.manual_seed(seed)
    states = lambda starts: torch.as_tensor(buffer.window(starts, segment, "physics")[0], dtype=torch.float32)  # noqa: E731
    x1, x2 = states(store.starts_1), states(store.starts_2)
    mean, std = x1.flatten(0, 1).mean(0), x1.flatten(0, 1).std(0) + 1e-6
    net = torch.nn.Sequential(torch.nn.Linear(x1.shape[-1], 256), torch.nn.ReLU(), torch.nn.Linear(256, 256),
                              torch.nn.ReLU(), torch.nn.Linear(256, 1), torch.nn.Tanh())
    opt = torch.optim.Adam(net.parameters(), lr=3e-4)
    returns = lambda x: net((x - mean) / std).sum((1, 2))  # noqa: E731
    target = torch.as_tensor(store.targets)
    curve = []
    for epoch in range(1, epochs + 1):
        order = torch.randperm(len(target))
        for lo in range(0, len(order), 16):
            i = order[lo:lo + 16]
            logits = torch.stack([returns(x1[i]), returns(x2[i])], -1)
            loss, _ = bradley_terry(logits, target[i])
            opt.zero_grad()
            loss.backward()
            opt.step()
        if epoch % 5 == 0:
            with torch.no_grad():
                second = (returns(states(test_2)) > returns(states(test_1))).numpy()
            decided = test_targets != 0.5
            curve.append({"epoch": epoch, "agreement": float(np.mean(second[decided] == (test_targets[decided] == 1)))})
    return {"model": "MLP 256-256-1 on simulator states, Adam 3e-4, batch 16", "curve": curve}


def main() -> None:
    args = parse_args()
    keep_freed_memory()
    if args.threads:
        torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)
    torch.manual_seed(args.seed)

    env = make_env(args.task, seed=args.seed, render_quality="fast")
    buffer = ReplayBuffer(args.episodes * (env.episode_length + 1), env.observation_spec().shape,
                          env.action_spec().shape, 3, 1)
    policies = [None]
    if args.behaviour:
        from make_behaviour_policies import load_policies, state_features

        def acting(agent):  # the snapshot's policy at its smallest exploration noise
            return lambda ts: agent.act(state_features(ts.physics), 10**9, eval_mode=False)
        policies += [acting(agent) for agent in load_policies(args.behaviour).values()]
    start = time.time()
    episode_policy = fill_with_random_episodes(env, buffer, args.episodes, rng, policies)
    collect_s = time.time() - start
    shift, window = args.time_shift, args.segment + 2 * args.time_shift

    def pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
        episodes = buffer.episodes()
        pick = rng.integers(0, len(episodes), size=2 * n)
        starts = np.array([episodes[i][0] + shift + rng.integers(0, episodes[i][1] - window + 1) for i in pick])
        return starts[:n], starts[n:]

    teacher = ScriptedTeacher.preset("oracle")
    train_1, train_2 = pairs(args.labels)
    labels = teacher.label(buffer.window(train_1, args.segment, "true_reward")[0],
                           buffer.window(train_2, args.segment, "true_reward")[0])
    store = PreferenceStore(args.segment, shift)
    store.add(train_1[labels.kept], train_2[labels.kept], labels.targets)
    test_1, test_2 = pairs(args.held_out or args.labels)
    returns_1 = buffer.window(test_1, args.segment, "true_reward")[0].sum(-1)
    returns_2 = buffer.window(test_2, args.segment, "true_reward")[0].sum(-1)
    truth = teacher.label(buffer.window(test_1, args.segment, "true_reward")[0],
                          buffer.window(test_2, args.segment, "true_reward")[0])
    test_1, test_2 = test_1[truth.kept], test_2[truth.kept]
    gaps = np.abs(returns_1 - returns_2)[truth.kept]
    held_out = (*buffer.window(test_1, args.segment, "obs", "action"), *buffer.window(test_2, args.segment, "obs", "action"))

    reference = (state_reference(buffer, store, test_1, test_2, truth.targets, args.segment, args.seed)
                 if args.state_reference else None)
    ensemble = RewardEnsemble(env.observation_spec().shape, env.action_spec().shape[0], resolve_device(args.device),
                              ensemble_size=args.members, precision=args.precision, image_shift=args.image_shift)
    # what the checkpoint must agree on: more epochs, another evaluation step or thread count may continue it
    same = {k: str(v) for k, v in vars(args).items() if k not in ("checkpoint", "out", "epochs", "eval_every", "threads")}
    curve, done_epochs, train_s = [], 0, 0.0
    if args.checkpoint and args.checkpoint.exists():
        state = load_data(args.checkpoint)  # data only, as a run's checkpoint
        saved = state["args"]  # flags added since the checkpoint was made count as off
        if saved != {k: v for k, v in same.items() if k in saved or v not in ("None", "False")}:
            raise SystemExit(f"{args.checkpoint} was made with other arguments: {state['args']}")
        ensemble.load_state_dict(state["ensemble"])
        rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])
        curve, done_epochs, train_s = state["curve"], state["epochs"], state["train_s"]
        print(f"resumed at epoch {done_epochs}")
    while done_epochs < args.epochs:
        epochs = min(args.eval_every, args.epochs - done_epochs)
        start = time.time()
        train_acc = train_reward(ensemble, store, buffer, epochs, 16, args.aug_ratio, args.crop, rng,
                                 optimizer_step=args.optimizer_step).accuracy
        train_s += time.time() - start
        done_epochs += epochs
        point = {"epoch": done_epochs, "train_accuracy": train_acc, "train_s": train_s,
                 **agreement_by_gap(ensemble.preference_probabilities(*held_out).mean(0), truth.targets, gaps)}
        curve.append(point)
        print(json.dumps({k: v for k, v in point.items() if k != "by_gap_quartile"}), flush=True)
        if args.checkpoint:
            tmp = args.checkpoint.with_suffix(".tmp")
            torch.save({"args": same,
                        "ensemble": ensemble.state_dict(), "rng": rng.bit_generator.state,
                        "torch_rng": torch.get_rng_state(), "curve": curve, "epochs": done_epochs,
                        "train_s": train_s}, tmp)
            tmp.replace(args.checkpoint)
    final = curve[-1] if curve else {"pairs": int((truth.targets != 0.5).sum())}  # --epochs 0: the reference only
    flags = [f"--{k.replace('_', '-')}" + ("" if v is True else f" {v}") for k, v in vars(args).items()
             if k not in ("out", "checkpoint") and v is not None and v is not False]
    result = {"command": "python scripts/check_reward_agreement.py " + " ".join(flags),
              "task": args.task, "train_pairs": len(store), "held_out_pairs": final["pairs"],
              "train_accuracy": final.get("train_accuracy"), "held_out_agreement": final.get("agreement"),
              "by_gap_quartile": final.get("by_gap_quartile"), "curve": curve, "state_reference": reference,
              "episode_returns": [float(r) for r in episode_returns(buffer)], "episode_policy": episode_policy,
              "collect_s": collect_s,
              "train_s": train_s, "device": str(ensemble.device), "threads": torch.get_num_threads()}
    print(json.dumps(result, indent=2))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
