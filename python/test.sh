#!/usr/bin/env bash
# The Python package's tests: build s2gate into a virtual environment (numpy, zenoh, matplotlib,
# tqdm, pytest from PyPI), then run pytest against the workspace's binaries
# (target/test-release, built by the README's test command before this runs).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
source "$root/tests/venv.sh"
venv=$root/target/python-venv
make_venv python/test.sh "$venv"
export PATH=$venv/bin:$PATH
# maturin from PyPI builds the native module (release profile, the workspace's target folder).
pip install --quiet --disable-pip-version-check "maturin>=1.9.4,<2"
pip install --quiet --disable-pip-version-check --no-build-isolation "$root/python[test]"
# ruff (in the test extra) lints and checks the format of every Python file of the repository.
python_files=(python/src python/tests python/bench.py python/pynn_scenarios.py python/pynn_nest_benchmark.py tests/conformance examples docs/board_phases.py)
ruff check --config python/pyproject.toml "${python_files[@]}"
ruff format --check --config python/pyproject.toml "${python_files[@]}"
export S2_BIN_DIR=${S2_BIN_DIR:-$root/target/test-release}
export MPLBACKEND=Agg
cd "$root/python"
exec python -m pytest -q "$@"
