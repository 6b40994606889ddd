#!/usr/bin/env bash
# The README's setup command: a virtual environment in .venv/ with the package and its test extras, and
# Debian's Chromium for the labelling page's browser test (installed only where it is missing and apt-get
# can run as root; elsewhere install it yourself: apt-get install chromium).
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/pip install -e '.[test]'
if [ "${SETUP_BROWSER:-1}" = 1 ] && ! [ -x /usr/bin/chromium ]; then  # SETUP_BROWSER=0: no browser (containers)
  if [ "$(id -u)" = 0 ] && command -v apt-get > /dev/null; then
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium > /dev/null; } \
      || echo "setup: apt-get could not install chromium; the browser test will say so" >&2
  else
    echo "setup: /usr/bin/chromium is missing; the browser test needs it (apt-get install chromium)" >&2
  fi
fi
echo "setup: done; source .venv/bin/activate puts drq-pref-train and the other commands on the PATH"
