"""What `drq-pref-train --help-settings` and the settings page say of each key: its default as a reader needs it
(never an interpolation, `???` or `{}`), which task files and methods change it, and for one composition
(`--help-settings task=walker_walk method=policer`) the value that run will use and what set it.

A key's default lives in its part's section (settings.py of each folder); a task file, then a method file, then a
preset change some of them, as Hydra composes them. So who changes a key is found by composing: each task that
has a file of its own (with the default method), and each method (on the default task), compared with the
sections' defaults.
"""
from __future__ import annotations

import functools
import re
from typing import Any

from omegaconf import OmegaConf

from drq_pref.run.compose import CONFIG_DIR, compose
from drq_pref.foundations.settings import Key
from drq_pref.run.settings import all_keys, resolved

DEFAULT_TASK = "walker_walk"
# what a resolver a default names computes, in words
RESOLVERS = {"cer_delta": "cer.delta_numerator / |A| (the task's action dimensions)"}


def _one_line(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, (dict, list)) or OmegaConf.is_config(value):
        plain = OmegaConf.to_container(value) if OmegaConf.is_config(value) else value
        return "none" if not plain else OmegaConf.to_yaml({"v": plain}).split(":", 1)[1].strip().replace("\n", " ")
    return OmegaConf.to_yaml({"v": value})[3:].strip() if isinstance(value, str) else str(value).lower() \
        if isinstance(value, bool) else str(value)


def _flow(value: Any) -> str:
    """A list or mapping on one line, as the command line writes it."""
    plain = OmegaConf.to_container(value) if OmegaConf.is_config(value) else value
    if isinstance(plain, (list, dict)):
        return "none" if not plain else re.sub(r"\s+", " ", OmegaConf.to_yaml(OmegaConf.create({"v": plain}))
                                                .split(":", 1)[1]).strip() if isinstance(plain, dict) else \
            "[" + ", ".join(str(v) for v in plain) + "]"
    return _one_line(plain)


def derived(key: Key) -> bool:
    return isinstance(key.default, str) and "${" in key.default


def shown_default(key: Key, resolved: Any = None, where: str = "") -> str:
    """The default in words: a task's own value says so, an interpolation says what it is made of (and, given
    what it comes to in a composition, that too)."""
    if key.default == "???":
        return "the task's"
    if isinstance(key.default, str) and "${" in key.default:
        resolver = re.match(r"\$\{(\w+):", key.default)
        words = RESOLVERS.get(resolver.group(1), key.default) if resolver else \
            re.sub(r"\$\{([\w.]+)\}", r"<\1>", key.default)
        return words if resolved is None else f"{words}: {_flow(resolved)}{where}"
    return _flow(key.default)


def _tasks() -> list[str]:
    return sorted(p.stem for p in (CONFIG_DIR / "task").glob("*.yaml")
                  if "task_name: ???" not in p.read_text() and p.stem != "custom")


def _methods() -> list[str]:
    return sorted(p.stem for p in (CONFIG_DIR / "method").glob("*.yaml"))


def _values(cfg: Any) -> dict[str, Any]:
    return {name: resolved(cfg, name) for name in all_keys()}


@functools.lru_cache(maxsize=1)
def _base() -> dict[str, Any]:
    """Every key's value in a run of the default task and method."""
    return _values(compose([f"task={DEFAULT_TASK}"], check=False))


@functools.lru_cache(maxsize=1)
def changed_by() -> dict[str, list[str]]:
    """key -> 'walker_walk: 512', 'qpa: 1', ...: each task file and method that changes the key's default."""
    default = {name: key.default for name, key in all_keys().items()}
    out: dict[str, list[str]] = {}
    base = _base()
    for task in _tasks():
        values = _values(compose([f"task={task}"], check=False))
        for name, value in values.items():
            if name != "task_name" and _flow(value) != _flow(default[name]) and "${" not in str(default[name]):
                out.setdefault(name, []).append(_change(task, value))
    for method in _methods():
        values = _values(compose([f"task={DEFAULT_TASK}", f"method={method}"], check=False))
        for name, value in values.items():
            if name != "method.name" and _flow(value) != _flow(base[name]) and "${" not in str(default[name]):
                out.setdefault(name, []).append(_change(method, value))
    return out


