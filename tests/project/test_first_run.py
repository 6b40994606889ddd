"""The first-run page's run in a minute works as printed: with the virtual environment's commands on the PATH and
nothing else, in a fresh folder, it trains, checkpoints, films and evaluates."""
import os
import shlex
import subprocess
import sys
from pathlib import Path

from page_blocks import quick_blocks


def test_the_first_run_in_a_minute_runs_as_printed(root, tmp_path):
    (commands,) = quick_blocks(root / "docs" / "first-run.md")
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    for command in commands:
        out = subprocess.run(shlex.split(command), cwd=tmp_path, env=env, capture_output=True, text=True,
                             timeout=600)
        assert out.returncode == 0, f"{command}: {out.stderr[-3000:]}"
    run = tmp_path / "runs" / "first_run"
    assert (run / "checkpoint" / "meta.json").is_file() and (run / "first.mp4").stat().st_size > 0
    assert sorted(p.name for p in (run / "videos").iterdir())[-1].endswith(".mp4")
    assert [p.name for p in (run / "evaluations").iterdir()] == ["frame_2504.csv"]
    sessions = (run / "feedback.csv").read_text().splitlines()
    assert len(sessions) == 3  # the header and two feedback sessions
