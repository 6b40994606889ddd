"""A screenshot of the labelling page for the docs: a short `teacher=human` run reaches its first session, the
page opens in headless Chromium, the clips play, the picture is taken; then SIGTERM stops the waiting trainer
(exit 143, its answers so far kept).

    python scripts/make_label_page_screenshot.py --task walker_walk --out docs/labelling_page_walker.png
    python scripts/make_label_page_screenshot.py --task window_open --out docs/labelling_page_window_open.png
"""
from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from playwright.sync_api import sync_playwright

from drq_pref.human.browser import launch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="walker_walk")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--run-dir", type=Path, default=Path("runs/label_page"))
    args = parser.parse_args()
    run_dir = args.run_dir / args.task
    if run_dir.exists():
        import shutil

        shutil.rmtree(run_dir)
    cmd = [str(Path(sys.executable).parent / "drq-pref-train"), f"task={args.task}", "method=pebble",
           "teacher.name=human", "teacher.human.port=0", "num_seed_frames=2000", "num_eval_episodes=0",
           "feedback.queries_per_session=3", "batch_size=32", "progress_bar=false", "num_threads=1",
           "render_quality=fast", "precision=bf16", f"run_dir={run_dir}"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    announced = run_dir / "labels" / "service.json"
    clips = run_dir / "labels" / "clips"
    while not (announced.exists() and len(list(clips.glob("*.jpg"))) >= 6):
        if proc.poll() is not None:
            raise SystemExit(f"the run ended: {proc.stderr.read()[-2000:]}")
        time.sleep(0.5)
    url = json.loads(announced.read_text())["url"]
    with sync_playwright() as pw:
        browser = launch(pw)
        page = browser.new_page(viewport={"width": 1180, "height": 900 if args.task == "window_open" else 700})
        page.goto(url + "?annotator=ana")
        page.wait_for_selector("#status:has-text('pair 1 of session 1')", timeout=120_000)
        page.wait_for_timeout(900)  # a little under a second into the clips
        args.out.parent.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(args.out), full_page=True)
        browser.close()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    print(f"screenshot: {args.out}; trainer exit {proc.returncode}: {err.strip().splitlines()[-1]}")


if __name__ == "__main__":
    main()
