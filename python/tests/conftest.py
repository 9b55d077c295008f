"""Fixtures: the workspace's real binaries, and services started on free loopback ports.

``S2_BIN_DIR`` names the folder of the binaries (``python/test.sh`` sets it to
``target/test-release``); a missing binary fails the tests that need it, naming it.
"""

from __future__ import annotations

import hashlib
import itertools
import os
import pathlib
import socket
import subprocess
import time
import urllib.request
from dataclasses import dataclass
from typing import Dict, List, Optional

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
BIN_DIR = pathlib.Path(os.environ.get("S2_BIN_DIR", ROOT / "target" / "test-release"))

#: Users of the test lab's tokens file: (name, role); each token is "NAME-token".
USERS = [("ada", "user"), ("bob", "user"), ("root", "admin")]


def binary(name: str) -> pathlib.Path:
    path = BIN_DIR / name
    if not path.is_file():
        pytest.fail(
            f"{path} is missing: build the workspace first (cargo build --workspace --profile test-release --bins)"
        )
    return path


_PORTS = itertools.count()


def free_port() -> int:
    """A loopback TCP port free a moment ago, for services that cannot bind port 0: taken below
    the kernel's ephemeral range, where no connection's own port lands, and never twice in one
    run (as tests/common/mod.rs's ``free_port``, in another part of that range)."""
    try:
        with open("/proc/sys/net/ipv4/ip_local_port_range") as ports:
            ephemeral = int(ports.read().split()[0])
    except (OSError, ValueError, IndexError):
        ephemeral = 32768
    span = 4000
    # Below the Rust tests' 8000 ports.
    first = max(1024, ephemeral - 8000 - span)
    for k in _PORTS:
        if k >= span:
            raise RuntimeError("every port of the tests' range was handed out")
        port = first + (os.getpid() + k) % span
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port


def tokens_file(path: pathlib.Path) -> None:
    """ada and bob are users of group ``lab`` (jobs of at most 100000 steps; bob may queue two
    jobs), root an admin."""
    text = "[group.lab]\nmax_steps_per_job = 100000\n\n[user.bob]\nmax_queued_per_user = 2\n\n"
    for user, role in USERS:
        digest = hashlib.sha256(f"{user}-token".encode()).hexdigest()
        text += f'[[token]]\nuser = "{user}"\ngroup = "lab"\nrole = "{role}"\nsha256 = "{digest}"\n\n'
    path.write_text(text)


@dataclass
class Service:
    """A running service: its HTTP ``url``, zenoh ``endpoint`` and ``prefix``, data folder."""

    process: subprocess.Popen
    url: str
    endpoint: str
    prefix: str
    data: pathlib.Path

    def lab(self, user: str = "ada", **kwargs):
        import s2gate

        return s2gate.Lab(self.url, f"{user}-token", zenoh=[self.endpoint], prefix=self.prefix, **kwargs)

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()


def start_service(name: str, data: pathlib.Path, extra: Optional[List[str]] = None, tokens: bool = True) -> Service:
    """Start ``s2-sim`` or ``s2-gateway`` on free loopback ports; returns once it serves HTTP."""
    data.mkdir(parents=True, exist_ok=True)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    args = [str(binary(name)), "--listen", "127.0.0.1:0", "--data", str(data), "--zenoh-listen", endpoint]
    if tokens:
        tokens_file(data / "tokens.toml")
        args += ["--tokens", str(data / "tokens.toml")]
    process = subprocess.Popen(
        args + (extra or []), stdout=subprocess.PIPE, env={**os.environ, "RUST_LOG": "warn"}, text=True
    )
    line = process.stdout.readline()
    if "listening on " not in line:
        process.kill()
        pytest.fail(f"{name} did not start: {line!r}")
    url = line.strip().rsplit("listening on ", 1)[1]
    deadline = time.monotonic() + 20
    while True:
        try:
            urllib.request.urlopen(f"{url}/healthz", timeout=2).read()
            break
        except OSError:
            if time.monotonic() > deadline:
                process.kill()
                pytest.fail(f"{name} at {url} never answered /healthz")
            time.sleep(0.05)
    prefix = "s2/gateway" if name == "s2-gateway" else "s2/sim"
    return Service(process, url, endpoint, prefix, data)


@pytest.fixture(scope="session")
def services(tmp_path_factory) -> Dict[str, Service]:
    """A gateway (with its emulated board) and a simulation service, with the test tokens."""
    base = tmp_path_factory.mktemp("lab")
    running: Dict[str, Service] = {}
    try:
        running["gateway"] = start_service("s2-gateway", base / "gateway")
        running["sim"] = start_service("s2-sim", base / "sim")
        yield running
    finally:
        for service in running.values():
            service.stop()


@pytest.fixture(scope="session")
def s2():
    """Run the ``s2`` command line; returns the completed process (check=True)."""

    def run(*args: str, cwd=None, input: Optional[str] = None) -> subprocess.CompletedProcess:
        out = subprocess.run(
            [str(binary("s2")), *args], cwd=cwd, input=input, capture_output=True, text=True, timeout=300
        )
        if out.returncode not in (0,):
            raise AssertionError(f"s2 {' '.join(args)} exited {out.returncode}:\n{out.stderr}")
        return out

    return run
