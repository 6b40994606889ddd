"""run_info.json read back: what a run recorded of itself (its resolved settings, versions, machine), read by
every tool that reads a run (drq-pref-eval, drq_pref.load, an export, another run's reward model, the report, the
wall-clock table, the device check's summary). It may come from anyone, so it is read as data: capped in bytes and
depth, a duplicated key refused, and no `${...}` left in it (the run recorded its settings resolved; an
interpolation would be evaluated on access, and `${cer_delta:...}` builds the task it names)."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.untrusted import read_json

FILE = "run_info.json"


def read_info(run_dir: Path) -> dict[str, Any]:
    """The whole of a run's run_info.json, checked to hold a config (a mapping) and no interpolation."""
    path = Path(run_dir) / FILE
    if not path.is_file():
        raise DrqPrefError(f"{run_dir} is not a run directory (no {FILE})")
    info = read_json(path)
    if not isinstance(info, dict) or not isinstance(info.get("config"), dict):
        found = type(info.get("config") if isinstance(info, dict) else info).__name__
        raise DrqPrefError(f"{path} does not hold a run's config (found a {found})")
    where = _interpolation(info["config"])
    if where is not None:
        raise DrqPrefError(f"{path} holds an interpolation at config.{where} (a run records its settings "
                           f"resolved; an interpolation would be evaluated): refused")
    return info


def read_config(run_dir: Path) -> dict[str, Any]:
    """The resolved config a run recorded: a tool reading a run refuses in one line what is not one."""
    return read_info(run_dir)["config"]


def _interpolation(value: Any, at: str = "") -> str | None:
    """The dotted key of the first string holding `${`, or None."""
    if isinstance(value, str):
        return at or "(top)" if "${" in value else None
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for key, item in items:
        found = _interpolation(item, f"{at}.{key}" if at else str(key))
        if found is not None:
            return found
    return None
