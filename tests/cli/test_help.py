"""Every command's --help: a description that is a whole sentence, and a help for every argument, its default
shown where it has one."""
import os
import re
import sys
from pathlib import Path

import pytest

import forked_cli

COMMANDS = ["drq-pref-eval", "drq-pref-label", "drq-pref-reward", "drq-pref-report", "drq-pref-wallclock"]


def entries(text):
    """(argument, its help) for each entry of the help's argument sections."""
    found, lines = [], text.splitlines()
    for i, line in enumerate(lines):
        m = re.match(r"^  (-\S+(?: \S+)*?|\w+)(?:  +(\S.*))?$", line)
        if m and not line.startswith("   "):
            later = lines[i + 1] if i + 1 < len(lines) else ""
            found.append((m.group(1), m.group(2) or (later.strip() if later.startswith(" " * 10) else "")))
    return found


@pytest.mark.parametrize("command", COMMANDS)
def test_every_argument_has_help_and_the_description_is_a_sentence(command):
    out = forked_cli.run([str(Path(sys.executable).parent / command), "--help"], capture_output=True, text=True,
                         timeout=120, env={**os.environ, "COLUMNS": "100"})
    assert out.returncode == 0, out.stderr
    description = out.stdout.split("\n\n")[1]
    assert description.rstrip().endswith(".") and description[0].isupper(), description
    found = entries(out.stdout)
    assert len(found) >= 4 and not [name for name, text in found if not text], found


def test_a_default_is_shown_where_the_help_has_none():
    from drq_pref.cli.command import command_parser

    parser = command_parser("x", "`x ARG`: do a thing\nacross two lines.\n\nMore.")
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap resamples")
    parser.add_argument("--out", help="where it goes (default: beside)")
    text = parser.format_help()
    assert "Do a thing across two lines." in text and "bootstrap resamples (default: 2000)" in text
    assert "(default: beside)" in text and text.count("default:") == 2
