"""teacher=human end to end: a person (headless Chromium, driven with the keyboard) labels every session of a
tiny run in the page; and killing the service or the trainer at any point loses no submitted label."""
import json
import os
import re
import signal
import sqlite3
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import forked_cli
import pytest
from cli_helpers import rows
from label_helpers import open_pair, post_label, wait_for
from playwright import sync_api
from tiny_runs import TINY

from drq_pref.human.browser import launch

HUMAN = [*TINY, "method=pebble", "teacher.name=human", "teacher.human.port=0", "teacher.human.clip_size=96",
         "teacher.human.poll_seconds=0.2"]


def answers(run_dir):
    with sqlite3.connect(run_dir / "labels" / "labels.sqlite") as db:
        return db.execute("SELECT p.session, p.idx, l.choice, l.annotator FROM labels l JOIN pairs p "
                          "ON p.id = l.pair_id ORDER BY p.session, p.idx").fetchall()


def trainer(train_cmd, run_dir, *extra):
    return subprocess.Popen([*train_cmd, *HUMAN, f"run_dir={run_dir}", *extra], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)


def test_a_person_labels_every_session_in_the_browser(tmp_path, train_cmd):
    run_dir = tmp_path / "run"
    proc = trainer(train_cmd, run_dir)
    try:
        wait_for(lambda: (run_dir / "labels" / "service.json").exists(), proc)
        url = json.loads((run_dir / "labels" / "service.json").read_text())["url"]
        keys = ["ArrowLeft", "ArrowRight", "ArrowUp", "s", "=", "ArrowLeft"]
        with sync_api.sync_playwright() as pw:
            browser = launch(pw)
            page = browser.new_page(viewport={"width": 1000, "height": 720})
            page.goto(url)
            page.fill("#annotator", "tester")
            page.press("#annotator", "Tab")
            for i, key in enumerate(keys):
                session, idx = i // 3 + 1, i % 3
                page.wait_for_selector(f"#status:has-text('pair {idx + 1} of session {session}')", timeout=240_000)
                assert "Judge by" in page.inner_text("#criteria") and "upright" in page.inner_text("#criteria")
                assert page.eval_on_selector("#canvas-left", "c => c.width") == 96
                # progress of the session and of the run's label budget (TINY: 8)
                assert re.fullmatch(rf"session {session}: {idx} / 3 · {i} labels of 8 in all",
                                    page.inner_text("#progress")), page.inner_text("#progress")
                if i == 0:
                    # the clips play: the shared scrubber moves on by itself (a loaded machine may take a while)
                    page.wait_for_function("() => Number(document.getElementById('scrub').value) > 0",
                                           timeout=30_000)
                    page.screenshot(path=os.environ.get("DRQ_PREF_SCREENSHOT", str(tmp_path / "page.png")))
                page.keyboard.press(key)
            page.wait_for_selector("#waiting:not([hidden])", timeout=60_000)
            browser.close()
        _, err = proc.communicate(timeout=300)
    finally:
        proc.kill()
    assert proc.returncode == 0, err[-3000:]
    assert [(s, i, c) for s, i, c, _ in answers(run_dir)] == [
        (1, 0, "left"), (1, 1, "right"), (1, 2, "equal"), (2, 0, "skip"), (2, 1, "equal"), (2, 2, "left")]
    assert {who for *_, who in answers(run_dir)} == {"tester"}
    sessions = rows(run_dir / "feedback.csv")
    assert [int(r["labels_total"]) for r in sessions] == [3, 6]
    assert [int(r["labels_session"]) for r in sessions] == [3, 2] and [int(r["skipped"]) for r in sessions] == [0, 1]
    assert re.search(r"waiting for 3 labels at http://127\.0\.0\.1:\d+/", err)


