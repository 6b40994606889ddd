"""`command-help`: a command's `--help`, run as the site is built, so that its page cannot drift from it."""
import contextlib
import importlib
import io
import os
import sys

from docutils import nodes
from sphinx.util.docutils import SphinxDirective

COMMANDS = {"drq-pref-train": "drq_pref.cli.train", "drq-pref-eval": "drq_pref.cli.eval", "drq-pref-label": "drq_pref.cli.label",
            "drq-pref-reward": "drq_pref.cli.reward", "drq-pref-report": "drq_pref.cli.report",
            "drq-pref-wallclock": "drq_pref.cli.wallclock"}


def help_text(command: str) -> str:
    """What `command --help` prints (argparse's text, as wide as a terminal of 100 columns)."""
    module = importlib.import_module(COMMANDS[command])
    out, argv, columns = io.StringIO(), sys.argv, os.environ.get("COLUMNS")
    sys.argv, os.environ["COLUMNS"] = [command, "--help"], "100"
    try:
        with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):
            module.main()
    finally:
        sys.argv = argv
        if columns is None:
            os.environ.pop("COLUMNS")
        else:
            os.environ["COLUMNS"] = columns
    return out.getvalue()


class CommandHelp(SphinxDirective):
    required_arguments = 1

    def run(self) -> list[nodes.Node]:
        text = help_text(self.arguments[0])
        block = nodes.literal_block(text, text)
        block["language"] = "text"
        return [block]


def setup(app):
    app.add_directive("command-help", CommandHelp)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
