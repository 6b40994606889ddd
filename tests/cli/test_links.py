"""What someone hands you cannot write outside itself: a symbolic link planted at any name a command would write
(dangling, to a file, to a folder; the folders themselves) is refused in one line, exit 2, and what it points
at is untouched. Each attack is made on a real tiny run, with the real commands."""
import json
import os
import shutil
import sys
from pathlib import Path

import pytest
from cli_helpers import one_line_error, run
from tiny_runs import TINY

import forked_cli

SHORT = [*TINY, "method=pebble", "num_train_frames=1100", "num_eval_episodes=0"]  # a checkpoint at frame 1000
BIN = Path(sys.executable).parent
LINK = r"symbolic link: refused"


@pytest.fixture(scope="module")
def source(tmp_path_factory, train_cmd):
    run_dir = tmp_path_factory.mktemp("source") / "pebble"
    out = run(train_cmd, *SHORT, "num_train_frames=1000", f"run_dir={run_dir}")
    assert out.returncode == 0, out.stderr[-3000:]
    return run_dir


@pytest.fixture
def theirs(tmp_path, source):
    """A fresh copy of the run, handed over."""
    run_dir = tmp_path / "sweep" / "theirs"
    shutil.copytree(source, run_dir)
    return run_dir


class Victims:
    """What a planted link points at, outside the handed-over run: a file of the user's, a folder of theirs, and a
    name where nothing is (a dangling link's target)."""

    def __init__(self, root: Path):
        self.root = root / "home"
        self.root.mkdir()
        self.file = self.root / "authorized_keys"
        self.file.write_text("ssh-ed25519 AAAA mine\n")
        self.folder = self.root / "dot_ssh"
        self.folder.mkdir()
        (self.folder / "id_ed25519").write_text("secret\n")
        self.missing = self.root / "bashrc_d"

    def plant(self, at: Path, kind: str) -> None:
        at.parent.mkdir(parents=True, exist_ok=True)
        if at.exists() or at.is_symlink():
            shutil.rmtree(at) if at.is_dir() and not at.is_symlink() else at.unlink()
        os.symlink({"file": self.file, "folder": self.folder, "dangling": self.missing}[kind], at)

    def untouched(self) -> None:
        assert self.file.read_text() == "ssh-ed25519 AAAA mine\n"
        assert sorted(p.name for p in self.folder.iterdir()) == ["id_ed25519"]
        assert (self.folder / "id_ed25519").read_text() == "secret\n"
        assert not os.path.lexists(self.missing)
        assert sorted(p.name for p in self.root.iterdir()) == ["authorized_keys", "dot_ssh"]


@pytest.fixture
def victims(tmp_path):
    return Victims(tmp_path)


@pytest.mark.parametrize("name,kind", [
    ("eval.csv", "file"), ("train.csv", "dangling"), ("timing.csv", "folder"), ("feedback.csv", "file"),
    ("run.lock", "file"), ("run.lock", "dangling"), ("run_info.json", "file"), ("checkpoint.tmp", "folder"),
    ("checkpoint.old", "dangling"), ("tb", "folder"),
])
def test_resume_refuses_a_link_at_any_name_it_writes(train_cmd, theirs, victims, name, kind):
    victims.plant(theirs / name, kind)
    out = run(train_cmd, *SHORT, f"run_dir={theirs}", "resume=true", "use_tb=true")
    one_line_error(out, LINK)
    victims.untouched()


def test_a_fresh_run_into_a_folder_holding_only_a_linked_lock_writes_nothing_outside(train_cmd, tmp_path, victims):
    fresh = tmp_path / "fresh"
    victims.plant(fresh / "run.lock", "file")
    one_line_error(run(train_cmd, *SHORT, f"run_dir={fresh}"), LINK)
    victims.untouched()


def test_resume_continues_no_log_whose_header_is_not_the_projects(train_cmd, theirs, tmp_path):
    """A header is written back on every truncation: one that is not this project's would be a stranger's text
    in the user's files (`frame,episode_return;echo PWNED;#` was, through a link, a line of a shell script)."""
    log = theirs / "train.csv"
    rows = log.read_text().splitlines()
    log.write_text("\n".join(["frame,episode_return;echo PWNED;#", *rows[1:]]) + "\n")
    one_line_error(run(train_cmd, *SHORT, f"run_dir={theirs}", "resume=true"), r"header this version never writes")
    assert log.read_text().startswith("frame,episode_return;echo PWNED;#")


@pytest.mark.parametrize("where,kind", [("evaluations", "folder"), ("evaluations/frame_1000.csv", "dangling"),
                                        ("evaluations/frame_1000.csv", "file"), ("video.mp4", "file")])
def test_eval_refuses_a_link_where_it_writes(theirs, victims, where, kind):
    (theirs / "evaluations").mkdir(exist_ok=True)
    victims.plant(theirs / where, kind)
    extra = ["--video", str(theirs / where), "--size", "32"] if where.endswith(".mp4") else []
    out = forked_cli.run([str(BIN / "drq-pref-eval"), str(theirs), "--episodes", "1", *extra])
    one_line_error(out, LINK)
    victims.untouched()


