"""One exception type for every mistake a user can make, so entry points can print one line and exit."""
import sys
from typing import NoReturn


class DrqPrefError(Exception):
    """Bad input or an unusable machine: the message is the whole story, no traceback needed."""


def exit_with_error(prog: str, message: object) -> NoReturn:
    """How every command ends on bad input or a refused run: one line, `prog: error: message`, exit status 2."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    sys.exit(2)


def require_int(name: str, value: object, minimum: int = 1) -> int:
    """`value` as an int of at least `minimum` (bools are not ints here), else one clear line."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        kind = "a positive integer" if minimum == 1 else f"an integer >= {minimum}"
        raise DrqPrefError(f"{name} must be {kind}, got {value!r}")
    return value


def is_number(value: object) -> bool:
    """An int or float from the config, not a bool (YAML's true would otherwise pass as 1)."""
    return not isinstance(value, bool) and isinstance(value, (int, float))
