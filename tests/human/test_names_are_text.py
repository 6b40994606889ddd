"""Names are text: checked where they enter (the label store, the label service), escaped wherever they are
shown (a terminal, Markdown, CSV), including the names of a store handed over that no check ever saw."""
import csv
import json
import sqlite3
import time
from urllib.parse import quote

import pytest

from drq_pref.foundations.text import check_name, for_csv, for_markdown, for_terminal
from drq_pref.human.label_db import LabelDB, Rejected
from drq_pref.human.service import LabelService
from label_helpers import label_cli, request

NEWLINE = "x\nssh-ed25519 AAAAC3NzaC1lZDI1NTE5AAAAIK attacker@evil\n"  # a line of its own in any file it reaches
CLEAR = "mallory\x1b[2J\x1b[H"  # clears the screen it is printed on
OSC52 = "eve\x1b]52;c;Y3VybCBldmlsLmV4YW1wbGUgfCBzaA==\x07"  # writes the terminal's clipboard
CSI = "cy\x9b2J"  # the one-byte CSI of C1, which some terminals take as ESC [
BIDI = "ana\u202egnp.exe"  # shown right to left from the override on
TAB_FORMULA = '\t=HYPERLINK("http://evil.example","ok")'
CR_FORMULA = "\r=1+1"
HOSTILE = (NEWLINE, CLEAR, OSC52, CSI, BIDI)


@pytest.mark.parametrize("name", [*HOSTILE, "a\tb", "", "   ", "x" * 65, "zero\u200bwidth", "no\u00a0break", 7, None])
def test_a_name_with_a_control_character_or_of_no_length_is_refused(name):
    with pytest.raises(ValueError, match="printable characters"):
        check_name(name)


@pytest.mark.parametrize("name, kept", [("ana", "ana"), ("  Ana María  ", "Ana María"), ("ben.b@lab", "ben.b@lab"),
                                        ("x" * 64, "x" * 64), ("名前", "名前"), ("=1+1", "=1+1")])
def test_a_printable_name_is_kept_without_the_spaces_around_it(name, kept):
    assert check_name(name) == kept  # a formula-like name is text: it is the CSV that guards it


@pytest.mark.parametrize("name", [*HOSTILE, TAB_FORMULA, CR_FORMULA])
def test_what_a_terminal_or_markdown_is_shown_is_one_printable_run_of_text(name):
    for shown in (for_terminal(name), for_markdown(name)):
        assert shown.isprintable() and "\x1b" not in shown and "\n" not in shown
    assert for_terminal(NEWLINE) == "x\\nssh-ed25519 AAAAC3NzaC1lZDI1NTE5AAAAIK attacker@evil\\n"
    assert for_terminal(CLEAR) == "mallory\\x1b[2J\\x1b[H" and for_terminal("Ana María") == "Ana María"


def test_markdown_shows_a_name_as_written_not_as_markup():
    shown = for_markdown('b|en <img src=x onerror=alert(1)> [x](javascript:1) *a* `c` &amp; \\')
    assert shown == ('b\\|en \\<img src\\=x onerror\\=alert\\(1\\)\\> \\[x\\]\\(javascript\\:1\\) \\*a\\* \\`c\\` '
                     '\\&amp\\; \\\\')
    assert for_markdown(NEWLINE).count("\\n") == 2 and "|" not in for_markdown("a\nb").replace("\\|", "")


@pytest.mark.parametrize("cell, shown", [
    ("=HYPERLINK(1)", "'=HYPERLINK(1)"), ("+1", "'+1"), ("-1", "'-1"), ("@SUM(A1)", "'@SUM(A1)"),
    (TAB_FORMULA, "'" + TAB_FORMULA), (CR_FORMULA, "'" + CR_FORMULA), ("\uff1d1+1", "'\uff1d1+1"),
    ("ana", "ana"), (3, 3), (-1.5, -1.5), (None, None),
])
def test_a_csv_cell_that_starts_like_a_formula_is_quoted_as_text(cell, shown):
    assert for_csv(cell) == shown


def store(path):
    """A label store with one open session of two pairs, k = 1, no links."""
    path.mkdir(parents=True)
    db = LabelDB.at(path / "labels.sqlite")
    db.set_meta(task="cartpole_balance", method="pebble", fps=20, segment=5, criteria="[]")
    db.publish(1, 1000, [(0, 10, "a_1.jpg", "a_2.jpg"), (5, 20, "b_1.jpg", "b_2.jpg")], 1, ["left", "right"])
    return db