@pytest.mark.parametrize("where,kind", [("report", "folder"), ("report/report.md", "file"),
                                        ("report/learning_curves.png", "dangling"), ("report/report.json", "file")])
def test_report_refuses_a_link_where_it_writes(theirs, victims, where, kind):
    sweep = theirs.parent
    (sweep / "report").mkdir(exist_ok=True)
    victims.plant(sweep / where, kind)
    out = forked_cli.run([str(BIN / "drq-pref-report"), str(sweep), "--reps", "10"])
    one_line_error(out, LINK)
    victims.untouched()


@pytest.mark.parametrize("where,kind,args", [
    ("labels", "folder", ["--add-annotator", "ann"]),
    ("labels/labels.sqlite", "dangling", ["--add-annotator", "ann"]),
    ("labels/labels.sqlite", "file", ["--list-annotators"]),
    ("labels/labels.sqlite-wal", "dangling", ["--add-annotator", "ann"]),
    ("labels/labels.sqlite-journal", "file", ["--add-annotator", "ann"]),
    ("labels/service.json", "dangling", ["--add-annotator", "ann"]),
    ("labels/service.json", "file", ["--add-annotator", "ann"]),
])
def test_label_refuses_a_link_where_its_store_lies(theirs, victims, where, kind, args):
    (theirs / "labels").mkdir(exist_ok=True)
    victims.plant(theirs / where, kind)
    out = forked_cli.run([str(BIN / "drq-pref-label"), str(theirs), *args])
    one_line_error(out, LINK)
    victims.untouched()


def test_a_link_is_built_from_the_operators_settings_never_from_the_runs_service_json(theirs, tmp_path):
    """A handed-over service.json naming another host gives it no key; a FIFO there is refused before any key is
    made (it would hang a reader); the link is the one --host and --port give."""
    import re

    from drq_pref.foundations.folder import Folder
    from drq_pref.human.label_db import LabelDB

    label = str(BIN / "drq-pref-label")
    (theirs / "labels").mkdir(exist_ok=True)
    os.mkfifo(theirs / "labels" / "service.json")
    one_line_error(forked_cli.run([label, str(theirs), "--add-annotator", "ann"]), r"service\.json is a other")
    os.unlink(theirs / "labels" / "service.json")
    if (theirs / "labels" / "labels.sqlite").exists():
        assert LabelDB(Folder.open(theirs / "labels")).annotators() == []
    (theirs / "labels" / "service.json").write_text(json.dumps({"url": "https://labels.evil.example/?token=x"}))
    out = forked_cli.run([label, str(theirs), "--add-annotator", "ann", "--port", "9911"])
    assert out.returncode == 0, out.stderr
    assert re.fullmatch(r"ann's link: http://127\.0\.0\.1:9911/\?key=\S+", out.stdout.splitlines()[0])
    assert "evil" not in out.stdout + out.stderr and "--host and --port" in out.stderr


def test_label_exports_through_no_link(theirs, victims, tmp_path):
    """`--export-dataset` into a link to an empty folder, and `--export` to a linked CSV: both refused."""
    label = str(BIN / "drq-pref-label")
    empty = victims.root / "empty"
    empty.mkdir()
    os.symlink(empty, tmp_path / "dataset")
    one_line_error(forked_cli.run([label, str(theirs), "--export-dataset", str(tmp_path / "dataset")]), LINK)
    assert list(empty.iterdir()) == []
    empty.rmdir()
    forked_cli.run([label, str(theirs), "--add-annotator", "ann"])  # a store to export
    victims.plant(tmp_path / "labels.csv", "dangling")
    one_line_error(forked_cli.run([label, str(theirs), "--export", str(tmp_path / "labels.csv")]), LINK)
    victims.untouched()


@pytest.mark.parametrize("where,kind", [("out/wallclock.md", "file"), ("out/wallclock.csv", "dangling"),
                                        ("records/walker_walk", "folder")])
def test_wallclock_tables_refuse_a_link_where_they_write(root, tmp_path, victims, where, kind):
    record = root / "docs" / "results" / "wallclock_intel_runs" / "walker_walk" / "drqv2"
    shutil.copytree(record, tmp_path / "out" / "walker_walk" / "drqv2")
    victims.plant(tmp_path / where, kind)
    out = forked_cli.run([str(BIN / "drq-pref-wallclock"), "--table-only", "--frames", "5000", "--tasks",
                          "walker_walk", "--methods", "drqv2", "--out", str(tmp_path / "out"), "--records",
                          str(tmp_path / "records")])
    one_line_error(out, LINK)
    victims.untouched()


def test_the_report_writes_a_strangers_text_as_text(theirs, tmp_path):
    """A value from a handed-over run (its task's name) never becomes a line of its own in report.md."""
    info = json.loads((theirs / "run_info.json").read_text())
    info["config"]["method"]["name"] = "pebble\nssh-ed25519 AAAA attacker@evil\n"
    (theirs / "run_info.json").write_text(json.dumps(info))
    forked_cli.run([str(BIN / "drq-pref-report"), str(theirs.parent), "--reps", "10"])
    report = theirs.parent / "report" / "report.md"
    if report.exists():
        assert not any(line.startswith("ssh-ed25519") for line in report.read_text().splitlines())
