"""A run's result logs without their wall-time columns, for the checks that a stopped and resumed run writes
what the same run unbroken writes (deterministic=true, same machine and thread count): `check_kill.py` and
tests/run/test_resume.py."""
from __future__ import annotations

from pathlib import Path

from drq_pref.foundations.files import read_rows

CLOCK_FIELDS = frozenset({"total_time", "fps", "reward_train_s", "relabel_s"})  # the only columns allowed to differ
RESULT_LOGS = ("eval.csv", "feedback.csv", "train.csv")


def clockless_logs(run_dir: Path) -> dict[str, list[dict[str, str]]]:
    return {name: [{k: v for k, v in row.items() if k not in CLOCK_FIELDS} for row in read_rows(run_dir / name)]
            for name in RESULT_LOGS}
