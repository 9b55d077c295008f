#!/usr/bin/env bash
# The web interface's modules under ESLint's recommended rules, for a browser
# (services/core/src/http/web/eslint.config.mjs). Node.js and npm: installed (Debian packages, as
# root) when missing, or the run fails naming them. ESLint: from the npm registry, once, into
# target/eslint, where the script and its configuration are linted.
set -euo pipefail
cd "$(dirname "$0")/.."
. tests/require-packages.sh
missing() {
    for tool in node npm; do
        command -v "$tool" >/dev/null || { echo "$tool"; return 0; }
    done
}
require_packages js-lint.sh "nodejs npm" "the web interface's lint"
web=services/core/src/http/web
lint=target/eslint
if ! [ -x "$lint/node_modules/.bin/eslint" ]; then
    mkdir -p "$lint"
    echo '{"private": true}' > "$lint/package.json"
    npm install --prefix "$lint" --no-audit --no-fund --silent eslint@10 @eslint/js@10 globals@16
fi
# ESLint resolves the configuration's imports beside it: the modules are linted from there.
rm -rf "$lint/web" && mkdir -p "$lint/web"
cp "$web"/*.js "$lint/web/" && cp "$web/eslint.config.mjs" "$lint/"
cd "$lint"
if ! node_modules/.bin/eslint --max-warnings 0 web; then
    echo "js-lint.sh: the modules of $web have the problems above (line numbers are the sources')" >&2
    exit 1
fi