def test_killing_the_service_or_the_trainer_loses_no_label(tmp_path, train_cmd):
    run_dir = tmp_path / "run"
    args = ["num_train_frames=1500", "feedback.max_feedback=3", "teacher.human.serve=false"]
    proc = trainer(train_cmd, run_dir, *args)
    label_cmd = [str(Path(sys.executable).parent / "drq-pref-label"), str(run_dir), "--port", "0"]
    service = None
    try:
        # the trainer publishes session 1 and waits; a separate service takes two labels, then both are killed
        wait_for(lambda: (run_dir / "labels" / "labels.sqlite").exists() and "waiting for 3" in
                 (proc.stderr.readline() if proc.poll() is None else ""), proc, what="the first session")
        service = subprocess.Popen(label_cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        url = re.search(r"at (http://\S+)", service.stdout.readline()).group(1)
        assert post_label(url, open_pair(url)["id"], "left") == 200
        assert post_label(url, open_pair(url)["id"], "right") == 200
        service.send_signal(signal.SIGKILL)
        proc.send_signal(signal.SIGKILL)
        service.wait(), proc.wait()
        assert [c for *_, c, _ in answers(run_dir)] == ["left", "right"]

        # restarted, both find the answered pairs: only the open one is asked again; its clip, damaged while
        # the run was down, is rendered again
        damaged = run_dir / "labels" / "clips" / "s0001_002_1.jpg"
        damaged.write_bytes(damaged.read_bytes()[:20])
        service = subprocess.Popen(label_cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        url = re.search(r"at (http://\S+)", service.stdout.readline()).group(1)
        proc = trainer(train_cmd, run_dir, *args, "resume=true")
        wait_for(lambda: "waiting for 1 label at" in (proc.stderr.readline() if proc.poll() is None else ""), proc,
                 what="the resumed session")
        last = open_pair(url)
        # without links a hold is a courtesy: another page is given the one open pair too (no invented page ids
        # can keep every pair from an honest page)
        assert last["idx"] == 2 and open_pair(url, "someone_else")["idx"] == 2
        from drq_pref.foundations.folder import Folder
        from drq_pref.human.clips import readable_clip

        assert readable_clip(Folder.open(damaged.parent), damaged.name)
        assert post_label(url, last["id"], "equal") == 200
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err[-3000:]
    finally:
        for p in (proc, service):
            if p is not None:
                p.kill()
    assert [(s, i, c) for s, i, c, _ in answers(run_dir)] == [(1, 0, "left"), (1, 1, "right"), (1, 2, "equal")]
    with sqlite3.connect(run_dir / "labels" / "labels.sqlite") as db:
        assert db.execute("SELECT COUNT(*) FROM pairs").fetchone() == (3,)  # the session was not drawn again
    assert [int(r["labels_session"]) for r in rows(run_dir / "feedback.csv")] == [3]
    export = tmp_path / "labels.csv"
    out = forked_cli.run([*label_cmd[:2], "--export", str(export)], capture_output=True, text=True)
    assert out.returncode == 0 and len(rows(export)) == 3


def test_two_people_label_the_same_pairs_and_their_agreement_shows(tmp_path, train_cmd):
    """k = 2: the trainer says in one line that each person needs a link of their own; two are issued while it
    waits (`drq-pref-label RUN --add-annotator`), and a client without one is refused. Two pages (two people, each
    in a browser context of their own, at their own links) are shown the same four pairs and answer them with the
    keyboard; the page, feedback.csv and drq-pref-report give the κ of this table, by hand:

        pair  ana    ben    aggregate
        0     left   left   left
        1     right  right  right
        2     equal  left   equal (a tie)
        3     skip   right  right (a skip is no vote)

    Cohen over 0–2: p_o = 2/3, p_e = (1·2 + 1·1 + 1·0)/9 = 1/3 → κ = 1/2. Fleiss over 0–2 (pair 3 has one
    vote): P̄ = (1 + 1 + 0)/3, p = (3, 2, 1)/6 → P_e = 7/18 → κ = 5/11. With the majority: ana 3/3, ben 2/3."""
    from contextlib import redirect_stdout
    from io import StringIO

    from drq_pref.cli.label import main as label_main
    from drq_pref.cli.report import main as report_main

    run_dir = tmp_path / "run"
    proc = trainer(train_cmd, run_dir, "num_train_frames=1500", "feedback.max_feedback=4",
                   "feedback.queries_per_session=4", "teacher.human.labels_per_pair=2")
    keys = {"ana": ["ArrowLeft", "ArrowRight", "ArrowUp", "s"], "ben": ["ArrowLeft", "ArrowRight", "ArrowLeft",
                                                                        "ArrowRight"]}
    try:
        wait_for(lambda: (run_dir / "labels" / "service.json").exists(), proc)
        url = json.loads((run_dir / "labels" / "service.json").read_text())["url"]
        wait_for(lambda: "--add-annotator NAME" in (proc.stderr.readline() if proc.poll() is None else ""), proc,
                 what="the line that says how to issue links")
        links = {}
        for who in keys:
            out = StringIO()
            with redirect_stdout(out):
                label_main([str(run_dir), "--add-annotator", who, "--port", url.split(":")[2].split("/")[0]])
            links[who] = re.search(r"'s link: (http://127\.0\.0\.1:\d+/\?key=\S+)", out.getvalue()).group(1)
        with pytest.raises(urllib.error.HTTPError) as refused:  # no link: not a pair, not a label, under any name
            post_label(url, 1, "left", "ana")
        assert refused.value.code == 401
        with sync_api.sync_playwright() as pw:
            browser = launch(pw)
            pages = {}
            for who in keys:  # a context each: their own storage, as two people's browsers
                page = browser.new_context(viewport={"width": 1000, "height": 720}).new_page()
                page.goto(links[who])
                pages[who] = page
            for i in range(4):
                for who, page in pages.items():
                    page.wait_for_selector(f"#status:has-text('pair {i + 1} of session 1')", timeout=240_000)
                    page.keyboard.press(keys[who][i])
                if i == 2:  # three pairs answered by both: the session's κ so far, on each page
                    wait_for(lambda: len(answers(run_dir)) == 6, proc, 60, "the sixth answer")
                    for who, mine in (("ana", "100 %"), ("ben", "67 %")):
                        pages[who].wait_for_selector(
                            f"#agreement:has-text('k = 2, 2 people: Cohen κ 0.50 · Fleiss κ 0.45 · you: {mine} with "
                            f"the majority')", timeout=30_000)
            browser.close()
        _, err = proc.communicate(timeout=300)
    finally:
        proc.kill()
    assert proc.returncode == 0, err[-3000:]
    assert sorted((i, who, c) for _, i, c, who in answers(run_dir)) == sorted(
        (i, who, {"ArrowLeft": "left", "ArrowRight": "right", "ArrowUp": "equal", "s": "skip"}[k])
        for who, ks in keys.items() for i, k in enumerate(ks))
    with sqlite3.connect(run_dir / "labels" / "labels.sqlite") as db:
        oracle = [c for (c,) in db.execute("SELECT oracle FROM pairs ORDER BY idx")]
    assert set(oracle) <= {"left", "right"} and len(oracle) == 4  # cartpole has a true reward
    oracle_share = np.mean([a == o for a, o in zip(["left", "right", "equal", "right"], oracle)])
    (row,) = rows(run_dir / "feedback.csv")
    assert (int(row["labels_session"]), int(row["skipped"]), int(row["labels_total"])) == (4, 0, 4)
    assert (float(row["annotators"]), float(row["labels_per_pair"])) == (2, 2)
    assert float(row["cohen_kappa"]) == pytest.approx(1 / 2) and float(row["fleiss_kappa"]) == pytest.approx(5 / 11)
    assert float(row["majority_agreement"]) == pytest.approx(5 / 6)
    assert float(row["oracle_agreement"]) == pytest.approx(oracle_share)
    report_main([str(tmp_path), "--reps", "10"])
    text = (tmp_path / "report" / "report.md").read_text()
    assert re.search(r"\| cartpole_balance / pebble / seed \d+ \| 1 \| 1000 \| 2 \| 2 \| 0\.5 \| 0\.455 \| 83 % \| "
                     rf"{100 * oracle_share:.0f} % \|", text), text
    assert re.search(r"\| ana \| 4 \| 1 \| 0\.5 \| 100 % \|", text), text
    assert re.search(r"\| ben \| 4 \| 0 \| 0\.5 \| 67 % \|", text), text
    summary = json.loads((tmp_path / "report" / "report.json").read_text())["agreement"]
    (run,) = summary.values()
    assert run["sessions"][0]["fleiss_kappa"] == pytest.approx(5 / 11)
