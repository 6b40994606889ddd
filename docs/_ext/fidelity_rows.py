"""`fidelity-rows`: the rows of the fidelity table (docs/fidelity.md) that concern one method, taken from the table
itself as the site is built, so that a method's page lists its deviations without a second copy of them."""
import re
from pathlib import Path

from sphinx.util.docutils import SphinxDirective

# the mechanisms each method's composition touches (the first cell of a row), beyond the shared ones
MECHANISMS = {
    "drqv2": ("precision", "divergence", "MuJoCo", "dm_control", "Meta-World"),
    "pebble": ("PEBBLE sampler", "candidate pool", "query window", "labels", "reward network", "ensemble size",
               "learning rate", "optimiser stepping", "epochs and early stop", "relabelling",
               "first feedback session", "feedback schedule", "unsupervised"),
    "surf": ("SURF", "temporal augmentation", "epochs and early stop", "query window", "first feedback session",
             "unsupervised"),
    "qpa": ("QPA", "ensemble size", "temporal augmentation", "query window", "first feedback session",
            "unsupervised"),
    "policer": ("PoLiCER sampler", "query window", "temporal augmentation", "threshold", "Q_max", "trigger",
                "order of reset", "what is reset", "replay ratio", "first feedback session", "unsupervised"),
}


class FidelityRows(SphinxDirective):
    required_arguments = 1

    def run(self):
        table = (Path(self.env.srcdir) / "fidelity.md").read_text()
        self.env.note_dependency("fidelity.md")
        rows = [line for line in table.splitlines() if line.startswith("| ")]
        header = rows[0]
        wanted = MECHANISMS[self.arguments[0]]
        chosen = [r for r in rows if r != header and not r.startswith("|---")
                  and any(r[2:].startswith(m) for m in wanted) and not re.match(r"\| mechanism \|", r)]
        text = "\n".join([header, "|---|---|---|---|---|", *chosen]) + "\n"
        container = self.parse_text_to_nodes(text)
        return container


def setup(app):
    app.add_directive("fidelity-rows", FidelityRows)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
