"""The package's plan holds: its folders are its parts, each imports only the parts below it, nothing imports in a
circle; the trainer is DrQ-v2's loop and reaches preference learning only through its reward source; the replay
buffer's row convention is read in one place."""
import ast
from pathlib import Path

# bottom to top: a part may import the parts before it in this list (and itself), never one after it
LAYERS = ("foundations", "envs", "rl", "preference", "human", "run", "report", "cli")
# what a part's paragraph forbids beyond the layers: module (path under drq_pref/) -> parts it must not import
FORBIDDEN = {"run/trainer.py": ("preference", "human")}
PREFERENCE_MODULES = {"drq_pref.preference", "drq_pref.human"}


def imports_of(path: Path) -> set[str]:
    """Every drq_pref module a file imports, at its top or inside a function."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            if node.module.count(".") < 2:  # `from drq_pref.part import module`: the module is what it imports
                found |= {f"{node.module}.{a.name}" for a in node.names}
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
    return {m for m in found if m == "drq_pref" or m.startswith("drq_pref.")}


def part_of(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in LAYERS else None


def plan_violations(package: Path) -> list[str]:
    """Each import against the plan, as 'file imports module (why)'; and every module outside a part."""
    found = []
    for path in sorted(package.rglob("*.py")):
        rel = path.relative_to(package).as_posix()
        if rel == "__init__.py":
            continue  # the package's face: the public names, from every part
        part = rel.split("/")[0]
        if part not in LAYERS:
            found.append(f"{rel} lies in no part")
            continue
        for module in sorted(imports_of(path)):
            other = part_of(module)
            if other is None:
                continue  # the package itself (its public names) or a name that is no part
            if LAYERS.index(other) > LAYERS.index(part):
                found.append(f"{rel} imports {module} (a part above {part})")
            if other in FORBIDDEN.get(rel, ()):
                found.append(f"{rel} imports {module} (its part forbids {other})")
    return found


def import_circles(package: Path) -> list[list[str]]:
    """Modules that import each other in a loop (depth-first search over the import graph)."""
    name = lambda p: ".".join(("drq_pref", *p.relative_to(package).with_suffix("").parts)).removesuffix(".__init__")  # noqa: E731
    modules = {name(p): p for p in package.rglob("*.py")}
    graph = {m: {i for i in imports_of(p) if i in modules and i != m and i != "drq_pref"} for m, p in modules.items()}
    circles, state = [], {}

    def visit(m, path):
        state[m] = "open"
        for n in sorted(graph[m]):
            if state.get(n) == "open":
                circles.append(path[path.index(n):] + [n])
            elif n not in state:
                visit(n, path + [n])
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    return circles


def test_every_part_imports_only_the_parts_below_it(root):
    assert plan_violations(root / "drq_pref") == []
    assert import_circles(root / "drq_pref") == []


def test_every_part_says_what_it_owns_and_may_import(root):
    for part in LAYERS:
        doc = ast.get_docstring(ast.parse((root / "drq_pref" / part / "__init__.py").read_text())) or ""
        assert "may import" in doc.lower(), part


def test_the_plan_check_fails_on_an_import_planted_against_it(tmp_path):
    package = tmp_path / "drq_pref"
    for part in LAYERS:
        (package / part).mkdir(parents=True)
        (package / part / "__init__.py").write_text('"""A part."""\n')
    (package / "rl" / "agent.py").write_text("from drq_pref.foundations.errors import DrqPrefError\n")
    (package / "run" / "trainer.py").write_text("from drq_pref.rl.agent import DrQV2Agent\n")
    assert plan_violations(package) == [] and import_circles(package) == []
    (package / "rl" / "agent.py").write_text("def f():\n    from drq_pref.run.trainer import Trainer\n")  # upward
    (package / "run" / "trainer.py").write_text("from drq_pref.rl.agent import DrQV2Agent\n"
                                               "from drq_pref.preference.feedback import Feedback\n")
    (package / "flat.py").write_text("")
    assert plan_violations(package) == [
        "flat.py lies in no part",
        "rl/agent.py imports drq_pref.run.trainer (a part above rl)",
        "run/trainer.py imports drq_pref.preference.feedback (its part forbids preference)"]
    assert import_circles(package) == [["drq_pref.rl.agent", "drq_pref.run.trainer", "drq_pref.rl.agent"]]


def names_and_imports(path):
    tree = ast.parse(path.read_text())
    imports = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    imports |= {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    names = {node.id for node in ast.walk(tree) if isinstance(node, ast.Name)}
    names |= {node.attr for node in ast.walk(tree) if isinstance(node, ast.Attribute)}
    return names, imports


def test_the_trainer_imports_no_preference_learning_and_has_no_feedback_branch(root):
    names, imports = names_and_imports(root / "drq_pref" / "run" / "trainer.py")
    assert not {m for m in imports if m and ".".join(m.split(".")[:2]) in PREFERENCE_MODULES}
    assert not {n for n in names if "feedback" in n.lower() or n in ("ensemble", "teacher", "cer")}


def test_only_the_replay_buffer_indexes_its_rows(root):
    """Other modules read segments through ReplayBuffer.window(), not with `(index + 1) % capacity`."""
    offenders = []
    for path in [*(root / "drq_pref").rglob("*.py"), *(root / "scripts").glob("*.py")]:
        if path.name == "replay.py":
            continue
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if (isinstance(node, ast.BinOp) and isinstance(node.op, ast.Mod) and isinstance(node.right, ast.Attribute)
                    and node.right.attr == "capacity"):
                offenders.append(f"{path.relative_to(root)}:{node.lineno}")
    assert not offenders


def test_the_tests_mirror_the_parts_and_import_no_other_test_module(root):
    """A folder of tests per part (and one for the project as a whole); what tests share lies in tests/ as helper
    modules, never in another test module."""
    tests = root / "tests"
    test_files = sorted(tests.rglob("test_*.py"))
    assert test_files and all(p.parent.parent == tests for p in test_files), [str(p) for p in test_files
                                                                               if p.parent.parent != tests]
    assert {p.parent.name for p in test_files} <= {*LAYERS, "project"}
    for path in test_files:
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([node.module or ""] if isinstance(node, ast.ImportFrom) else
                     [a.name for a in node.names] if isinstance(node, ast.Import) else [])
            assert not any(n.split(".")[0].startswith("test_") for n in names), f"{path} imports {names}"


def test_the_trainer_is_the_loop(root):
    """DrQ-v2's loop and what it must hold; what builds a part or reads a file lives with that part."""
    assert len((root / "drq_pref" / "run" / "trainer.py").read_text().splitlines()) <= 300
