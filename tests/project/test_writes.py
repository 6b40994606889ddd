"""Every write of the package goes through `foundations/folder.py`: the one way a file is written inside a folder
held open, never through a link. This reads the package's source and fails on any other way to write or change
a file (docs/design.md, foundations)."""
import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "drq_pref"
THE_ONE_WAY = PACKAGE / "foundations" / "folder.py"

WRITE_FLAGS = {"O_WRONLY", "O_RDWR", "O_CREAT", "O_TRUNC", "O_APPEND", "O_EXCL"}
PATH_MUTATORS = {"write_text", "write_bytes", "mkdir", "touch", "unlink", "rmdir", "symlink_to", "hardlink_to",
                 "chmod", "tofile"}
OS_MUTATORS = {"mkdir", "makedirs", "rename", "renames", "replace", "link", "symlink", "unlink", "remove", "rmdir",
               "removedirs", "chmod", "truncate", "mkfifo", "mknod"}
SHUTIL_MUTATORS = {"copy", "copy2", "copyfile", "copytree", "move", "rmtree", "copyfileobj"}
TO_A_FILE_OBJECT = {("np", "save"): 0, ("np", "savez"): 0, ("np", "savez_compressed"): 0, ("np", "savetxt"): 0,
                    ("torch", "save"): 1}
IMAGEIO_WRITERS = {"mimsave", "imwrite", "mimwrite", "volwrite", "get_writer"}


def _dotted(node: ast.AST) -> str:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return f"{_dotted(node.value)}.{node.attr}"
    return "?"


def _names_in(node: ast.AST) -> set[str]:
    return {n.attr if isinstance(n, ast.Attribute) else n.id for n in ast.walk(node)
            if isinstance(n, (ast.Name, ast.Attribute))}


class Scan(ast.NodeVisitor):
    """The ways to write in one module, each with its line; `writing` holds the names a `with ... .writing(...)
    as f` binds, `by_path` how deep inside a `.write_by_path(...)` call the visit is."""

    def __init__(self) -> None:
        self.found: list[str] = []
        self.writing: list[str] = []
        self.functions: list[ast.AST] = []
        self.by_path = 0

    def bad(self, node: ast.AST, what: str) -> None:
        self.found.append(f"line {node.lineno}: {what}")

    def visit_FunctionDef(self, node: ast.AST) -> None:
        self.functions.append(node)
        self.generic_visit(node)
        self.functions.pop()

    visit_AsyncFunctionDef = visit_FunctionDef

    def visit_With(self, node: ast.With) -> None:
        bound = [item.optional_vars.id for item in node.items if isinstance(item.optional_vars, ast.Name)
                 and isinstance(item.context_expr, ast.Call) and isinstance(item.context_expr.func, ast.Attribute)
                 and item.context_expr.func.attr == "writing"]
        self.writing += bound
        self.generic_visit(node)
        del self.writing[len(self.writing) - len(bound):]

    def _flags(self, node: ast.AST) -> set[str]:
        """The names in an os.open's flags, a local variable's assignment followed once."""
        names = _names_in(node)
        if isinstance(node, ast.Name) and self.functions:
            for each in ast.walk(self.functions[-1]):
                if isinstance(each, ast.Assign) and any(isinstance(t, ast.Name) and t.id == node.id
                                                        for t in each.targets):
                    names |= _names_in(each.value)
        return names

    def visit_Call(self, node: ast.Call) -> None:
        func, name = node.func, _dotted(node.func)
        attr = func.attr if isinstance(func, ast.Attribute) else None
        inside = attr == "write_by_path"
        self.by_path += inside
        plain = name in ("open", "io.open", "os.fdopen")
        if plain or attr == "open" and name not in ("os.open", "Folder.open") \
                and not name.startswith("archive."):
            mode = node.args[1] if len(node.args) > 1 and plain else node.args[0] if node.args and not plain else None
            mode = next((k.value for k in node.keywords if k.arg == "mode"), mode)
            if mode is not None and not (isinstance(mode, ast.Constant) and isinstance(mode.value, str)
                                         and not set(mode.value) & set("wax+")):
                self.bad(node, f"{name}(..., {ast.unparse(mode)})")
        elif name == "os.open":
            flags = node.args[1] if len(node.args) > 1 else None
            if flags is None or self._flags(flags) & WRITE_FLAGS:
                self.bad(node, f"os.open(..., {ast.unparse(flags) if flags is not None else ''}) for writing")
        elif name.startswith("os.") and attr in OS_MUTATORS:
            self.bad(node, f"{name}()")
        elif name.startswith("shutil.") and attr in SHUTIL_MUTATORS:
            self.bad(node, f"{name}()")
        elif name.startswith("tempfile."):
            self.bad(node, f"{name}()")
        elif attr in PATH_MUTATORS:
            self.bad(node, f".{attr}()")
        elif attr in ("rename", "replace") and len(node.args) == 1 and not node.keywords:
            self.bad(node, f".{attr}(one path): a path renamed")
        elif (name.split(".")[0], attr) in TO_A_FILE_OBJECT or attr == "savefig":
            k = TO_A_FILE_OBJECT.get((name.split(".")[0], attr), 0)
            target = node.args[k] if len(node.args) > k else None
            if not (isinstance(target, ast.Name) and target.id in self.writing):
                self.bad(node, f"{name}() to {ast.unparse(target) if target is not None else '?'}, not to a file "
                               f"of `with folder.writing(...) as f`")
        elif name.startswith("imageio") and attr in IMAGEIO_WRITERS and not self.by_path:
            self.bad(node, f"{name}() outside a folder's write_by_path")
        elif name == "sqlite3.connect":
            target = node.args[0] if node.args else None
            memory = isinstance(target, ast.Constant) and target.value == ":memory:"
            checked = self.functions and any(isinstance(n, ast.Attribute) and n.attr == "check_path"
                                             for n in ast.walk(self.functions[-1]))
            if not (memory or checked):
                self.bad(node, "sqlite3.connect() on a path no Folder.check_path has seen")
        elif name in ("SummaryWriter", "wandb.init"):
            path = node.args[0] if node.args and name == "SummaryWriter" else \
                next((k.value for k in node.keywords if k.arg == "dir"), None)
            if path is None or ".path" not in ast.unparse(path):
                self.bad(node, f"{name}() on a path that is no Folder's")
        self.generic_visit(node)
        self.by_path -= inside


