"""`drq-pref-reward DIR`: train a reward ensemble on a preference dataset (docs/dataset.md) offline, and judge it
on pairs held out from training.

    drq-pref-reward datasets/walker_people --holdout 0.2 --epochs 50

The ensemble and its training are the run's (`method=pebble`'s reward settings on the dataset's task, from
configs/), each overridable below. Prints the held-out accuracy on the labels, and agreement with the true reward
where the dataset's segments carry it.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

PROG = "drq-pref-reward"


def parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--holdout", type=float, default=0.2, help="share of the pairs held out (default 0.2)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--epochs", type=int, help="most passes over the training pairs (default: the task's)")
    parser.add_argument("--ensemble-size", type=int)
    parser.add_argument("--hidden-dim", type=int)
    parser.add_argument("--lr", type=float)
    parser.add_argument("--stop-accuracy", type=float, help="end after an epoch above this accuracy")
    parser.add_argument("--device", default="auto")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = parser.parse_args(argv)
    if not 0 < args.holdout < 1:
        parser.error(f"--holdout takes a share in (0, 1), got {args.holdout}")
    for name in ("epochs", "ensemble_size", "hidden_dim"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} takes 1 or more")
    return args


def reward_settings(args: argparse.Namespace, task: str) -> Any:
    from drq_pref.cli.api import compose

    given = {"epochs": args.epochs, "ensemble_size": args.ensemble_size, "hidden_dim": args.hidden_dim,
             "lr": args.lr, "stop_accuracy": args.stop_accuracy}
    return compose(task, "pebble", reward={k: v for k, v in given.items() if v is not None}).reward


def train_and_judge(args: argparse.Namespace) -> dict[str, Any]:
    import numpy as np
    import torch

    from drq_pref.foundations.errors import DrqPrefError
    from drq_pref.preference.dataset import load_dataset, to_replay
    from drq_pref.preference.held_out import judge, split
    from drq_pref.preference.preferences import PreferenceStore
    from drq_pref.preference.reward import RewardEnsemble
    from drq_pref.preference.reward_learning import BradleyTerry
    from drq_pref.rl.agent import resolve_device

    dataset = load_dataset(args.dataset)
    buffer, store = to_replay(dataset, seed=args.seed)
    if len(store) < 2:
        raise DrqPrefError(f"preference dataset {args.dataset} holds {len(store)} labelled pair(s): a held-out "
                           f"score needs at least 2")
    rw = reward_settings(args, dataset.meta["task"])
    rw.time_crop = min(rw.time_crop, store.time_shift)  # crops stay inside the dataset's windows
    rng = np.random.default_rng(args.seed)
    train, held = split(len(store), args.holdout, rng)
    part = PreferenceStore(store.segment, store.time_shift)
    part.add(store.starts_1[train], store.starts_2[train], store.targets[train])
    torch.manual_seed(args.seed)
    ensemble = RewardEnsemble.from_settings(rw, buffer.observations(np.array(0)).shape, buffer.actions.shape[1],
                                            resolve_device(args.device))
    training = BradleyTerry(rw, args.seed).train(ensemble, part, buffer, rng)
    scores = judge(ensemble, buffer, store.starts_1[held], store.starts_2[held], store.targets[held], store.segment)
    return {"dataset": str(args.dataset), "task": dataset.meta["task"], "trained_pairs": len(train),
            "held_out_pairs": len(held), "epochs": training.epochs, "train_accuracy": training.accuracy,
            **scores._asdict()}


def main(argv: list[str] | None = None) -> None:
    from drq_pref.foundations.errors import DrqPrefError, exit_with_error

    args = parse(argv)
    try:
        result = train_and_judge(args)
    except DrqPrefError as exc:
        exit_with_error(PROG, exc)
    except OSError as exc:
        exit_with_error(PROG, f"could not read {exc.filename or args.dataset}: {exc.strerror or exc}")
    if args.json:  # an undefined score (no ordered pair) is null: JSON has no NaN
        print(json.dumps({k: None if isinstance(v, float) and v != v else v for k, v in result.items()}))
        return
    truth = (f"; agreement with the true reward {result['true_reward_agreement']:.3f} on "
             f"{result['true_reward_pairs']} pairs" if result["true_reward_pairs"] else "")
    print(f"held-out accuracy {result['accuracy']:.3f} on {result['pairs']} ordered pairs of {result['held_out_pairs']} "
          f"held out (trained on {result['trained_pairs']}, {result['epochs']} epochs, train accuracy "
          f"{result['train_accuracy']:.3f}){truth}")


if __name__ == "__main__":
    main()
