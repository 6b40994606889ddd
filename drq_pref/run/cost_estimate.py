"""How long this run will take: the wall-clock cost model (`cost_model.py`) applied to the run's own schedule.

Before the run has measured anything, the unit costs come from the reference records of the nearest machine
class (`reference_costs.json`, made by scripts/make_reference_costs.py from docs/results): a bf16 run on a
bf16-native CPU takes the Intel Xeon's (recorded in bf16), any other CPU run the AMD EPYC's (fp32); a GPU has no records yet and gets no estimate until it has
measured its own steps. As the run goes, every unit it has done once (an update, an evaluation step, a
feedback session's sampling) is replaced by its own measured cost.
"""
from __future__ import annotations

import json
from dataclasses import asdict, replace
from importlib.resources import files
from pathlib import Path
from typing import Any

from drq_pref.run.cost_model import Schedule, UnitCosts, measure, project, schedule_of

SUITE_REFERENCE = {"dmc": "walker_walk", "metaworld": "window_open"}  # a task without records takes its suite's


def machine_class(device: Any, precision: str) -> str | None:
    """Which records fit: a bf16 run on a CPU doing bf16 natively (AMX, AVX512-BF16), or any other CPU run (fp32,
    the default); None for a GPU."""
    from drq_pref.foundations.machine import bf16_emulated

    if getattr(device, "type", str(device)) != "cpu":
        return None
    return "cpu-bf16" if precision == "bf16" and not bf16_emulated(device) else "cpu"


def reference_units(cfg: Any, device: Any) -> tuple[UnitCosts, str] | None:
    """The reference unit costs for this run's task and method on this machine class, and what they are: the
    task's own records, else its suite's reference task's; the method's own, else PEBBLE's (the records of a
    machine class need not hold every method)."""
    from drq_pref.envs import resolve_task

    kind = machine_class(device, cfg.precision)
    if kind is None:
        return None
    costs = json.loads(files("drq_pref.run").joinpath("reference_costs.json").read_text())
    table = costs[kind]
    task, method = cfg.task_name, cfg.method.name
    tasks = dict.fromkeys((task, SUITE_REFERENCE.get(resolve_task(task)[0], task)))
    methods = dict.fromkeys((method, "pebble" if cfg.reward.learned else method))
    found = next(((t, m, table["runs"][f"{t}/{m}"]) for m in methods for t in tasks if f"{t}/{m}" in table["runs"]),
                 None)
    if found is None:
        return None
    name, used, ref = found
    units = UnitCosts(**ref["units"])
    units = replace(units, update=units.update * cfg.batch_size / ref["batch_size"])  # an update ∝ its batch
    basis = f"from the {name} {used} reference run on {table['machine']}, {ref['precision']}"
    renders = costs["render_s"]["seconds"].get(name, {})
    if cfg.render_quality != ref["render_quality"] and {cfg.render_quality, ref["render_quality"]} <= set(renders):
        extra = renders[cfg.render_quality] - renders[ref["render_quality"]]  # one render per agent step
        units = replace(units, env_step=units.env_step + extra, eval_step=units.eval_step + extra)
        basis += f", its {ref['render_quality']} renders taken as {cfg.render_quality}"
    return units, basis


def units_so_far(run_dir: Path, frames: int, reference: UnitCosts | None) -> UnitCosts | None:
    """The run's own unit costs where it has done the unit, the reference's elsewhere (None: neither)."""
    try:
        measured = measure(run_dir, frames)
    except (OSError, ValueError, KeyError, IndexError, ZeroDivisionError):
        return reference  # too early: no episode, or no timing row yet
    own = asdict(measured.units)
    if reference is None:
        if not measured.counts["update"]:
            return None  # the seed frames alone say nothing of what the rest costs
        return measured.units
    base = asdict(reference)
    return UnitCosts(**{unit: own[unit] if measured.counts[unit] else base[unit] for unit in own})


def whole_and_left(units: UnitCosts, cfg: Any, episode_length: int, frame: int,
                   human: bool = False) -> tuple[float, float]:
    """Seconds the whole budget costs, and what is left of it after `frame`. People's labelling time is not
    counted (no model knows it)."""
    if human:
        units = replace(units, labelling_session=0.0)
    schedule = schedule_of(_plain(cfg), episode_length)

    def cost(s: Schedule) -> float:
        return sum(project(units, s).values())

    whole = cost(schedule)
    done = cost(replace(schedule, frames=frame)) if frame > 0 else 0.0
    return whole, max(whole - done, 0.0)


def _plain(cfg: Any) -> dict[str, Any]:
    from omegaconf import DictConfig, OmegaConf

    return OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else cfg


class RunEstimate:
    """One run's estimate: the reference's at the start, then refreshed from its own logs at an episode's end
    (at once when its first updates are measured, then at most every `every_s`)."""

    def __init__(self, cfg: Any, device: Any, run_dir: Path, episode_length: int, human: bool,
                 every_s: float = 30.0):
        self.cfg, self.run_dir, self.episode_length, self.human, self.every_s = cfg, run_dir, episode_length, human, every_s
        self.reference = reference_units(cfg, device)
        self.at, self.updates = -float("inf"), 0

    def opening(self, frame: int) -> tuple[float, float, str] | None:
        """(whole, left, what it rests on) from the reference; None where there is none (a GPU)."""
        if self.reference is None:
            return None
        whole, left = whole_and_left(self.reference[0], self.cfg, self.episode_length, frame, self.human)
        people = ", not counting people's labelling" if self.human else ""
        return whole, left, f"{self.reference[1]}{people}"

    def refined(self, frame: int, updates: int) -> float | None:
        """Seconds left, from the run's own costs where it has them; None when not due or not yet known."""
        import time

        first_updates = updates and not self.updates
        if time.time() - self.at < self.every_s and not first_updates:
            return None
        units = units_so_far(self.run_dir, self.cfg.num_train_frames, self.reference and self.reference[0])
        if units is None:
            return None
        self.at, self.updates = time.time(), updates
        return whole_and_left(units, self.cfg, self.episode_length, frame, self.human)[1]
