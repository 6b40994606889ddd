"""foundations/folder.py, the one way the package writes a file: never through a link, however the link got
there, before the check or between the check and the write."""
import os

import pytest

from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.folder import Folder


@pytest.fixture
def target(tmp_path):
    victim = tmp_path / "victim"
    victim.write_text("mine\n")
    return victim


@pytest.fixture
def run(tmp_path):
    return Folder.open(tmp_path / "run", create=True)


def untouched(victim):
    assert victim.read_text() == "mine\n"


def test_a_link_at_the_name_is_refused_whatever_it_points_at(run, target, tmp_path):
    (tmp_path / "dir").mkdir()
    for name, to in (("a.csv", target), ("b.csv", tmp_path / "nowhere"), ("c", tmp_path / "dir")):
        os.symlink(to, run / name)
        for write in (lambda: run.write(name, "x"), lambda: run.append(name), lambda: run.sub(name),
                      lambda: run.open_locked_file(name), lambda: run.write_new(name, "", b"x")):
            with pytest.raises(DrqPrefError, match="symbolic link: refused"):
                write()
    untouched(target)
    assert not os.path.lexists(tmp_path / "nowhere") and list((tmp_path / "dir").iterdir()) == []
    assert sorted(os.listdir(run.path)) == ["a.csv", "b.csv", "c"]  # no temporary file left behind


def test_a_link_planted_between_the_check_and_the_rename_is_refused(run, target):
    with pytest.raises(DrqPrefError, match="symbolic link"):
        with run.writing("eval.csv") as f:
            f.write(b"rows")
            os.symlink(target, run / "eval.csv")  # after the first look, before the rename
    untouched(target)
    assert os.listdir(run.path) == ["eval.csv"]


def test_the_write_itself_follows_no_link_even_unchecked(run, target, monkeypatch):
    """With the look before the write taken away, the kernel still refuses: every open is O_NOFOLLOW."""
    monkeypatch.setattr(Folder, "expect", lambda self, name, kind="file": False)
    os.symlink(target, run / "log.csv")
    os.symlink(target.parent, run / "labels")
    for write in (lambda: run.append("log.csv"), lambda: run.open_locked_file("log.csv"), lambda: run.sub("labels")):
        with pytest.raises(DrqPrefError, match="symbolic link"):
            write()
    untouched(target)


def test_a_folder_swapped_for_a_link_after_it_was_opened_keeps_the_writes(tmp_path, target):
    """What is written goes into the folder that was opened, wherever it has been moved, never where a link
    put in its place points."""
    run = Folder.open(tmp_path / "run", create=True)
    (tmp_path / "run").rename(tmp_path / "moved")
    os.symlink(target.parent, tmp_path / "run")
    run.write("run_info.json", "{}")
    assert (tmp_path / "moved" / "run_info.json").read_text() == "{}"
    assert not (target.parent / "run_info.json").exists()


def test_a_file_with_a_second_name_is_not_appended_to(run, target):
    os.link(target, run / "train.csv")
    with pytest.raises(DrqPrefError, match="hard link"):
        run.append("train.csv")
    run.write("train.csv", "rows\n")  # a whole new file in its place: the other name keeps its own
    untouched(target)


def test_a_folder_named_as_a_link_is_refused_and_its_parents_are_followed(tmp_path):
    (tmp_path / "real").mkdir()
    os.symlink(tmp_path / "real", tmp_path / "alias")
    with pytest.raises(DrqPrefError, match="symbolic link: refused"):
        Folder.open(tmp_path / "alias")
    assert Folder.open(tmp_path / "alias" / "new", create=True).path == tmp_path / "alias" / "new"


def test_write_new_never_overwrites(run):
    names = [run.write_new("frame_5", ".csv", data) for data in (b"a", b"b", b"c")]
    assert names == ["frame_5.csv", "frame_5_2.csv", "frame_5_3.csv"]
    assert (run / "frame_5.csv").read_bytes() == b"a" and (run / "frame_5_3.csv").read_bytes() == b"c"


def test_a_writer_that_takes_a_path_gets_a_private_one(run):
    seen = []

    def make(path):
        seen.append(path)
        path.write_bytes(b"film")

    assert run.write_by_path("eval.mp4", make) == "eval.mp4"
    assert (run / "eval.mp4").read_bytes() == b"film"
    assert seen[0].parent != run.path and not seen[0].parent.exists()  # its own folder, gone afterwards


def test_a_database_path_is_given_only_when_it_and_its_journals_are_plain_files(run, target):
    assert run.check_path("labels.sqlite", ("-wal",)) == run.path / "labels.sqlite"
    os.symlink(target, run / "labels.sqlite-wal")
    with pytest.raises(DrqPrefError, match="symbolic link"):
        run.check_path("labels.sqlite", ("-wal", "-shm"))
