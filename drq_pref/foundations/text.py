"""Text that people type or strangers' files hold, shown to people: the one home of its rules.

A name is checked where it enters (`check_name`: the label store and the label service), and escaped wherever it
is shown, because a store handed over may hold names no check ever saw: on a terminal (`for_terminal`: no escape
sequence reaches it), in Markdown (`for_markdown`: no line, cell, link or raw HTML of its own) and in CSV
(`for_csv`: no cell a spreadsheet runs as a formula). Imports nothing of the package.
"""
from __future__ import annotations

import string

MAX_NAME = 64  # characters in a name: the labelling page's box holds as many
NAME_RULE = (f"a name of 1 to {MAX_NAME} printable characters (no newline, tab, escape or other control "
             f"character)")
# what a spreadsheet reads as the start of a formula: OWASP's list (tab and CR included), and the fullwidth forms
FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r", "\uff1d", "\uff0b", "\uff0d", "\uff20")
# CommonMark: any ASCII punctuation escaped means itself; these few mean nothing in the middle of a line, and a
# name or a task (walker_walk, ben.b@lab, seed_1/eval) stays readable in the raw file
MARKDOWN_PLAIN = frozenset("./@,-")
MARKDOWN_SPECIAL = frozenset(string.punctuation) - MARKDOWN_PLAIN


def check_name(name: object) -> str:
    """`name` without the spaces around it, if it is a str of 1 to MAX_NAME printable characters; else
    ValueError saying what a name is. Printable is str.isprintable(): no control (newline, tab, ESC, C1's CSI),
    format (bidi overrides, zero-width) or separator character but the space, so that a name shown anywhere is
    one plain run of text, however it is shown."""
    text = name.strip() if isinstance(name, str) else ""
    if not 0 < len(text) <= MAX_NAME or not text.isprintable():
        raise ValueError(NAME_RULE)
    return text


def for_terminal(text: object) -> str:
    """`text` with every character that is not printable written as its Python escape (`\\n`, `\\x1b`,
    `\\u202e`): a screen clear, a clipboard write (OSC 52) or a line of its own cannot pass through a print."""
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in str(text))


def for_markdown(text: object) -> str:
    """`text` as inline Markdown (a table cell, words in a line) that shows it as written: each ASCII punctuation
    character backslash-escaped (no `|` ends a cell, no `<` opens HTML, no `[`, `*` or backtick formats), then
    what is not printable escaped as for a terminal, so that it never starts a line of its own. An underscore
    between two letters or digits is left as it is: it cannot emphasise there."""
    text = str(text)
    return for_terminal("".join(
        c if c not in MARKDOWN_SPECIAL or (c == "_" and 0 < i < len(text) - 1 and text[i - 1].isalnum()
                                           and text[i + 1].isalnum()) else "\\" + c
        for i, c in enumerate(text)))


def for_csv(cell: object) -> object:
    """`cell` as a CSV cell a spreadsheet shows rather than computes: a string that starts like a formula (`=`,
    `+`, `-`, `@`, a tab or a carriage return) is quoted as text with a leading `'`; anything else is unchanged."""
    return "'" + cell if isinstance(cell, str) and cell.startswith(FORMULA_STARTS) else cell
