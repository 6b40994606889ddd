#!/usr/bin/env bash
# The documentation site, built strictly: a warning (a broken link, a page in no table of contents, a reference
# that does not resolve) fails the build. Output in docs/_build/html (or $1).
set -euo pipefail
cd "$(dirname "$0")/.."
.venv/bin/python -m sphinx -W --keep-going -n -q -b html docs "${1:-docs/_build/html}"
