"""A sweep's runs read back from their directories, and what the sweep asked for but does not (yet) hold."""
from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drq_pref.run import checkpoint
from drq_pref.run.run_info import read_config
from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.files import read_rows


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


def expected_grid(root: Path) -> set[tuple[str, str, int]] | None:
    """(task, method, seed) the sweep asked for, from Hydra's multirun.yaml; None when there is none."""
    path = root / "multirun.yaml"
    if not path.exists():
        return None
    import itertools

    import yaml
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from hydra.errors import HydraException

    from drq_pref.foundations.errors import DrqPrefError

    try:
        multirun = yaml.safe_load(path.read_text())
        overrides = OverridesParser.create().parse_overrides(multirun["hydra"]["overrides"]["task"])
        values: dict[str, list[str]] = {"task": [multirun.get("task_name", "")],
                                        "method": [multirun["method"]["name"]], "seed": [str(multirun["seed"])]}
    except (yaml.YAMLError, HydraException, KeyError, TypeError, AttributeError) as exc:
        raise DrqPrefError(f"{path} is not a Hydra multirun.yaml ({type(exc).__name__}); move it aside to report "
                           f"the runs alone") from None
    for override in overrides:
        key = override.get_key_element()
        key = "task" if key == "task_name" else key  # a task without a file of its own: task=dmc task_name=X
        if key in ("task", "method", "seed"):
            values[key] = (list(override.sweep_string_iterator()) if override.is_sweep_override()
                           else [override.get_value_element_as_str()])
    return {(t, m, int(s)) for t, m, s in itertools.product(values["task"], values["method"], values["seed"])}