def scan(source: str) -> list[str]:
    visitor = Scan()
    visitor.visit(ast.parse(source))
    return visitor.found


def test_the_package_writes_only_through_its_folders():
    """No module but foundations/folder.py opens a file for writing, changes a name, or hands a path to a writer
    any other way; a library that only takes a path gets a private one or a checked one."""
    found = {str(p.relative_to(PACKAGE)): scan(p.read_text()) for p in sorted(PACKAGE.rglob("*.py"))
             if p != THE_ONE_WAY}
    assert {module: lines for module, lines in found.items() if lines} == {}


@pytest.mark.parametrize("source", [
    'open(p, "w")', 'open(p, "a", newline="")', 'os.fdopen(fd, "wb")', 'open(p, mode="x")', 'open(p, m)', 'p.open("wb")',
    'p.write_text("x")', 'p.write_bytes(b"")', 'p.mkdir()', 'p.rename(q)', 'p.replace(q)', 'p.touch()',
    'os.open(p, os.O_WRONLY | os.O_CREAT)', 'def f():\n    flags = os.O_RDWR\n    os.open(p, flags)',
    'os.replace(a, b)', 'os.mkdir(p)', 'shutil.copy(a, b)', 'shutil.rmtree(p)', 'tempfile.mkstemp()',
    'np.save(p, a)', 'np.savez_compressed(p, a=a)', 'torch.save(s, p)', 'fig.savefig(p)', 'a.tofile(p)',
    'imageio.mimsave(p, frames)', 'sqlite3.connect(p)', 'SummaryWriter(str(p))',
])
def test_the_scan_finds_each_other_way_to_write(source):
    assert scan(source), source


@pytest.mark.parametrize("source", [
    'open(p)', 'open(p, "rb")', 'os.fdopen(fd, "rb")', 'Folder.open(p, create=True)', 'os.open(p, os.O_RDONLY | os.O_NOFOLLOW)', '"a-b".replace("-", "_")',
    'folder.rename("a", "b")', 'with folder.writing("x") as f:\n    np.save(f, a)\n    torch.save(s, f)',
    'folder.write_by_path("v.mp4", lambda p: imageio.mimsave(p, frames))', 'sqlite3.connect(":memory:")',
    'def f(folder):\n    p = folder.check_path("db")\n    sqlite3.connect(p)', 'SummaryWriter(str(log_dir.path))',
])
def test_the_scan_lets_the_one_way_through(source):
    assert scan(source) == [], source
