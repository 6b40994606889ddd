"""Kill test: SIGKILL a tiny policer run at random moments, resume it each time, and
check that it finishes with every feedback session exactly once, the exact label count, and logs without
duplicate or missing rows; then that its logs equal those of the same run never interrupted (deterministic=true;
wall-time columns aside).

Kills land at random times, and some are aimed: while a checkpoint is being written (`checkpoint.tmp/` exists)
and inside a feedback session (between a session's start and its feedback.csv row). `--sigterms` more stops
are SIGTERM at random moments (the run checkpoints mid-episode and exits 143).

    python scripts/check_kill.py --kills 12 --out docs/results/kill_test.json
"""
from __future__ import annotations

import argparse
import json
import random
import subprocess
import sys
import time
from pathlib import Path

from _run_logs import clockless_logs

from drq_pref.foundations.files import read_rows as rows

FRAMES, EVERY, QUERIES, MAX_FEEDBACK, SEED_FRAMES = 6000, 1000, 4, 16, 1000
# the quick preset's tiny PoLiCER, longer (more checkpoints, sessions and evaluations to be killed in)
RUN = ["preset=quick", "method=policer", "action_repeat=4", f"num_seed_frames={SEED_FRAMES}",
       "eval_every_frames=1000", "save_video=false", "progress_bar=false", "num_expl_steps=2000",
       f"num_train_frames={FRAMES}", f"feedback.every_frames={EVERY}", f"feedback.queries_per_session={QUERIES}",
       f"feedback.max_feedback={MAX_FEEDBACK}", "reward.epochs=2", "reward.aug_ratio=2", "reward.time_shift=1",
       "reward.time_crop=1", "sampler.query_buffer_episodes=3", "cer.beta0=-1000", "deterministic=true"]


def start(run_dir: Path) -> subprocess.Popen:
    resume = (run_dir / "checkpoint" / "meta.json").exists() or (run_dir / "checkpoint.old" / "meta.json").exists()
    return subprocess.Popen([sys.executable, "-m", "drq_pref.cli.train", *RUN, f"run_dir={run_dir}",
                             f"resume={str(resume).lower()}"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)


def kill_when(proc: subprocess.Popen, run_dir: Path, aim: str, rng: random.Random) -> str:
    """SIGKILL `proc` at a moment of the kind `aim`; returns what it hit ('finished' if the run ended first)."""
    deadline = time.time() + (rng.uniform(2, 20) if aim in ("random", "sigterm") else 120)
    session_frames = [SEED_FRAMES + k * EVERY for k in range(MAX_FEEDBACK // QUERIES)]
    while proc.poll() is None:
        if aim == "checkpoint" and (run_dir / "checkpoint.tmp").exists():
            break
        if aim == "session":
            # a session runs right after the episode ending at its frame, before its feedback.csv row
            train = rows(run_dir / "train.csv")
            frame = int(train[-1]["frame"]) if train else -1
            if frame in session_frames and len(rows(run_dir / "feedback.csv")) <= session_frames.index(frame):
                time.sleep(rng.uniform(0.0, 0.3))
                break
        if time.time() > deadline:
            break
        time.sleep(0.005)
    if proc.poll() is not None:
        return "finished"
    if aim == "sigterm":
        proc.terminate()
        _, err = proc.communicate()
        if proc.returncode not in (0, 143):
            raise SystemExit(f"SIGTERM did not stop the run cleanly (exit {proc.returncode}): {err[-2000:]}")
        return aim if proc.returncode == 143 else "finished"
    proc.kill()
    proc.wait()
    return aim


def check(run_dir: Path) -> dict[str, object]:
    feedback, train, evals = rows(run_dir / "feedback.csv"), rows(run_dir / "train.csv"), rows(run_dir / "eval.csv")
    sessions = [int(r["session"]) for r in feedback]
    expected_frames = [SEED_FRAMES + k * EVERY for k in range(MAX_FEEDBACK // QUERIES)]
    labels = [int(r["labels_total"]) for r in feedback]
    problems = []
    if sessions != list(range(1, len(expected_frames) + 1)):
        problems.append(f"sessions {sessions}")
    if [int(r["frame"]) for r in feedback] != expected_frames:
        problems.append(f"session frames {[r['frame'] for r in feedback]}")
    if labels != [min((k + 1) * QUERIES, MAX_FEEDBACK) for k in range(len(expected_frames))]:
        problems.append(f"labels {labels}")
    for name, log in (("train", train), ("eval", evals)):
        frames = [int(r["frame"]) for r in log]
        if frames != sorted(set(frames)):
            problems.append(f"{name}.csv rows repeated or out of order: {frames}")
    if [int(r["frame"]) for r in evals] != list(range(0, FRAMES + 1, 1000)):
        problems.append(f"eval frames {[r['frame'] for r in evals]}")
    meta = json.loads((run_dir / "checkpoint" / "meta.json").read_text())
    if meta["frame"] < FRAMES:
        problems.append(f"finished at frame {meta['frame']}")
    return {"sessions": len(sessions), "labels_total": labels[-1] if labels else 0, "problems": problems}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", type=int, default=12)
    parser.add_argument("--sigterms", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--run-dir", type=Path, default=Path("runs/kill_test"))
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    rng = random.Random(args.seed)
    reference = args.run_dir.with_name(args.run_dir.name + "_unbroken")
    import shutil

    for path in (args.run_dir, reference):
        shutil.rmtree(path, ignore_errors=True)
    unbroken = start(reference)
    _, err = unbroken.communicate()
    if unbroken.returncode != 0:
        raise SystemExit(f"the unbroken reference run failed: {err[-2000:]}")
    aims = ["checkpoint", "session", *["random"] * max(args.kills - 2, 0), *["sigterm"] * args.sigterms]
    rng.shuffle(aims)
    hits: list[str] = []
    while len([h for h in hits if h != "finished"]) < len(aims):
        proc = start(args.run_dir)
        hit = kill_when(proc, args.run_dir, aims[len(hits) % len(aims)], rng)
        hits.append(hit)
        if hit == "finished":
            if proc.returncode != 0:
                raise SystemExit(f"the run failed: {proc.stderr.read()[-2000:]}")
            if json.loads((args.run_dir / "checkpoint" / "meta.json").read_text())["frame"] >= FRAMES:
                break  # it outran the kills; the check below still holds
        print(f"kill {len(hits)}: {hit}", flush=True)
    proc = start(args.run_dir) if not (args.run_dir / "checkpoint" / "meta.json").exists() or json.loads(
        (args.run_dir / "checkpoint" / "meta.json").read_text())["frame"] < FRAMES else None
    if proc is not None:
        _, err = proc.communicate()
        if proc.returncode != 0:
            raise SystemExit(f"the final resume failed: {err[-2000:]}")
    result = {"kills": [h for h in hits if h not in ("finished", "sigterm")],
              "sigterms": hits.count("sigterm"), **check(args.run_dir),
              "resumes": json.loads((args.run_dir / "run_info.json").read_text())["resumes"]}
    got, expected = clockless_logs(args.run_dir), clockless_logs(reference)
    result["equal_to_unbroken"] = {name: got[name] == expected[name] for name in expected}
    result["rows_compared"] = {name: len(rows) for name, rows in expected.items()}
    if not all(result["equal_to_unbroken"].values()):
        result["problems"].append("logs differ from the unbroken run's")
    print(json.dumps(result, indent=1))
    if args.out:
        args.out.write_text(json.dumps(result, indent=1))
    sys.exit(1 if result["problems"] else 0)


if __name__ == "__main__":
    main()
