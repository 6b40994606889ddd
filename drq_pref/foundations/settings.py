"""A setting's one home: a field of its part's section (a dataclass beside the part that reads it) holding its
default, its type (the annotation), its allowed values (a `Check`) and one line saying what it means.

Hydra composes the YAML files onto these sections, so an unknown key or a value of the wrong type is Hydra's to
refuse; the range is the field's `Check`, run on a command-line value as typed and again on the composed config.
A key whose every value is fine says why instead (`any_value`)."""
from __future__ import annotations

import copy
import dataclasses
import math
import typing
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator

from drq_pref.foundations.errors import DrqPrefError, is_number


@dataclass(frozen=True)
class Check:
    """A range: `test(key, value)` raises one line when `value` lies outside; `refuses` is one value it refuses
    (offered by the test that walks every key); `says` is the range in words (for `--help-settings`)."""

    test: Callable[[str, Any], None]
    refuses: Any
    says: str

    def __call__(self, key: str, value: Any) -> None:
        self.test(key, value)


def setting(default: Any, doc: str, check: Check | None = None, *, any_value: str | None = None,
            imports: bool = False, secret: bool = False) -> Any:
    """A section's field. `imports`: its check imports a module a name points at, or probes the machine, so a
    stranger's recorded settings skip it (the reader that builds the part checks it, `envs/trust.py`). `secret`:
    its value is never written where a run records its settings (run_info.json, W&B): a run travels."""
    meta = {"doc": doc, "check": check, "any_value": any_value, "imports": imports, "secret": secret}
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: copy.deepcopy(default), metadata=meta)
    return field(default=default, metadata=meta)


def section(kind: type, doc: str) -> Any:
    """A nested section (`feedback.first_session`), itself a dataclass of settings."""
    return field(default_factory=kind, metadata={"doc": doc})


@dataclass(frozen=True)
class Key:
    name: str  # dotted, as the command line writes it
    type: Any
    default: Any
    doc: str
    check: Check | None
    any_value: str | None
    imports: bool
    secret: bool = False


def keys(kind: type, prefix: str = "") -> Iterator[Key]:
    """Every key of a section, its nested sections' keys dotted, in the order they are declared."""
    hints = typing.get_type_hints(kind)
    for f in dataclasses.fields(kind):
        if dataclasses.is_dataclass(hints[f.name]):
            yield from keys(hints[f.name], f"{prefix}{f.name}.")
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc]
        m = f.metadata
        yield Key(prefix + f.name, hints[f.name], default, m.get("doc", ""), m.get("check"), m.get("any_value"),
                  m.get("imports", False), m.get("secret", False))


def sections(kind: type, prefix: str = "") -> Iterator[tuple[str, str]]:
    """(dotted name, doc) of each nested section."""
    hints = typing.get_type_hints(kind)
    for f in dataclasses.fields(kind):
        if dataclasses.is_dataclass(hints[f.name]):
            yield prefix + f.name, f.metadata.get("doc", "")
            yield from sections(hints[f.name], f"{prefix}{f.name}.")


# ---------------------------------------------------------------------------------------- the shapes most keys share
def whole(minimum: int = 1, maximum: int | None = None, why: str = "") -> Check:
    """An integer in [minimum, maximum] (a bool is no integer here: YAML's true would read as 1)."""
    says = ("a positive integer" if minimum == 1 else f"an integer >= {minimum}") if maximum is None \
        else f"an integer in {minimum}..{maximum}"

    def test(key: str, value: Any) -> None:
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum \
                or (maximum is not None and value > maximum):
            raise DrqPrefError(f"{key} must be {says}, got {value!r}{why}")
    return Check(test, minimum - 1, says)


def interval(low: float, high: float, ends: str = "()") -> Check:
    """A number between `low` and `high`, each end open `(` or closed `[`; NaN never passes (it passes every
    comparison's negation and makes what it touches NaN) and an infinite end is always open."""
    says = {(0, math.inf, "()"): "a positive number", (0, math.inf, "[)"): "a non-negative number",
            (-math.inf, math.inf, "()"): "a finite number"}.get((low, high, ends),
                                                               f"a number in {ends[0]}{low:g}, {high:g}{ends[1]}")

    def test(key: str, value: Any) -> None:
        inside = is_number(value) and (low <= value if ends[0] == "[" else low < value) \
            and (value <= high if ends[1] == "]" else value < high)
        if not inside:
            raise DrqPrefError(f"{key} must be {says}, got {value!r}")
    refuses = high + 1 if math.isfinite(high) else (low - 1 if math.isfinite(low) else float("nan"))
    return Check(test, refuses, says)


def _switch(key: str, value: Any) -> None:
    if not isinstance(value, bool):  # a string such as 'maybe', or 1, would otherwise read as true
        raise DrqPrefError(f"{key} must be true or false, got {value!r}")


SWITCH = Check(_switch, "maybe", "true | false")
POSITIVE_INT, NON_NEGATIVE_INT = whole(1), whole(0)
POSITIVE, FINITE, FRACTION = interval(0, math.inf), interval(-math.inf, math.inf), interval(0, 1, "[]")


def one_of(*names: str) -> Check:
    def test(key: str, value: Any) -> None:
        if value not in names:
            raise DrqPrefError(f"unknown {key} {value!r}: choose one of {', '.join(names)}")
    return Check(test, "no_such_choice", " | ".join(names))


def or_null(part: Check, null_means: str = "") -> Check:
    """null (the setting's automatic choice) or what `part` accepts."""
    def test(key: str, value: Any) -> None:
        if value is not None:
            part(key, value)
    return Check(test, part.refuses, f"{part.says} | null" + (f" ({null_means})" if null_means else ""))


def named(function: Callable[[], Callable[[Any], Any]], refuses: Any, says: str) -> Check:
    """A module's own check of a name (a task, a device, a part), imported when first used: it raises its own
    one line."""
    return Check(lambda key, value: function()(value), refuses, says)


def mapping(example: str, values: Check | None = None) -> Check:
    """A mapping of names to values (each checked by `values`)."""
    def test(key: str, value: Any) -> None:
        if not isinstance(value, typing.Mapping):  # a DictConfig is one
            raise DrqPrefError(f"{key} must be a mapping, e.g. {key}={example}, got {value!r}")
        for name, item in value.items():
            if values is not None:
                values(f"{key}.{name}", item)
    return Check(test, "not_a_mapping", "a mapping" + (f" (each value {values.says})" if values else ""))
