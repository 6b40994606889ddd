"""`drq-pref-reward DIR`: train a reward ensemble on a preference dataset (docs/dataset.md) offline, and judge it
on pairs held out from training.

    drq-pref-reward datasets/walker_people --holdout 0.2 --epochs 50
    drq-pref-reward datasets/own_env --task my_envs:make    # a task that imports code: named by you

The ensemble and its training are the run's (`method=pebble`'s reward settings on the dataset's task, from
configs/), each overridable below. Prints the held-out accuracy on the labels, and agreement with the true reward
where the dataset's segments carry it. The dataset is read as data from a stranger (docs/dataset.md, "Checks on
reading"): a task it names that would import a module is built only when `--task` names it too.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

PROG = "drq-pref-reward"


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a mistake on the command line is one line, `drq-pref-reward: error: ...`, exit 2 (not the
    usage text first): every refusal of the command reads alike."""

    def error(self, message: str) -> Any:
        from drq_pref.foundations.errors import exit_with_error

        exit_with_error(self.prog, message)


def setting(key: str, kind: type) -> Any:
    """An argparse type for a reward setting: the value as `kind`, range-checked as `drq-pref-train` checks the
    same key (run/settings.py), before anything is read."""
    def parse_value(text: str) -> Any:
        from drq_pref.foundations.errors import DrqPrefError
        from drq_pref.run.settings import check

        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{key} takes {'an integer' if kind is int else 'a number'}, "
                                             f"got {text!r}") from None
        try:
            check(key, value)
        except DrqPrefError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        return value
    parse_value.__name__ = key  # what argparse names in its own messages
    return parse_value


def share(text: str) -> float:
    """--holdout: a share of the pairs strictly between 0 and 1 (NaN is not one)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0 < value < 1:
        raise argparse.ArgumentTypeError(f"takes a share in (0, 1), got {text!r}")
    return value


def seed(text: str) -> int:
    """--seed: an integer >= 0 (numpy's generators take no negative seed)."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"takes an integer >= 0, got {text!r}")
    return value


def parse(argv: list[str] | None) -> argparse.Namespace:
    from drq_pref.cli.command import command_parser

    parser = command_parser(PROG, __doc__, OneLineParser)
    parser.add_argument("dataset", type=Path, help="a preference dataset's folder (docs/dataset.md)")
    parser.add_argument("--task", help="the task the dataset must be of; needed for a task that imports a module "
                                       "of its own (module:callable, gym:module:ID), whose code then runs")
    parser.add_argument("--holdout", type=share, default=0.2, help="share of the pairs held out (default 0.2)")
    parser.add_argument("--seed", type=seed, default=1, help="the seed of the held-out split and the training")
    parser.add_argument("--epochs", type=setting("reward.epochs", int),
                        help="most passes over the training pairs (default: the task's)")
    parser.add_argument("--ensemble-size", type=setting("reward.ensemble_size", int),
                        help="reward models in the ensemble (default: the run's, reward.ensemble_size)")
    parser.add_argument("--hidden-dim", type=setting("reward.hidden_dim", int),
                        help="width of each model's hidden layers (default: the run's, reward.hidden_dim)")
    parser.add_argument("--lr", type=setting("reward.lr", float),
                        help="Adam's learning rate (default: the run's, reward.lr)")
    parser.add_argument("--stop-accuracy", type=setting("reward.stop_accuracy", float),
                        help="end after an epoch above this accuracy, in (0, 1]")
    parser.add_argument("--device", default="auto", help="cpu, cuda or auto (a GPU where there is one)")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    return parser.parse_args(argv)


def reward_settings(args: argparse.Namespace, task: str) -> Any:
    from drq_pref.cli.api import compose

    given = {"epochs": args.epochs, "ensemble_size": args.ensemble_size, "hidden_dim": args.hidden_dim,
             "lr": args.lr, "stop_accuracy": args.stop_accuracy}
    return compose(task, "pebble", reward={k: v for k, v in given.items() if v is not None}).reward


def check_task(dataset: Any, given: str | None) -> None:
    """The dataset's task (already a plain name: load_dataset refuses a path), refused where the command named
    another, or where it would import a module that the command did not name itself: checked before the task's
    settings are composed, so that nothing the dataset names is imported or read as a file."""
    from drq_pref.envs.trust import check_named_task
    from drq_pref.foundations.errors import DrqPrefError

    task = dataset.meta["task"]
    if given is not None and task != given:
        raise DrqPrefError(f"preference dataset {dataset.path} is of task {task!r}, not {given!r} (--task)")
    check_named_task(task, named_in=f"dataset {dataset.path}",
                     allow="name the task yourself: drq-pref-reward DIR --task <task>", given=given)


def train_and_judge(args: argparse.Namespace) -> dict[str, Any]:
    from drq_pref.foundations.errors import DrqPrefError
    from drq_pref.preference.dataset import load_dataset

    dataset = load_dataset(args.dataset, check=lambda described: check_task(described, args.task))
    if len(dataset) < 2:
        raise DrqPrefError(f"preference dataset {args.dataset} holds {len(dataset)} labelled pair(s): a held-out "
                           f"score needs at least 2")
    rw = reward_settings(args, dataset.meta["task"])

    import numpy as np
    import torch

    from drq_pref.preference.dataset import to_replay
    from drq_pref.preference.held_out import judge, split
    from drq_pref.preference.preference_store import PreferenceStore
    from drq_pref.preference.reward import RewardEnsemble
    from drq_pref.preference.reward_learning import BradleyTerry
    from drq_pref.rl.agent import resolve_device

    buffer, store = to_replay(dataset, seed=args.seed)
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
