#!/usr/bin/env bash
# The web interface's script under ESLint's recommended rules, for a browser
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
# ESLint resolves the configuration's imports beside it: both files are linted from there.
cp "$web/app.js" "$web/eslint.config.mjs" "$lint/"
cd "$lint"
if ! node_modules/.bin/eslint --max-warnings 0 app.js; then
    echo "js-lint.sh: $web/app.js has the problems above (line numbers are the source's)" >&2
    exit 1
fi
