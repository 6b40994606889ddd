"""The package's seams hold: the trainer is DrQ-v2's loop and reaches preference learning only through its
reward source; the replay buffer's row convention is read in one place."""
import ast

PREFERENCE_MODULES = {"drq_pref.feedback", "drq_pref.samplers", "drq_pref.cer", "drq_pref.surf", "drq_pref.pls",
                      "drq_pref.reward_learning", "drq_pref.preferences", "drq_pref.preference_reward",
                      "drq_pref.reward", "drq_pref.teachers", "drq_pref.human"}


def names_and_imports(path):
    tree = ast.parse(path.read_text())
    imports = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    imports |= {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    names = {node.id for node in ast.walk(tree) if isinstance(node, ast.Name)}
    names |= {node.attr for node in ast.walk(tree) if isinstance(node, ast.Attribute)}
    return names, imports


def test_the_trainer_imports_no_preference_learning_and_has_no_feedback_branch(root):
    names, imports = names_and_imports(root / "drq_pref" / "trainer.py")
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
