"""The Python blocks of a documentation page, so that the tests run them as printed."""
import re
from pathlib import Path


def python_blocks(page: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", page.read_text(), re.S)
