"""Every example of examples/python runs, against the real services where it needs them."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from conftest import ROOT

EXAMPLES = ROOT / "examples" / "python"


@pytest.mark.parametrize(
    "script, service", [("rose_fit.py", "gateway"), ("live_steering.py", "sim"), ("custom_network.py", None)]
)
def test_the_example_runs(services, tmp_path, script, service):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    if service:
        s = services[service]
        env.update(S2_URL=s.url, S2_TOKEN="ada-token", S2_ZENOH=s.endpoint, S2_PREFIX=s.prefix)
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / script), "--out", str(tmp_path)],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, f"{script}:\n{out.stdout}\n{out.stderr}"
    assert "wrote" in out.stdout
    figures = list(tmp_path.glob("*.png"))
    assert figures and all(f.stat().st_size > 10_000 for f in figures), figures
