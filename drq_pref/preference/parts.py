"""One loader for the four seams of preference learning: the sampler, the teacher, the reward learner, the reset rule.

A setting names a built-in (`sampler.name=pls`) or your own part as `module.path:Name` (importable, i.e. on
PYTHONPATH). Either way the object named is a factory, and the part is `factory(settings, seed)`: the seam's
section of the settings (`sampler`, `teacher`, `reward`, `cer`) and the run's seed. What it returns must satisfy
the seam's Protocol (`Sampler`, `Teacher`, `RewardLearner`, `ResetRule`), checked by isinstance. A class whose
`__init__(settings, seed)` builds the part is the usual factory; a function that returns one does as well, and
`fixed(part)` is the factory of a part that reads no settings (a stateless sampling function, as the built-in
samplers are). The built-ins sit in the same tables, as factories, and are built by the same code.

The run's checks resolve each name (`factory`) before Hydra composes, and build each part once (`load_part`) on
the composed settings, so that a bad name or a part that does not fit its Protocol is one line before anything is
written; the feedback session and `drq_pref.run.build` then build the parts the run uses.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping

from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.imports import import_named, one_line
from drq_pref.preference.cer import CER, ResetRule
from drq_pref.preference.reward_learning import BradleyTerry, RewardLearner
from drq_pref.preference.samplers import SAMPLERS, Sampler
from drq_pref.preference.teachers import PRESETS, ScriptedTeacher, Teacher

Factory = Callable[[Any, int], Any]


def fixed(part: Any) -> Factory:
    """The factory of a part that reads no settings and keeps no state: `part` itself, whatever they are."""
    return lambda settings, seed: part


def _scripted(preset: str) -> Factory:
    return lambda settings, seed: ScriptedTeacher.preset(preset, seed=seed)


@dataclass(frozen=True)
class Seam:
    key: str  # the setting that names the part
    label: str  # what a refusal of an unknown built-in calls it
    protocol: type
    built_in: Mapping[str, Factory]
    elsewhere: tuple[str, ...] = ()  # valid names that the run builds without this loader (teacher=human)


SEAMS: dict[str, Seam] = {
    "sampler": Seam("sampler.name", "sampler", Sampler, {name: fixed(f) for name, f in SAMPLERS.items()}),
    "teacher": Seam("teacher.name", "teacher", Teacher, {name: _scripted(name) for name in PRESETS}, ("human",)),
    "learner": Seam("reward.learner", "reward.learner", RewardLearner, {"bradley_terry": BradleyTerry}),
    "rule": Seam("cer.rule", "cer.rule", ResetRule, {"cer": CER.from_settings}),
}


def _imported(key: str, path: str) -> Factory:
    return import_named(path, f"{key}={path!r}", "the part as Name(settings, seed)")


def factory(kind: str, name: Any) -> Factory:
    """What `name` stands for at seam `kind`: a built-in's factory, or the object a `module.path:Name` imports."""
    seam = SEAMS[kind]
    if isinstance(name, str) and ":" in name:
        return _imported(seam.key, name)
    if name not in seam.built_in:
        names = ", ".join((*seam.built_in, *seam.elsewhere))
        raise DrqPrefError(f"unknown {seam.label} {name!r}: choose one of {names}, or your own as "
                           f"{seam.key}=module.path:Name")
    return seam.built_in[name]


def missing_members(protocol: type, part: Any) -> list[str]:
    """The members of `protocol` that `part` (an instance, or a class) lacks, in the protocol's order."""
    names = [n for n in (*getattr(protocol, "__annotations__", {}), *vars(protocol))
             if n == "__call__" or not n.startswith("_")]
    return [n for n in dict.fromkeys(names) if getattr(part, n, None) is None]


def release(part: Any) -> None:
    """A part's `close()`, where it has one: none of the Protocols asks for it, but a part of yours that holds a
    file or a connection is let go of when the run (or the settings' check that built it) is done with it."""
    close = getattr(part, "close", None)
    if callable(close):
        close()


def load_part(kind: str, name: Any, settings: Any, seed: int) -> Any:
    """The part `name` builds from the seam's section of the settings and the run's seed, checked against the
    seam's Protocol."""
    seam = SEAMS[kind]
    try:
        part = factory(kind, name)(settings, seed)
    except DrqPrefError:
        raise
    except Exception as exc:  # a user's constructor: what it raised, in one line
        raise DrqPrefError(f"{seam.key}={name!r}: building it as {name}(settings, seed) raised {one_line(exc)}") from None
    if not isinstance(part, seam.protocol):
        raise DrqPrefError(f"{seam.key}={name!r} builds a {type(part).__name__}, which is no {seam.protocol.__name__}:"
                           f" it lacks {', '.join(missing_members(seam.protocol, part)) or 'a member'}")
    return part


def state_of(part: Any) -> Any:
    """What a part gives to the checkpoint: its `state_dict()`, or None from one that keeps no state."""
    return part.state_dict() if hasattr(part, "state_dict") else None


def restore(part: Any, state: Any) -> None:
    """A part's state back from a checkpoint; None (one written before the part kept any) leaves its own."""
    if state is not None and hasattr(part, "load_state_dict"):
        part.load_state_dict(state)
