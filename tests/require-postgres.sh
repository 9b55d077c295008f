#!/usr/bin/env bash
# The store tests' PostgreSQL server (started by the tests in a temporary directory on loopback):
# install it (Debian package, as root) when it is missing, or fail at once naming the package.
set -euo pipefail
. "$(dirname "$0")/require-packages.sh"
missing() {
    for tool in initdb postgres; do
        compgen -G "/usr/lib/postgresql/*/bin/$tool" >/dev/null || command -v "$tool" >/dev/null ||
            { echo "PostgreSQL's $tool"; return 0; }
    done
}
require_packages require-postgres.sh "postgresql" "the PostgreSQL job store's tests"
