"""Headless Debian Chromium for the page's browser test and its screenshots (Playwright drives it)."""
from __future__ import annotations

from pathlib import Path
from typing import Any

CHROMIUM = Path("/usr/bin/chromium")
# what a closed network needs: without these Chromium keeps calling out to Google's hosts, and failing
ARGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync")


def launch(playwright: Any) -> Any:
    if not CHROMIUM.exists():
        raise FileNotFoundError(f"{CHROMIUM} is missing: scripts/setup.sh installs Debian's chromium")
    return playwright.chromium.launch(executable_path=str(CHROMIUM), args=list(ARGS))
