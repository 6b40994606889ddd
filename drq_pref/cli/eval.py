"""`drq-pref-eval RUN_DIR`: play a trained run's policy (deterministic, as DrQ-v2 evaluates) and report its
returns, optionally filmed.

    drq-pref-eval runs/walker_walk/policer/seed_1 --episodes 10 --video walker.mp4 --size 480

The run's own settings build the env and the agent; the checkpoint's weights are loaded (the run's newest, or
`--checkpoint PATH`). Episodes are seeded as the trainer seeds its evaluations: by default the episodes are
those of the trainer's evaluation at the checkpoint's frame (the same initial states; with the same weights,
machine and thread count, the same returns). `--seed S` plays fresh episodes from seed S instead.

A run directory may be a stranger's: a task it names that would import a module (your own factory,
`module.path:callable`, or `gym:module:ID`) is built only with `--task` naming the same task, or with
`--trust-code` (which prints what it imports). Nothing else the run's settings name is imported.
"""
from __future__ import annotations

import argparse
import csv
import io
from pathlib import Path
from typing import Any

PROG = "drq-pref-eval"


def parse(argv: list[str] | None) -> argparse.Namespace:
    from drq_pref.cli.command import command_parser

    parser = command_parser(PROG, __doc__)
    parser.add_argument("run_dir", type=Path, help="the run to play: a directory drq-pref-train wrote")
    parser.add_argument("--checkpoint", type=Path, help="a checkpoint folder (default: the run's newest)")
    parser.add_argument("--episodes", type=int, default=10, help="how many episodes to play")
    parser.add_argument("--seed", type=int, help="fresh episodes from this seed (default: the trainer's)")
    parser.add_argument("--video", type=Path, help="an .mp4 of every episode")
    parser.add_argument("--size", type=int, default=256, help="the video's height and width in pixels")
    parser.add_argument("--out", type=Path, help="CSV of the returns (default: RUN_DIR/evaluations/...)")
    parser.add_argument("--device", default=None, help="cpu, cuda, ... (default: the run's own setting)")
    parser.add_argument("--task", help="the run's task, named by you: lets a task that imports code (module:callable) "
                                       "be built")
    parser.add_argument("--trust-code", action="store_true",
                        help="build whatever task the run names, importing its code (prints what it imports)")
    args = parser.parse_args(argv)
    if args.episodes < 1 or not 16 <= args.size <= 2048:
        parser.error("--episodes takes 1 or more, --size 16 to 2048")
    if args.video is not None and args.video.suffix.lower() != ".mp4":
        parser.error(f"--video writes an .mp4 file, not {args.video.name!r}")
    return args


def evaluate(args: argparse.Namespace) -> dict[str, Any]:
    from drq_pref.foundations.errors import DrqPrefError
    from drq_pref.foundations.folder import Folder
    from drq_pref.foundations.imports import one_line
    from drq_pref.rl.evaluation import play, write_video
    from drq_pref.run.saved_run import SavedRun

    run = SavedRun(args.run_dir, args.checkpoint, args.device, args.task, args.trust_code)
    state, meta, agent = run.state, run.meta, run.agent
    env = run.env(args.seed)
    step, seeding = meta.get("step", 0), f"seed {args.seed}"
    if type(step) is not int or step < 0:
        raise DrqPrefError(f"checkpoint {run.checkpoint}/meta.json has no step count (got {str(step)[:40]!r})")
    if args.seed is None:  # the trainer's evaluation at this frame: the one it played, or the one it would play
        try:
            start = state.get("eval_start")
            if isinstance(start, dict) and start.get("frame") == meta["frame"]:
                rng, seeding = start["rng"], f"the episodes of the trainer's evaluation at frame {meta['frame']}"
            else:
                rng, seeding = state["rng"]["eval_env"], f"the episodes of the trainer's next evaluation after frame {meta['frame']}"
            env.set_rng_state(rng)
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise DrqPrefError(f"checkpoint {run.checkpoint} holds no evaluation seeds this version reads "
                               f"({one_line(exc)}); --seed S plays fresh episodes") from None
    video = [] if args.video is not None else None
    rows = []
    for k, episode in enumerate(play(agent, env, args.episodes, step, film=lambda k: True, video=video,
                                     size=args.size)):
        rows.append({"episode": k + 1, "episode_return": episode.episode_return, "length": episode.length,
                     "success": episode.success})
        shown = f", success {episode.success:g}" if episode.success is not None else ""
        print(f"episode {k + 1}: return {episode.episode_return:.2f}{shown}", flush=True)
    filmed = None
    if video:  # beside an earlier evaluation's film, never over it
        films = Folder.open(args.video.parent, create=True, what="--video's folder")
        filmed = films / write_video(films, args.video.name, video, new=True)
    return {"rows": rows, "checkpoint": run.checkpoint, "frame": meta["frame"], "seeding": seeding, "video": filmed}


def write_csv(rows: list[dict[str, Any]], folder: Any, name: str) -> Path:
    """The returns as `name` in `folder`, or name_2, name_3, ... beside an earlier evaluation's: nothing is
    overwritten, and nothing is written through a link."""
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows({k: "" if v is None else v for k, v in row.items()} for row in rows)
    stem, suffix = Path(name).stem, Path(name).suffix
    return folder / folder.write_new(stem, suffix, text.getvalue().encode())


def look_before(path: Path, kind: str = "file") -> None:
    """A link where a file or folder is to be written, refused before any episode is played (nothing is made)."""
    from drq_pref.foundations.folder import Folder

    if path.parent.is_dir():
        with Folder.open(path.parent, what="folder") as folder:
            folder.expect(path.name, kind)


def out_folder(args: argparse.Namespace) -> tuple[Any, str]:
    """Where the CSV goes: `--out` as typed, or RUN_DIR/evaluations/ (made inside the run, never through a
    link there)."""
    from drq_pref.foundations.folder import Folder

    if args.out is not None:
        return Folder.open(args.out.parent, create=True, what="--out's folder"), args.out.name
    return Folder.open(args.run_dir, what="run directory").sub("evaluations", create=True), ""


def main(argv: list[str] | None = None) -> None:
    from drq_pref.foundations.errors import DrqPrefError, exit_with_error

    args = parse(argv)
    try:
        csv_to = (args.out, "file") if args.out is not None else (args.run_dir / "evaluations", "folder")
        for path, kind in (csv_to, *([(args.video, "file")] if args.video is not None else [])):
            look_before(path, kind)
        done = evaluate(args)
        rows = done["rows"]
        folder, name = out_folder(args)
        out = write_csv(rows, folder, name or f"frame_{done['frame']}.csv")
    except DrqPrefError as exc:
        exit_with_error(PROG, exc)
    except MemoryError as exc:
        exit_with_error(PROG, f"{args.run_dir}'s settings ask for more memory than this machine has ({exc})")
    except OSError as exc:
        exit_with_error(PROG, f"could not write {exc.filename or ''}: {exc.strerror or exc}")
    import numpy as np

    successes = [r["success"] for r in rows if r["success"] is not None]
    shown = f", success {float(np.mean(successes)):.2f}" if successes else ""
    filmed = f" and {done['video']}" if done["video"] else ""
    print(f"mean return {float(np.mean([r['episode_return'] for r in rows])):.2f} over {len(rows)} episodes{shown} "
          f"(checkpoint {done['checkpoint']} at frame {done['frame']}; {done['seeding']}); wrote {out}{filmed}")


if __name__ == "__main__":
    main()