@pytest.mark.parametrize("name", HOSTILE)
def test_the_store_and_the_service_refuse_a_name_that_is_no_text(tmp_path, name):
    db = store(tmp_path / "labels")
    with pytest.raises(Rejected, match="annotator must be a name of 1 to 64 printable characters"):
        db.submit(1, "left", name)
    svc = LabelService(tmp_path, port=0).start()
    try:
        status, body = request(svc.url + "api/label", {"pair_id": 1, "choice": "left", "annotator": name})
        assert status == 400 and "printable" in json.loads(body)["error"]
        status, body = request(svc.url + f"api/next?client=p&annotator={quote(name)}", body={})
        assert status == 400 and "printable" in json.loads(body)["error"]
        assert request(svc.url + "api/label", {"pair_id": 1, "choice": "left", "annotator": " Ana María "})[0] == 200
    finally:
        svc.stop()
    assert [a.annotator for a in db.labels(1)[1][0]] == ["Ana María"]


def handed_over(run):
    """A run's label store as someone may hand it over: names written straight into it, never checked."""
    db = store(run / "labels")
    names = [*HOSTILE, TAB_FORMULA, CR_FORMULA]
    with sqlite3.connect(db.path) as con:
        for i, name in enumerate(names):
            con.execute("INSERT INTO annotators VALUES (?, ?, ?)", (name, f"{i:064x}", time.time()))
        for pair, name in zip((1, 2, 1, 2, 1, 2, 1), names):
            con.execute("INSERT INTO labels VALUES (?, ?, 'left', ?)", (pair, name, time.time()))
    return db, names




def test_a_handed_over_stores_names_reach_the_terminal_and_the_csv_escaped(tmp_path):
    """--list-annotators prints each name on its line of its own, escaped (no screen clear, no clipboard write
    reaches the terminal); --export quotes the tab- and CR-led formulas as text."""
    run = tmp_path / "run"
    _, names = handed_over(run)
    code, out = label_cli(run, "--list-annotators")
    assert code == 0 and "\x1b" not in out and "\x07" not in out and "\x9b" not in out and "\u202e" not in out
    listed = [line.rsplit("\tsince ", 1)[0] for line in out.splitlines()]
    assert sorted(listed) == sorted(for_terminal(n) for n in names) and len(out.splitlines()) == len(names)
    assert "mallory\\x1b[2J\\x1b[H" in listed
    code, _ = label_cli(run, "--export", tmp_path / "labels.csv")
    assert code == 0
    with open(tmp_path / "labels.csv", newline="") as f:
        annotators = [row["annotator"] for row in csv.DictReader(f)]
    assert "'" + TAB_FORMULA in annotators and "'" + CR_FORMULA in annotators
    assert not any(a.startswith(("=", "+", "-", "@", "\t", "\r")) for a in annotators)


def human_run(root):
    """A finished `teacher=human` run as the report reads one: settings, a checkpoint's frame, an evaluation, a
    feedback session with agreement columns."""
    run = root / "walker_walk" / "pebble" / "seed_1"
    (run / "checkpoint").mkdir(parents=True)
    config = {"task_name": "walker_walk", "seed": 1, "num_train_frames": 10000, "method": {"name": "pebble"},
              "cer": {"enabled": False}}
    (run / "run_info.json").write_text(json.dumps({"config": config}))
    (run / "checkpoint" / "meta.json").write_text(json.dumps({"frame": 10000}))
    (run / "eval.csv").write_text("frame,episode_return\n0,0\n10000,500\n")
    (run / "feedback.csv").write_text("frame,session,sampler,query_loglik,uniform_loglik,reset,annotators,"
                                      "labels_per_pair,cohen_kappa,fleiss_kappa,majority_agreement,oracle_agreement\n"
                                      "2000,1,uniform,-1,-1.5,0,7,1,nan,nan,1,0.5\n")
    return run


def test_a_handed_over_stores_names_reach_the_report_escaped(tmp_path):
    """No name of a store handed over starts a line of report.md, opens HTML or reaches it with an escape."""
    from drq_pref.cli.report import main as report_main

    run = human_run(tmp_path / "sweep")
    _, names = handed_over(run)
    report_main([str(tmp_path / "sweep"), "--reps", "20"])
    text = (tmp_path / "sweep" / "report" / "report.md").read_text()
    assert "\x1b" not in text and "\x07" not in text and "\r" not in text
    assert not any(line.startswith("ssh-ed25519") for line in text.splitlines())
    rows = [line for line in text.splitlines() if line.startswith("| walker_walk / pebble / seed 1 | ")
            and line.count(" | ") == 6]
    assert sorted(row.split(" | ")[1] for row in rows) == sorted(for_markdown(n) for n in names)
