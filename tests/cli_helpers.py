"""Helpers shared by the tests that drive drq-pref-train as a user would."""
import csv
import re

import forked_cli


def run(train_cmd, *args, timeout=600, cwd=None, env=None):
    """The command as its own process, forked from one that has imported torch already (forked_cli.py)."""
    return forked_cli.run([*train_cmd, *args], timeout=timeout, cwd=cwd, env=env)


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def one_line_error(out, pattern):
    """Exit status 2 and exactly one stderr line, `drq-pref-train: error: ...`, matching `pattern`."""
    assert out.returncode == 2, (out.returncode, out.stderr[-2000:])
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and re.match(r"drq-pref-[a-z]+: error:", lines[0]), out.stderr[-2000:]
    assert re.search(pattern, lines[0]), lines[0]
