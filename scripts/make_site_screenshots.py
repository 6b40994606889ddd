"""Screenshots of the documentation site (the home page and one method page), built strictly and opened in
headless Chromium.

    python scripts/make_site_screenshots.py --out docs/results
"""
from __future__ import annotations

import argparse
import functools
import http.server
import subprocess
import tempfile
import threading
from pathlib import Path

from playwright.sync_api import sync_playwright

from drq_pref.human.browser import launch

REPO = Path(__file__).resolve().parents[1]
PAGES = {"site_home.png": "index.html", "site_method_policer.png": "methods/policer.html",
         "site_settings.png": "settings.html#settings-cer"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "results")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as site:
        subprocess.run([str(REPO / "scripts" / "build_docs.sh"), site], check=True)
        handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=site)
        handler.log_message = lambda *a: None
        server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        threading.Thread(target=server.serve_forever, daemon=True).start()
        with sync_playwright() as pw:
            browser = launch(pw)
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            for name, path in PAGES.items():
                page.goto(f"http://127.0.0.1:{server.server_address[1]}/{path}")
                page.wait_for_load_state("load")
                page.screenshot(path=str(args.out / name))
                print(args.out / name)
            browser.close()
        server.shutdown()


if __name__ == "__main__":
    main()
