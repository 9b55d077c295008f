#!/usr/bin/env bash
# The browser tests' headless Chromium and its WebDriver: install them (Debian packages, as
# root) when they are missing, or fail at once naming the packages.
set -euo pipefail
packages="chromium chromium-driver"
missing() {
    for tool in /usr/bin/chromium /usr/bin/chromedriver; do
        [ -x "$tool" ] || { echo "$tool"; return 0; }
    done
}
gone=$(missing)
[ -z "$gone" ] && exit 0
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "require-browser.sh: $gone is missing; installing $packages" >&2
    export DEBIAN_FRONTEND=noninteractive
    apt-get install -y --no-install-recommends $packages >/dev/null ||
        { apt-get update >/dev/null && apt-get install -y --no-install-recommends $packages >/dev/null; }
    gone=$(missing)
    [ -z "$gone" ] && exit 0
fi
echo "require-browser.sh: $gone is missing: the web interface's browser tests need the Debian packages $packages (apt-get install $packages, as root)" >&2
exit 1