def _plain_default(key: Key, base: dict[str, Any]) -> str:
    """A derived default with what it comes to on the default task and method (cer.delta: 30 / 6 = 5.0)."""
    return shown_default(key, base[key.name], f" on {DEFAULT_TASK}, drqv2") if derived(key) else shown_default(key)


def _change(who: str, value: Any) -> str:
    """'walker_walk: 512'; a list or a mapping (a task's criteria, its paper hours) is named, not spelt out."""
    plain = OmegaConf.to_container(value) if OmegaConf.is_config(value) else value
    return f"{who} (its own)" if isinstance(plain, (list, dict)) else f"{who}: {_flow(value)}"


def _type(key: Key) -> str:
    import typing

    kind = [a for a in typing.get_args(key.type) if a is not type(None)] or [key.type]
    name = getattr(kind[0], "__name__", str(kind[0]).replace("typing.", ""))
    return f"{name}; {key.check.says if key.check is not None else 'any: ' + str(key.any_value)}"


def rows() -> list[tuple[str, str, str, str, str]]:
    """(key, default, type and range, changed by, meaning) for every key: the settings page's table."""
    changes, base = changed_by(), _base()
    return [(key.name, _plain_default(key, base), _type(key), "; ".join(changes.get(key.name, [])), key.doc)
            for key in all_keys().values()]


def describe(overrides: list[str] | None = None) -> str:
    """The listing `--help-settings` prints: every key with its default, range, meaning and who changes it; with
    `overrides` (a composition, as `drq-pref-train` takes it), each key's value in that run and what set it."""
    from drq_pref.foundations.settings import sections
    from drq_pref.run.settings import Settings

    docs, lines, head = dict(sections(Settings)), [], ""
    stages = _stages(overrides) if overrides else None
    changes = changed_by() if stages is None else {}
    for key in all_keys().values():
        if key.name.rpartition(".")[0] != head:
            head = key.name.rpartition(".")[0]
            lines.append(f"\n[{head}] {docs[head]}" if head else "")
        if stages is None:
            by = changes.get(key.name)
            lines.append(f"{key.name} = {_plain_default(key, _base())}  ({_type(key)})"
                         + (f"  changed by {', '.join(by)}" if by else ""))
        else:
            value, source = _set_by(key, stages, overrides)
            lines.append(f"{key.name} = {value}  ({source})")
        lines.append(f"    {key.doc}")
    if stages is not None:
        lines.insert(0, "The settings of drq-pref-train " + " ".join(overrides) + ", each with what set it:\n")
    return "\n".join(lines).lstrip("\n")


def _stages(overrides: list[str]) -> list[tuple[str, dict[str, Any]]]:
    """The composition built up as Hydra builds it: the sections' defaults, the task, the method, a preset,
    then the rest of what was typed; each stage's values."""
    named = {w.split("=", 1)[0]: w for w in overrides if "=" in w}
    so_far: list[str] = []
    stages: list[tuple[str, dict[str, Any]]] = []
    task = named.get("task")
    for label, words in (("the task " + task.split("=", 1)[1] if task else "", [task]),
                         ("the method " + named["method"].split("=", 1)[1] if "method" in named else "", [named.get("method")]),
                         ("the preset " + named["preset"].split("=", 1)[1] if "preset" in named else "", [named.get("preset")]),
                         ("you", list(overrides))):
        words = [w for w in words if w]
        if not label or not words:
            continue
        so_far = words if label == "you" else [*so_far, *words]
        stages.append((label, _values(compose(so_far, check=False))))
    return stages


def _set_by(key: Key, stages: list[tuple[str, dict[str, Any]]], overrides: list[str]) -> tuple[str, str]:
    """The key's value in the last stage, and the stage that last changed it (a derived key: derived, unless
    typed)."""
    final = stages[-1][1][key.name]
    if derived(key):
        typed = any(w.split("=", 1)[0] == key.name for w in overrides)
        return (_flow(final), "set by you") if typed else (shown_default(key, final), "derived")
    source, before = "default", _flow(key.default)
    for label, values in stages:
        now = _flow(values[key.name])
        if now != before:
            source = f"set by {label}"
        before = now
    return _flow(final), source
