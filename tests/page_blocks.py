"""The code blocks of a documentation page, so that the tests run them as printed: the Python blocks, and the
shell blocks a page marks `<!-- quick: ... -->` on the line before them (short enough to run whole)."""
import re
from pathlib import Path

QUICK = "<!-- quick"


def python_blocks(page: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", page.read_text(), re.S)


def quick_blocks(page: Path) -> list[list[str]]:
    """Each quick shell block's commands, one a line (a trailing `\\` joins the next line to it)."""
    found = re.findall(r"^" + re.escape(QUICK) + r"[^\n]*-->\n```bash\n(.*?)```", page.read_text(), re.S | re.M)
    return [[c.strip() for c in block.replace("\\\n", " ").splitlines() if c.strip() and not c.startswith("#")]
            for block in found]
