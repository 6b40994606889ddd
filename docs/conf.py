"""The documentation site: Sphinx with furo, pages in Markdown (MyST), the API reference from the docstrings
(autodoc). Sphinx because its autodoc is how this field's Python projects document an API (SB3, imitation) and
its nitpicky mode fails on a reference that does not resolve; furo for a clean, searchable theme; MyST so that
every page stays Markdown that reads the same on GitHub. Generated, never copied: the settings page from the code's one home for settings (`_ext/settings_table.py`), the commands page from
each command's own `--help` (`_ext/command_help.py`), troubleshooting's list of every one-line error from the
package's source (`_ext/error_lines.py`). Built strictly:
`scripts/build_docs.sh` (warnings are errors, every reference must resolve)."""
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path[:0] = [str(DOCS / "_ext"), str(DOCS.parent)]

project = "drq_pref"
author = "drq_pref's developers"
copyright = "2026, drq_pref's developers"
extensions = ["myst_parser", "sphinx.ext.autodoc", "settings_table", "command_help", "fidelity_rows", "error_lines"]
source_suffix = {".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "_ext", "results/**"]  # results/README.md is included whole by results.md
myst_heading_anchors = 3
html_theme = "furo"
import drq_pref  # noqa: E402  (the package's own version, shown in the title)

release = version = drq_pref.__version__
html_title = f"drq_pref {release}"
html_static_path = ["_static"]
html_css_files = ["fit.css"]  # code blocks and tables wrap within the column
nitpicky = True  # an unresolved reference is an error too
autodoc_typehints = "description"
autodoc_member_order = "bysource"
autodoc_mock_imports = []
# names from other projects the docstrings mention; no inventory of theirs is fetched (the build is offline)
nitpick_ignore_regex = [("py:class", r"(torch|numpy|np|omegaconf|pathlib|typing|collections|gymnasium|dm_env)\b.*"),
                        ("py:class", r"(Any|Path|Callable|Mapping|NamedTuple|Protocol|Iterable)"),
                        ("py:class", r"drq_pref\..*"), ("py:class", r"(int|float|str|bool|dict|list|tuple|None)")]
