"""`drq-pref-label RUN_DIR`: the labelling page for a `teacher=human` run, served on its own.

Start it before or after the trainer (with `teacher.human.serve=false`), stop and start it at will: labels live
in RUN_DIR/labels/labels.sqlite, not in the service. `--export FILE` writes every answer as CSV and exits.
`--export-dataset DIR` writes the run's labelled pairs as a preference dataset (docs/dataset.md) and exits: any
learned-reward run, a `teacher=human` one with every label in its label store, a scripted teacher's from its
preference store.

`--add-annotator NAME` issues NAME a link of their own and prints it (once: the store keeps only a hash of its
key); from then on the service takes who answers from the link alone (drq_pref/human/service.py), and
`teacher.human.labels_per_pair` > 1 needs such links. It works while the service runs. `--rotate` issues a new
link for a name that has one (the old stops working), `--remove-annotator NAME` takes a link away,
`--list-annotators` says who holds one.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any


def main(argv: list[str] | None = None) -> None:
    from drq_pref.cli.command import command_parser

    parser = command_parser("drq-pref-label", __doc__)
    parser.add_argument("run_dir", type=Path, help="the teacher=human run whose clips are labelled")
    parser.add_argument("--host", default="127.0.0.1", help="any address but loopback requires a token")
    parser.add_argument("--port", type=int, default=8765, help="0 picks a free port")
    parser.add_argument("--token", default=None, help="default: none on loopback, a random one elsewhere")
    exports = parser.add_mutually_exclusive_group()
    exports.add_argument("--export", type=Path, metavar="CSV", help="write every label to CSV and exit")
    exports.add_argument("--export-dataset", type=Path, metavar="DIR",
                         help="write the labelled pairs as a preference dataset (docs/dataset.md) and exit")
    exports.add_argument("--add-annotator", metavar="NAME", help="issue NAME a link of their own, print it, exit")
    exports.add_argument("--remove-annotator", metavar="NAME", help="take NAME's link away and exit")
    exports.add_argument("--list-annotators", action="store_true", help="say who holds a link and exit")
    parser.add_argument("--rotate", action="store_true", help="with --add-annotator: a new link, the old one void")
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
    from drq_pref.foundations.folder import Folder
    from drq_pref.human.label_db import LABELS, STORE, LabelDB, label_folder
    from drq_pref.human.service import LabelService

    if not args.run_dir.is_dir():
        raise DrqPrefError(f"{args.run_dir} is not a run directory")
    if args.rotate and args.add_annotator is None:
        raise DrqPrefError("--rotate goes with --add-annotator NAME")
    if args.add_annotator is not None or args.remove_annotator is not None or args.list_annotators:
        return annotators(args)
    if args.export_dataset:
        dataset = export_run(args.run_dir, args.export_dataset)
        print(f"{len(dataset)} pairs, {dataset.meta['counts']['labels']} labels written to {args.export_dataset}")
        return
    if args.export:
        run = Folder.open(args.run_dir, what="run directory")
        if run.kind(LABELS) is None or run.sub(LABELS, what="label folder").kind(STORE) is None:
            raise DrqPrefError(f"{args.run_dir} has no labels yet ({args.run_dir / LABELS / STORE} does not exist)")
        out = Folder.open(args.export.parent, what="folder")
        rows = LabelDB(label_folder(args.run_dir)).export_csv(out, args.export.name)
        print(f"{rows} labels written to {args.export}")
        return
    if not 0 <= args.port <= 65535:
        raise DrqPrefError(f"--port must be in 0..65535, got {args.port}")
    service = LabelService(args.run_dir, args.host, args.port, args.token)
    print(f"labelling {args.run_dir} at {service.url}", flush=True)
    service.serve_forever()


def annotators(args: argparse.Namespace) -> None:
    """Issue, take away or list the run's per-annotator links (the label store is made if it is not there yet:
    a run may be given its people before its first session)."""
    from drq_pref.foundations.text import for_terminal
    from drq_pref.human.label_db import LabelDB, label_folder
    from drq_pref.human.service import ANNOUNCE

    labels = label_folder(args.run_dir, create=True)
    labels.expect(ANNOUNCE)  # a link or a FIFO where the service announces itself: refused before a key is made
    db = LabelDB(labels)
    if args.list_annotators:
        issued = db.annotators()
        for name, added in issued:
            print(f"{for_terminal(name)}\tsince {time.strftime('%Y-%m-%d %H:%M:%S', time.localtime(added))}")
        if not issued:
            print(f"no links issued for {args.run_dir}: --add-annotator NAME issues one")
        return
    if args.remove_annotator is not None:
        db.remove_annotator(args.remove_annotator)
        print(f"{for_terminal(args.remove_annotator)}'s link no longer works (their labels stay)")
        return
    key = db.add_annotator(args.add_annotator, rotate=args.rotate)
    shown = f"[{args.host}]" if ":" in args.host else args.host
    base = f"http://{shown}:{args.port}/"
    print(f"{args.add_annotator}'s link: {base}?key={key}")
    print("(shown once: only a hash of the key is kept; the key works on whatever address the service runs, no "
          "token needed)")
    if not _announced_here(args.run_dir, base):
        print("the address is the one these --host and --port give (a run's own file is never taken for it): "
              "pass the ones the service runs on (the trainer's teacher.human.host and port) if they differ",
              file=sys.stderr)


def _announced_here(run_dir: Path, base: str) -> bool:
    """Whether the service last announced in the run's labels folder was at `base` (only to say so: a handed-over
    run's service.json is never where a link comes from)."""
    from drq_pref.human.label_db import label_folder
    from drq_pref.human.service import announced_url

    url = announced_url(label_folder(run_dir))  # never a link or a FIFO: checked by annotators() first
    return url is not None and url.split("?")[0] == base


def export_run(run_dir: Path, out_dir: Path) -> Any:
    """The pairs of a run's newest checkpoint (its replay buffer and preference store) as a preference dataset in
    `out_dir`, with every label: a `teacher=human` run's from its label store (each with annotator and time), a
    scripted teacher's from the store (one a pair, the teacher as annotator). Returns the written Dataset."""
    from drq_pref.foundations.errors import DrqPrefError
    from drq_pref.preference.dataset import scripted_labels
    from drq_pref.preference.dataset_export import refuse_existing, write_dataset
    from drq_pref.run.run_info import read_config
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
    from drq_pref.foundations.folder import Folder
    from drq_pref.human.label_db import LABELS, STORE, read_store
    from drq_pref.preference.dataset import LabelTable

    path = run_dir / LABELS / STORE
    run = Folder.open(run_dir, what="run directory")
    if run.kind(LABELS) is None or run.sub(LABELS, what="label folder").kind(STORE) is None:
        raise DrqPrefError(f"{run_dir} is a teacher=human run without its label store ({path} does not exist)")
    try:
        view = read_store(run.sub(LABELS, what="label folder"))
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
