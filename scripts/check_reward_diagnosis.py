"""Is a run's learned reward the bottleneck? Read a run's checkpoint and measure, on random segment pairs of its
own replay buffer, how often the stored (learned) reward orders them as the true reward does; optionally refit a
fresh ensemble on N oracle labels from the same buffer to see what that many labels can teach.

    python scripts/check_reward_diagnosis.py runs/learning_check/cartpole_balance_policer_seed1
    python scripts/check_reward_diagnosis.py RUN_DIR --refit 30:20 60:20 --out docs/results/reward_diagnosis.json

`--refit L:E`: L labelled pairs, E epochs (no early stop), the run's reward settings (members, lr, batch, τ, time
shift and crop); agreement is measured on the same held-out pairs as the stored reward.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from drq_pref.foundations.errors import DrqPrefError, exit_with_error


def random_starts(buffer, count: int, segment: int, shift: int, rng: np.random.Generator) -> np.ndarray:
    """Segment starts drawn as a feedback session draws its candidates, over every episode the buffer holds."""
    from drq_pref.preference.samplers import SamplerContext, candidate_pool

    ctx = SamplerContext(buffer, None, None, 0, rng, segment, shift, query_buffer_episodes=len(buffer.episodes()))
    return candidate_pool(ctx, count)


def agreement(pred_1: np.ndarray, pred_2: np.ndarray, true_1: np.ndarray, true_2: np.ndarray) -> float:
    decided = true_1 != true_2
    return float(np.mean((pred_2[decided] > pred_1[decided]) == (true_2[decided] > true_1[decided])))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--pairs", type=int, default=2000, help="held-out segment pairs")
    parser.add_argument("--refit", nargs="*", default=[], help="LABELS:EPOCHS for a fresh ensemble")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    try:
        report = diagnose(args)
    except DrqPrefError as exc:
        exit_with_error("reward_diagnosis", exc)
    print(json.dumps(report, indent=1))
    if args.out:
        args.out.write_text(json.dumps(report, indent=1) + "\n")


def diagnose(args: argparse.Namespace) -> dict:
    import torch

    from drq_pref.run import checkpoint
    from drq_pref.preference.preference_store import PreferenceStore
    from drq_pref.rl.replay import ReplayBuffer
    from drq_pref.preference.reward import RewardEnsemble
    from drq_pref.preference.reward_learning import train_reward
    from drq_pref.run.run_info import read_config
    from drq_pref.preference.teachers import ScriptedTeacher

    cfg = read_config(args.run_dir)
    try:
        stack, nstep, discount = cfg["frame_stack"], cfg["nstep"], cfg["discount"]
        segment, rw = cfg["feedback"]["segment"], cfg["reward"]
    except (KeyError, TypeError) as exc:
        raise DrqPrefError(f"{args.run_dir}/run_info.json does not hold a run's config ({type(exc).__name__}: "
                           f"{exc})") from None
    state, arrays, meta = checkpoint.load(args.run_dir)
    torch.set_num_threads(args.threads)
    missing = [k for k in ("replay_frames", "replay_actions") if k not in arrays]
    if not isinstance(state.get("replay"), dict) or missing:
        raise DrqPrefError(f"the checkpoint in {args.run_dir} holds no replay buffer (missing "
                           f"{', '.join(missing) or 'its replay entry'}): nothing to diagnose")
    replay, frames = state["replay"], arrays["replay_frames"]
    try:
        buffer = ReplayBuffer(replay["capacity"], (frames.shape[1] * stack, *frames.shape[2:]),
                              arrays["replay_actions"].shape[1:], stack, nstep, discount)
        buffer.load_state_dict(replay, {k.removeprefix("replay_"): v for k, v in arrays.items()})
    except (KeyError, IndexError, TypeError, ValueError) as exc:
        raise DrqPrefError(f"the checkpoint's replay buffer in {args.run_dir} does not fit its run_info.json "
                           f"({type(exc).__name__}: {exc})") from None
    rng = np.random.default_rng(args.seed)
    s1, s2 = (random_starts(buffer, args.pairs, segment, rw["time_shift"], rng) for _ in range(2))
    true_1, true_2 = buffer.window(s1, segment, "true_reward")[0].sum(1), buffer.window(s2, segment, "true_reward")[0].sum(1)
    stored = lambda s: buffer.window(s, segment, "reward")[0].sum(1)  # noqa: E731
    learned_1, learned_2 = stored(s1), stored(s2)
    held = np.arange(buffer.oldest, buffer.committed - 1)  # steps after `committed` await their prediction
    step_r, step_t = buffer.window(held, None, "reward", "true_reward")
    report = {"run_dir": str(args.run_dir), "frame": meta["frame"], "method": meta["method"],
              "transitions": int(len(held)), "segment": segment, "held_out_pairs": args.pairs,
              "stored_reward_agreement": agreement(learned_1, learned_2, true_1, true_2),
              "stored_reward_pearson_step": float(np.corrcoef(step_r, step_t)[0, 1]),
              "stored_reward_pearson_segment": float(np.corrcoef(np.r_[learned_1, learned_2],
                                                                 np.r_[true_1, true_2])[0, 1]),
              "refits": []}
    obs_1, act_1 = buffer.window(s1, segment, "obs", "action")
    obs_2, act_2 = buffer.window(s2, segment, "obs", "action")
    for spec in args.refit:
        try:
            labels, epochs = (int(v) for v in spec.split(":"))
        except ValueError:
            raise DrqPrefError(f"--refit takes LABELS:EPOCHS, got {spec!r}") from None
        torch.manual_seed(args.seed)
        a, b = (random_starts(buffer, labels, segment, rw["time_shift"], rng) for _ in range(2))
        answer = ScriptedTeacher.preset("oracle").label(buffer.window(a, segment, "true_reward")[0],
                                                        buffer.window(b, segment, "true_reward")[0])
        store = PreferenceStore(segment, rw["time_shift"])
        store.add(a[answer.kept], b[answer.kept], answer.targets)
        obs_shape = (buffer.frame_shape[0] * stack, *buffer.frame_shape[1:])
        ensemble = RewardEnsemble(obs_shape, buffer.actions.shape[1], torch.device("cpu"),
                                  rw["ensemble_size"], rw["lr"], rw["hidden_dim"], cfg["precision"])
        fit = train_reward(ensemble, store, buffer, epochs, rw["batch_size"], rw["aug_ratio"], rw["time_crop"], rng)
        p = ensemble.preference_probabilities(obs_1, act_1, obs_2, act_2).mean(0)
        report["refits"].append({"labels": labels, "epochs": epochs, "train_accuracy": fit.accuracy,
                                 "held_out_agreement": agreement(np.zeros_like(p), p - 0.5, true_1, true_2)})
        print(json.dumps(report["refits"][-1]), file=sys.stderr, flush=True)
    return report


if __name__ == "__main__":
    main()
