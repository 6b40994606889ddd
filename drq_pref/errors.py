"""One exception type for every mistake a user can make, so entry points can print one line and exit."""


class DrqPrefError(Exception):
    """Bad input or an unusable machine: the message is the whole story, no traceback needed."""
