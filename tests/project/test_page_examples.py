"""The site's Python examples run exactly as printed (at their quick budgets): your own task, your own part, the
API's parts. (The dataset page's block runs in tests/preference/test_dataset.py, on a dataset a run exported.)"""
import subprocess
import sys

import pytest
from page_blocks import python_blocks


@pytest.mark.parametrize("page, trains", [("own-task.md", True), ("own-part.md", True), ("api.md", False)])
def test_the_pages_example_runs(root, tmp_path, page, trains):
    blocks = python_blocks(root / "docs" / page)
    assert len(blocks) == 1, page
    script = tmp_path / "example.py"
    script.write_text(blocks[0])
    out = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    if trains:
        assert (tmp_path / "runs").is_dir() and out.stdout.strip()
