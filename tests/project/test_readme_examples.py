"""The README's "Your own task" and "Your own part" examples run exactly as printed (at their quick budgets)."""
import re
import subprocess
import sys

import pytest


def example(root, heading):
    text = (root / "README.md").read_text()
    section = re.split(r"\n##+ ", text.split(f"\n### {heading}\n", 1)[1], maxsplit=1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) == 1, heading
    return blocks[0]


@pytest.mark.parametrize("heading", ["Your own task", "Your own part"])
def test_the_readme_example_runs(root, tmp_path, heading):
    script = tmp_path / "example.py"
    script.write_text(example(root, heading))
    out = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert (tmp_path / "runs").is_dir() and out.stdout.strip()
