"""What every command's `--help` has: a description that is a whole sentence (the docstring's first paragraph,
not its first line), and each option's default shown beside its help."""
from __future__ import annotations

import argparse
import re
from typing import Any


def description(doc: str) -> str:
    """A module docstring's first paragraph as one sentence, without its leading "`command ARGS`: "."""
    first = " ".join(doc.strip().split("\n\n")[0].split())
    first = re.sub(r"^`[^`]+`:\s*", "", first)
    return first[:1].upper() + first[1:]


class DefaultsShown(argparse.HelpFormatter):
    """argparse's own layout, with "(default: X)" after an option's help where it has a default and its help
    does not already say one."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if action.option_strings and default not in (None, False, argparse.SUPPRESS) and "default" not in text:
            shown = " ".join(map(str, default)) if isinstance(default, (list, tuple)) else default
            text += f" (default: {shown})"
        return text


def command_parser(prog: str, doc: str, cls: type[argparse.ArgumentParser] = argparse.ArgumentParser,
                   **kwargs: Any) -> argparse.ArgumentParser:
    return cls(prog=prog, description=description(doc), formatter_class=DefaultsShown, **kwargs)
