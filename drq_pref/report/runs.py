"""A sweep's runs read back from their directories, and what the sweep asked for but does not (yet) hold."""
from __future__ import annotations

import csv
import itertools
import math
import os
import re
from dataclasses import dataclass, field
from decimal import Decimal
from pathlib import Path
from typing import Any

from drq_pref.run import checkpoint
from drq_pref.run.run_info import read_config
from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.files import read_rows
from drq_pref.foundations.text import for_markdown
from drq_pref.foundations.untrusted import bracket_depth, read_yaml


def _number(value: str) -> float | None:
    try:
        return float(value) if value not in ("", None) else None
    except ValueError:
        return None


@dataclass
class Run:
    path: Path
    task: str
    method: str
    seed: int
    num_train_frames: int
    frame: int  # of its newest checkpoint: where it stands
    config: dict[str, Any]
    eval: list[dict[str, float | None]] = field(default_factory=list)
    feedback: list[dict[str, Any]] = field(default_factory=list)
    divergences: list[dict[str, str]] = field(default_factory=list)  # divergence.csv: every event, whatever its action

    @property
    def finished(self) -> bool:
        """Trained to its budget, with the final evaluation on record: an eval.csv cut short (a copy, a crash
        of an older version) would otherwise score the run by an earlier evaluation."""
        if self.frame < self.num_train_frames:
            return False
        evaluates = int(self.config.get("num_eval_episodes", 1) or 0) > 0
        return not evaluates or bool(self.eval) and self.eval[-1].get("frame") == self.frame

    @property
    def shown(self) -> str:
        """'task / method / seed N' as Markdown text: the names are a stranger's (run_info.json), shown as written."""
        return f"{for_markdown(self.task)} / {for_markdown(self.method)} / seed {self.seed}"

    @property
    def stands_at(self) -> str:
        """Where an unfinished run stands, in words."""
        if self.frame < self.num_train_frames:
            return f"at frame {self.frame} of {self.num_train_frames}"
        last = self.eval[-1].get("frame") if self.eval else None
        return f"checkpoint at frame {self.frame} but eval.csv ends at {last if last is not None else 'no row'}"

    @property
    def metric(self) -> str:
        """Meta-World is scored by success rate, DMC by episode return (the paper's figures)."""
        return "success" if any(row.get("success") is not None for row in self.eval) else "episode_return"

    def curve(self, column: str) -> tuple[list[float], list[float]]:
        rows = [r for r in self.eval if r.get(column) is not None]
        return [r["frame"] for r in rows], [r[column] for r in rows]

    @property
    def final_score(self) -> float | None:
        _, values = self.curve(self.metric)
        return values[-1] if values else None


def load_run(path: Path) -> Run:
    cfg = read_config(path)
    found = checkpoint.find(path)
    frame = checkpoint.read_meta(found)["frame"] if found is not None else 0
    evals = [{k: _number(v) for k, v in row.items()} for row in read_rows(path / "eval.csv")]
    feedback = [{k: (v if k == "sampler" else _number(v)) for k, v in row.items()}
                for row in read_rows(path / "feedback.csv")]
    return Run(path, cfg["task_name"], cfg["method"]["name"], int(cfg["seed"]), int(cfg["num_train_frames"]), frame,
               cfg, evals, feedback, read_rows(path / "divergence.csv"))


def find_runs(root: Path) -> tuple[list[Run], list[str]]:
    """Every run under `root` (a directory with run_info.json), and a note for each that cannot be read."""
    runs, notes = [], []
    for info in sorted(root.rglob("run_info.json")):
        if any(part.startswith("attempt-before-") for part in info.relative_to(root).parts):
            continue  # a requeued job's first attempt, set aside before it restarted
        try:
            runs.append(load_run(info.parent))
        except (OSError, ValueError, KeyError, TypeError, csv.Error, DrqPrefError) as exc:
            notes.append(f"{info.parent}: unreadable ({type(exc).__name__}: {exc})")
    return runs, notes


GRID = ("task", "method", "seed")  # the sweep's keys a run is found by
SWEEP_RUNS = 100_000  # no real sweep asks for more: 100 tasks × 10 methods × 100 seeds
OVERRIDE_CHARS = 1 << 14  # a sweep's command line: a few hundred characters (Hydra's parser takes 8 µs each)
OVERRIDE_DEPTH = 8  # brackets in an override's value (a list, a dict, a sweep); the parser recurses per level
_QUOTED = re.compile(rb"'(?:[^'\\]|\\.)*'|\"(?:[^\"\\]|\\.)*\"", re.DOTALL)


