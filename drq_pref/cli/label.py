"""`drq-pref-label RUN_DIR`: the labelling page for a `teacher=human` run, served on its own.

Start it before or after the trainer (with `teacher.human.serve=false`), stop and start it at will: labels live
in RUN_DIR/labels/labels.sqlite, not in the service. `--export FILE` writes every answer as CSV and exits.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="drq-pref-label", description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--host", default="127.0.0.1", help="any address but loopback requires a token")
    parser.add_argument("--port", type=int, default=8765, help="0 picks a free port")
    parser.add_argument("--token", default=None, help="default: none on loopback, a random one elsewhere")
    parser.add_argument("--export", type=Path, metavar="CSV", help="write every label to CSV and exit")
    args = parser.parse_args(argv)
    from drq_pref.foundations.errors import DrqPrefError

    import sqlite3

    try:
        run(args)
    except (DrqPrefError, sqlite3.Error, OSError) as exc:
        print(f"drq-pref-label: error: {exc}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        sys.exit(130)


def run(args: argparse.Namespace) -> None:
    from drq_pref.foundations.errors import DrqPrefError
    from drq_pref.human.label_db import LabelDB
    from drq_pref.human.service import LabelService, label_dir

    if not args.run_dir.is_dir():
        raise DrqPrefError(f"{args.run_dir} is not a run directory")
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


if __name__ == "__main__":
    main()
