"""`error-lines`: every one-line error the code can raise, read from the package's source as the site is built
(each `DrqPrefError(...)` made, a label service's `Rejected(...)`, a command's `parser.error(...)` with its
message as written, the parts filled in at run time shown as …). A troubleshooting section names the modules whose
lines it explains; the build warns (and so, built strictly, fails) when a module that raises is claimed by no
section, or by two, or a section claims a module that raises nothing: a new refusal cannot go unexplained."""
import ast
from functools import lru_cache
from pathlib import Path
from typing import NamedTuple

from docutils import nodes
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective

PACKAGE = Path(__file__).resolve().parents[2] / "drq_pref"
RAISED = {"DrqPrefError", "Rejected", "StoreRefused"}  # the exceptions whose message is the whole story
CALLED = {"exit_with_error", "error"}  # a command's own last words: drq_pref's one-line exit, argparse's error
logger = logging.getLogger(__name__)


class Line(NamedTuple):
    module: str  # relative to the package, e.g. run/checkpoint.py
    lineno: int
    message: str


def _text(node: ast.expr, constants: dict[str, str]) -> str | None:
    """The message as written, … where a value is filled in; None when it is not written here at all."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    if isinstance(node, ast.Name) and node.id in constants:  # a module's own constant, e.g. NEEDS_LINK
        return constants[node.id]
    if isinstance(node, ast.JoinedStr):
        return "".join(v.value if isinstance(v, ast.Constant) else "…" for v in node.values)
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add):
        left, right = _text(node.left, constants), _text(node.right, constants)
        return None if left is None and right is None else (left or "…") + (right or "…")
    if isinstance(node, ast.IfExp):
        body, orelse = _text(node.body, constants), _text(node.orelse, constants)
        return None if body is None and orelse is None else f"{body or '…'} / {orelse or '…'}"
    return None


def _name(call: ast.Call) -> str | None:
    return getattr(call.func, "id", None) or getattr(call.func, "attr", None)


@lru_cache(maxsize=None)
def lines(package: Path = PACKAGE) -> tuple[Line, ...]:
    """Every one-line error of the package, in module and line order: read once a build, though every section
    and the final check ask."""
    found = []
    for path in sorted(package.rglob("*.py")):
        module = path.relative_to(package).as_posix()
        tree = ast.parse(path.read_text(), str(path))
        constants = {t.id: n.value.value for n in tree.body if isinstance(n, ast.Assign)
                     and isinstance(n.value, ast.Constant) and isinstance(n.value.value, str)
                     for t in n.targets if isinstance(t, ast.Name)}
        for call in ast.walk(tree):  # each error made (raised, or returned to be raised), each last word said
            if not isinstance(call, ast.Call) or _name(call) not in RAISED | CALLED:
                continue
            message = _text(call.args[-1], constants) if call.args else None
            if message is None and _name(call) in CALLED:
                continue  # passes on an error already made, whose line is listed where it is made
            found.append(Line(module, call.lineno, message or f"(built at run time: {ast.unparse(call)[:80]})"))
    return tuple(sorted(found, key=lambda line: (line.module, line.lineno)))


class ErrorLines(SphinxDirective):
    """The lines of the modules named in the directive's content, one per line."""
    has_content = True

    def run(self):
        claimed = [m.strip() for m in self.content if m.strip()]
        by_module: dict[str, list[Line]] = {}
        for line in lines():
            by_module.setdefault(line.module, []).append(line)
        claims = self.env.__dict__.setdefault("error_lines_claims", {})
        items = nodes.bullet_list()
        for module in claimed:
            claims.setdefault(module, []).append(self.env.docname)
            if module not in by_module:
                logger.warning(f"error-lines: {module} raises no one-line error (or is no module of drq_pref)",
                               location=self.get_location())
                continue
            self.env.note_dependency(str(PACKAGE / module))
            seen = set()
            for line in by_module[module]:
                if line.message in seen:
                    continue
                seen.add(line.message)
                para = nodes.paragraph()
                para += nodes.literal(text=line.message)
                para += nodes.Text(f"  ({module})")
                items += nodes.list_item("", para)
        return [items]


def check_claims(app, env):
    """Each module that raises is explained by exactly one section (only where some page uses the directive)."""
    claims = getattr(env, "error_lines_claims", None)
    if not claims:
        return
    raising = {line.module for line in lines()}
    for module in sorted(raising - set(claims)):
        logger.warning(f"error-lines: the one-line errors of drq_pref/{module} are explained in no section")
    for module, docs in sorted(claims.items()):
        if len(docs) > 1:
            logger.warning(f"error-lines: drq_pref/{module} is claimed by more than one section")


def purge(app, env, docname):
    claims = getattr(env, "error_lines_claims", {})
    for module in list(claims):
        claims[module] = [d for d in claims[module] if d != docname]
        if not claims[module]:
            del claims[module]


def setup(app):
    app.add_directive("error-lines", ErrorLines)
    app.connect("env-check-consistency", check_claims)
    app.connect("env-purge-doc", purge)
    return {"parallel_read_safe": False, "parallel_write_safe": True}
