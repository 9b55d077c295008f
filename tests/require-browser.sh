#!/usr/bin/env bash
# The browser tests' headless Chromium and its WebDriver: install them (Debian packages, as
# root) when they are missing, or fail at once naming the packages.
set -euo pipefail
. "$(dirname "$0")/require-packages.sh"
missing() {
    for tool in /usr/bin/chromium /usr/bin/chromedriver; do
        [ -x "$tool" ] || { echo "$tool"; return 0; }
    done
}
require_packages require-browser.sh "chromium chromium-driver" "the web interface's browser tests"
