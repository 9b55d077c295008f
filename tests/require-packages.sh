# Sourced by the require-*.sh scripts, which define `missing` (prints the first missing tool, or
# nothing) and call `require_packages NAME "PACKAGES" "WHAT NEEDS THEM"`: when something is
# missing, install the Debian packages as root via apt-get, or fail at once naming them.
require_packages() {
    local name=$1 packages=$2 purpose=$3 gone
    gone=$(missing)
    [ -z "$gone" ] && return 0
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        echo "$name: $gone is missing; installing $packages" >&2
        export DEBIAN_FRONTEND=noninteractive
        # shellcheck disable=SC2086 # the package list is words
        apt-get install -y --no-install-recommends $packages >/dev/null ||
            { apt-get update >/dev/null && apt-get install -y --no-install-recommends $packages >/dev/null; }
        gone=$(missing)
        [ -z "$gone" ] && return 0
    fi
    echo "$name: $gone is missing: $purpose need the Debian packages $packages (apt-get install $packages, as root)" >&2
    return 1
}
