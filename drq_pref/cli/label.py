"""`drq-pref-label RUN_DIR`: the labelling page for a `teacher=human` run, served on its own.

Start it before or after the trainer (with `teacher.human.serve=false`), stop and start it at will: labels live
in RUN_DIR/labels/labels.sqlite, not in the service. `--export FILE` writes every answer as CSV and exits.
`--export-dataset DIR` writes the run's labelled pairs as a preference dataset (docs/dataset.md) and exits: any
learned-reward run, a `teacher=human` one with every label in its label store, a scripted teacher's from its
preference store.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="drq-pref-label", description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--host", default="127.0.0.1", help="any address but loopback requires a token")
    parser.add_argument("--port", type=int, default=8765, help="0 picks a free port")
    parser.add_argument("--token", default=None, help="default: none on loopback, a random one elsewhere")
    exports = parser.add_mutually_exclusive_group()
    exports.add_argument("--export", type=Path, metavar="CSV", help="write every label to CSV and exit")
    exports.add_argument("--export-dataset", type=Path, metavar="DIR",
                         help="write the labelled pairs as a preference dataset (docs/dataset.md) and exit")
    args = parser.parse_args(argv)
    from drq_pref.foundations.errors import DrqPrefError, exit_with_error

    import sqlite3

    try:
        run(args)
    except (DrqPrefError, sqlite3.Error, OSError) as exc:
        exit_with_error("drq-pref-label", exc)
    except KeyboardInterrupt:
        sys.exit(130)


def run(args: argparse.Namespace) -> None:
    from drq_pref.foundations.errors import DrqPrefError
    from drq_pref.human.label_db import LabelDB
    from drq_pref.human.service import LabelService, label_dir

    if not args.run_dir.is_dir():
        raise DrqPrefError(f"{args.run_dir} is not a run directory")
    if args.export_dataset:
        dataset = export_run(args.run_dir, args.export_dataset)
        print(f"{len(dataset)} pairs, {dataset.meta['counts']['labels']} labels written to {args.export_dataset}")
        return
    store = label_dir(args.run_dir) / "labels.sqlite"
    if args.export:
        if not store.exists():
            raise DrqPrefError(f"{args.run_dir} has no labels yet ({store} does not exist)")
        if args.export.exists():
            raise DrqPrefError(f"{args.export} exists; choose another file (nothing was overwritten)")
        print(f"{LabelDB(store).export_csv(args.export)} labels written to {args.export}")
        return
    if not 0 <= args.port <= 65535:
        raise DrqPrefError(f"--port must be in 0..65535, got {args.port}")
    service = LabelService(args.run_dir, args.host, args.port, args.token)
    print(f"labelling {args.run_dir} at {service.url}", flush=True)
    service.serve_forever()


def export_run(run_dir: Path, out_dir: Path) -> Any:
    """The pairs of a run's newest checkpoint (its replay buffer and preference store) as a preference dataset in
    `out_dir`, with every label: a `teacher=human` run's from its label store (each with annotator and time), a
    scripted teacher's from the store (one a pair, the teacher as annotator). Returns the written Dataset."""
    from drq_pref.foundations.errors import DrqPrefError
    from drq_pref.preference.dataset import refuse_existing, scripted_labels, write_dataset
    from drq_pref.run.run_state import read_config
    from drq_pref.run.saved_state import SavedState

    run_dir, out_dir = Path(run_dir), Path(out_dir)
    read_config(run_dir)  # not a run: said before anything else
    refuse_existing(out_dir)  # before a checkpoint of gigabytes is read
    saved = SavedState(run_dir)
    cfg, feedback = saved.config, saved.feedback_state
    try:
        store, buffer = saved.preference_store(), saved.replay()
        teacher = str(cfg.teacher.name)
        meta_out = {"task": cfg.task_name, "action_repeat": cfg.action_repeat, "image_size": cfg.image_size,
                    "render_quality": cfg.render_quality, "run_dir": str(run_dir.resolve()),
                    "checkpoint_frame": saved.frame, "method": saved.meta.get("method"), "seed": cfg.get("seed"),
                    "teacher": teacher, "labels_from": "label store" if teacher == "human" else "preference store"}
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise DrqPrefError(f"{run_dir}'s checkpoint does not fit its run_info.json ({type(exc).__name__}: "
                           f"{exc})") from None
    if teacher == "human":
        labels = human_labels(run_dir, store)
    else:
        session, frame = session_of_pairs(run_dir, store, int(feedback.get("sessions", 0)))
        labels = scripted_labels(store, teacher, session, frame)
    return write_dataset(out_dir, buffer, store, meta_out, labels)


