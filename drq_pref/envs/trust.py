"""Which task names run code of their own, and refusing those that a file someone handed you names.

Building a built-in task (a DMC or Meta-World name) or a plain registered Gymnasium ID imports nothing new. A
factory (`module.path:callable`) imports its module and calls what it names; `gym:module:ID` imports `module`
(Gymnasium's own form: the module registers ID). That is by design when you type the name; when a saved run or a
dataset names it, it would run a stranger's choice of code as you, so its readers refuse it unless the same
command or call names the task too (`--task`, `task=`) or trusts the file's code outright (`trust_code`).
"""
from __future__ import annotations

import re

from drq_pref.foundations.errors import DrqPrefError

GYM_PREFIX = "gym:"
# a Gymnasium ID may carry a namespace (gym:ALE/Pong-v5): that one `/` is part of a name no config file is read for
_PLAIN = re.compile(r"(gym:[A-Za-z0-9][A-Za-z0-9_.-]*/)?[A-Za-z0-9][A-Za-z0-9_.:-]{0,199}")


def imported_by(task_name: str) -> str | None:
    """The module that building `task_name` would import (a factory's, or `gym:module:ID`'s), None for a name
    that imports nothing of anyone's choosing."""
    name = str(task_name)
    if name.startswith(GYM_PREFIX):
        env_id = name[len(GYM_PREFIX):]
        return env_id.partition(":")[0] if ":" in env_id else None
    return name.partition(":")[0] if ":" in name else None


def check_named_task(task_name: object, named_in: str, allow: str, given: str | None = None,
                     trust_code: bool = False, env_kwargs: object = None) -> str:
    """`task_name` as `named_in` (a file someone handed you) names it, refused in one line if building it would
    import a module that neither `given` (the task this command or call named itself) nor `trust_code` allows.
    The file's `env_kwargs` for a Gymnasium env go to its constructor (`max_episode_steps=10**9` makes an episode
    that never ends, a file path makes it read that file): they count as the task's code. `allow` says how the
    user would allow it. With `trust_code`, what it imports is printed."""
    if not isinstance(task_name, str) or not task_name:
        raise DrqPrefError(f"{named_in} names no task (got {task_name!r})")
    module = imported_by(task_name)
    if given == task_name or module is None and not (env_kwargs and task_name.startswith(GYM_PREFIX)):
        return task_name
    if module is None:
        if trust_code:
            return task_name
        raise DrqPrefError(f"{named_in} gives task {task_name!r} the env_kwargs {str(env_kwargs)[:80]}, which go to "
                           f"its environment's constructor; nothing was built. If you trust them, {allow}")
    if trust_code:
        import sys

        print(f"drq_pref: trust_code: building task {task_name!r} from {named_in} imports module {module!r}",
              file=sys.stderr, flush=True)
        return task_name
    raise DrqPrefError(f"{named_in} names task {task_name!r}, which would import module {module!r} and run its "
                       f"code; nothing was imported. If you trust it, {allow}")


def check_plain_name(task_name: object, named_in: str) -> str:
    """A task's name as a file records it: a name, never a path (no `/` but a Gymnasium ID's namespace, no `..`,
    nothing Hydra would read as a file of its own), of letters, digits and `_ . : -` only."""
    if not isinstance(task_name, str) or not _PLAIN.fullmatch(task_name) or ".." in task_name:
        raise DrqPrefError(f"{named_in} names task {str(task_name)[:80]!r}, which is not a task's name (letters, "
                           f"digits and _ . : - only, no path): refused")
    return task_name