def expected_grid(root: Path) -> set[tuple[str, str, int]] | None:
    """(task, method, seed) the sweep asked for, from Hydra's multirun.yaml; None when there is none. The file is
    a stranger's (`read_yaml`), and the grid is counted from its parsed overrides before it is expanded: a range
    of a trillion seeds is a few bytes."""
    path = root / "multirun.yaml"
    if not os.path.lexists(path):  # a dangling link is there, and refused
        return None
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    try:
        multirun = read_yaml(path)
    except DrqPrefError as exc:
        raise DrqPrefError(f"{exc}; move it aside to report the runs alone") from None
    try:
        words = multirun["hydra"]["overrides"]["task"]
        if not isinstance(words, list) or not all(isinstance(w, str) for w in words):
            raise TypeError("hydra.overrides.task is not a list of strings")
        _check_words(path, words)
        defaults = {"task": [str(multirun.get("task_name", ""))], "method": [str(multirun["method"]["name"])],
                    "seed": [str(multirun["seed"])]}
        swept = {}
        for override in OverridesParser.create().parse_overrides(words):
            key = override.get_key_element()
            key = "task" if key == "task_name" else key  # a task without a file of its own: task=dmc task_name=X
            if key in GRID:
                swept[key] = override
        if math.prod(_sweep_size(o) for o in swept.values()) > SWEEP_RUNS:
            raise DrqPrefError(f"{path} sweeps {' '.join(str(o.input_line)[:80] for o in swept.values())}: more "
                               f"runs than the {SWEEP_RUNS:,} a sweep may (task × method × seed), refused unexpanded; "
                               f"move it aside to report the runs alone")
        grid = {**defaults, **{key: list(o.sweep_string_iterator()) if o.is_sweep_override()
                               else [o.get_value_element_as_str()] for key, o in swept.items()}}
        return {(t, m, int(s)) for t, m, s in itertools.product(grid["task"], grid["method"], grid["seed"])}
    except (HydraException, KeyError, TypeError, AttributeError, ValueError, RecursionError) as exc:
        raise DrqPrefError(f"{path} is not a Hydra multirun.yaml ({type(exc).__name__}: "
                           f"{' '.join(str(exc).split())[:120]}); move it aside to report the runs alone") from None


def _check_words(path: Path, words: list[str]) -> None:
    """The sweep's override words bounded before Hydra's parser sees them, in length and in bracket depth."""
    chars = sum(len(w) for w in words)
    deepest = max((bracket_depth(w.encode(), _QUOTED, b"[{(", b"]})") for w in words), default=0)
    if chars > OVERRIDE_CHARS or deepest > OVERRIDE_DEPTH:
        raise DrqPrefError(f"{path}'s overrides run to {chars:,} characters nesting {deepest} brackets deep, more "
                           f"than a sweep's {OVERRIDE_CHARS:,} and {OVERRIDE_DEPTH}: refused")


def _sweep_size(override: Any) -> int:
    """How many values one parsed override stands for (SWEEP_RUNS + 1 for any more), without expanding it: a
    choice's list, a range's length by arithmetic. One that cannot be counted from the file alone (an interval, a
    glob over config files) is a HydraException, as expanding it would be."""
    from hydra.core.override_parser.types import ChoiceSweep, RangeSweep
    from hydra.errors import HydraException

    value = override.value()
    if not override.is_sweep_override():
        return 1
    if isinstance(value, list):
        return len(value)
    if isinstance(value, ChoiceSweep):
        return len(value.list)
    if isinstance(value, RangeSweep) and value.start is not None and value.stop is not None and value.step:
        start, stop, step = value.start, value.stop, value.step
        if all(type(x) is int for x in (start, stop, step)):
            length = -((start - stop) // step)  # len(range(...)), which overflows past 2**63
        else:  # Hydra steps a float range in Decimal
            length = (Decimal(stop) - Decimal(start)) / Decimal(step)
        return max(0, math.ceil(min(length, SWEEP_RUNS + 1)))
    raise HydraException(f"the sweep {override.input_line or override.key_or_group!r} cannot be counted from "
                         f"multirun.yaml alone")
