"""`module.path:Name`, the one way a user's own code comes in (a task's factory, a sampler, a teacher, a reward
learner, a reset rule): imported from sys.path (PYTHONPATH), and every way that can fail worded as one line."""
from __future__ import annotations

import difflib
import importlib
from typing import Any

from drq_pref.foundations.errors import DrqPrefError


def one_line(exc: BaseException) -> str:
    """`Type: message` on one line, however many lines the message had."""
    return f"{type(exc).__name__}: {' '.join(str(exc).split()) or 'no message'}"


def import_module(module_name: str, where: str) -> Any:
    """The module, or one line: not found (and where to put it), or what importing it raised."""
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name and (module_name == exc.name or module_name.startswith(f"{exc.name}.")):
            raise DrqPrefError(f"{where}: cannot import module {module_name!r} ({one_line(exc)}): put the folder "
                               f"that holds it on PYTHONPATH, or install it") from None
        raise DrqPrefError(f"{where}: importing module {module_name!r} raised {one_line(exc)}") from None
    except Exception as exc:
        raise DrqPrefError(f"{where}: importing module {module_name!r} raised {one_line(exc)}") from None


def import_named(path: str, where: str, builds: str) -> Any:
    """The callable `module.path:Name` names (the name may be dotted: `module:Class.build`). `where` opens each
    error (e.g. "task 'm:f'"), `builds` ends the one for an object that is not callable."""
    module_name, _, attr = path.partition(":")
    if not module_name or not attr:
        raise DrqPrefError(f"{where}: name your own code as module.path:Name")
    found: Any = import_module(module_name, where)
    for part in attr.split("."):
        if not hasattr(found, part):
            close = difflib.get_close_matches(part, [n for n in dir(found) if not n.startswith("_")], n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise DrqPrefError(f"{where}: cannot import {attr!r} from module {module_name!r}: it has no "
                               f"{part!r}{hint}")
        found = getattr(found, part)
    if not callable(found):
        raise DrqPrefError(f"{where}: {attr!r} in module {module_name!r} is a {type(found).__name__}, not a "
                           f"callable that builds {builds}")
    return found