def session_of_pairs(run_dir: Path, store: Any, sessions: int) -> tuple[Any, Any]:
    """Each stored pair's feedback session and frame, from feedback.csv: session k kept `labels_session` pairs,
    stored after those of the sessions before it (only sessions the checkpoint had run count)."""
    import numpy as np

    from drq_pref.foundations.errors import DrqPrefError
    from drq_pref.foundations.files import read_rows

    try:
        rows = {int(r["session"]): (int(r["frame"]), int(r["labels_session"]))
                for r in read_rows(run_dir / "feedback.csv")}
    except (KeyError, TypeError, ValueError) as exc:
        raise DrqPrefError(f"{run_dir}/feedback.csv is unreadable ({type(exc).__name__}: {exc})") from None
    kept = [(s, *rows[s]) for s in sorted(rows) if s <= sessions]
    count = sum(k for _, _, k in kept)
    if count != len(store):
        raise DrqPrefError(f"{run_dir}/feedback.csv's sessions 1..{sessions} kept {count} labels, but the "
                           f"checkpoint's preference store holds {len(store)}: the log is not this checkpoint's")
    session = np.repeat(np.array([s for s, _, _ in kept], np.int64), [k for _, _, k in kept])
    frame = np.repeat(np.array([f for _, f, _ in kept], np.int64), [k for _, _, k in kept])
    return session, frame


def human_labels(run_dir: Path, store: Any) -> Any:
    """A `teacher=human` run's labels of each stored pair, read from its label store: every answer to the pair
    (several people's come along), its session and frame. Stored pairs are found in publishing order; a pair
    whose every answer was a skip never reached the store."""
    import sqlite3

    import numpy as np

    from drq_pref.foundations.errors import DrqPrefError
    from drq_pref.human.label_db import read_store
    from drq_pref.human.service import label_dir
    from drq_pref.preference.dataset import LabelTable

    path = label_dir(run_dir) / "labels.sqlite"
    if not path.is_file():
        raise DrqPrefError(f"{run_dir} is a teacher=human run without its label store ({path} does not exist)")
    try:
        view = read_store(path)
    except sqlite3.Error as exc:
        raise DrqPrefError(f"{path} is not a label store this version reads ({exc})") from None
    answered = lambda pair: any(a.choice != "skip" for a in view.labels.get(pair[:2], []))  # noqa: E731
    table = LabelTable(np.zeros(len(store), np.int64), np.zeros(len(store), np.int64))
    j = 0
    for i, (a, b) in enumerate(zip(store.starts_1.tolist(), store.starts_2.tolist())):
        while j < len(view.pairs) and not ((view.pairs[j].start_1, view.pairs[j].start_2) == (a, b)
                                           and answered(view.pairs[j])):
            j += 1
        if j == len(view.pairs):
            raise DrqPrefError(f"pair {i} of the checkpoint's preference store (starts {a}, {b}) is not in {path}: "
                               f"the label store is not this run's")
        pair = view.pairs[j]
        table.session[i], table.frame[i] = pair.session, pair.frame
        for answer in view.labels[(pair.session, pair.idx)]:
            table.add(i, answer.annotator, answer.choice, answer.submitted)
        j += 1
    return table


if __name__ == "__main__":
    main()
