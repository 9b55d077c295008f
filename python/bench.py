"""Benchmarks of the Python package, each as a ratio against its Rust baseline in the same run:

1. ``s2gate.run`` of the N = 512 sequence generator against ``s2 run`` of the same job (the
   binding's overhead: parsing, validation, the run, and the result made into numpy arrays,
   against the CLI's parsing, validation, run and summary);
2. the fit of rose:5 at N = 32, in Python and by ``s2 seqgen fit``;
3. spikes per second of a completed job's stored batches replayed to a Python client, over HTTP
   (NDJSON) and over zenoh (the JSON ``batches`` query), against the Rust client (``s2 spikes``
   to /dev/null, over HTTP and zenoh/postcard; its process start included);
4. ``s2gate.pynn``'s ``get_data`` of 8,000 Poisson sources over 5 s (about 800,000 spikes) against
   the run that made them;
5. ``s2gate.pynn``: 1000 runs of 10 ms of a network of 1,000 cells against one run of 10 s
   (each run goes on from the last: it should cost its own steps only).

    python python/bench.py [--bin-dir target/release] [--repeats 5]

Needs the workspace's release binaries (``cargo build --release``) and the package installed.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

import s2gate
from s2gate import seqgen

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "python" / "tests"))


def timed(call, repeats):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        value = call()
        times.append(time.perf_counter() - start)
    return statistics.median(times), value


def main() -> None:
    parser = argparse.ArgumentParser(description="s2gate Python benchmarks")
    parser.add_argument("--bin-dir", default=str(ROOT / "target" / "release"))
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--steps", type=int, default=200_000, help="steps of the N=512 run")
    args = parser.parse_args()
    os.environ["S2_BIN_DIR"] = args.bin_dir
    s2 = pathlib.Path(args.bin_dir) / "s2"
    if not s2.is_file():
        raise SystemExit(f"{s2} is missing: cargo build --release")
    work = pathlib.Path(tempfile.mkdtemp(prefix="s2gate-bench-"))

    print(f"1. the N=512 sequence generator, {args.steps} steps (median of {args.repeats})")
    design = seqgen.design(nodes=512, steps=args.steps)
    job_file = work / "seqgen512.json"
    job_file.write_text(json.dumps(design.job))

    def cli():
        command = [str(s2), "run", str(job_file), "--summary-json"]
        return json.loads(subprocess.run(command, capture_output=True, text=True, check=True).stdout)

    def py():
        return s2gate.run(design.job)

    # Alternate, so that both see the same machine.
    cli_times, py_times = [], []
    for _ in range(args.repeats):
        cli_times.append(timed(cli, 1)[0])
        py_times.append(timed(py, 1)[0])
    cli_s, py_s = statistics.median(cli_times), statistics.median(py_times)
    summary, result = cli(), py()
    print(
        f"   s2 run:      {cli_s * 1e3:8.1f} ms  (engine {summary['engine_wall_s'] * 1e3:.1f} ms, "
        f"{summary['us_per_step']:.2f} µs/step)"
    )
    print(
        f"   s2gate.run:  {py_s * 1e3:8.1f} ms  (engine {result.summary['engine_wall_s'] * 1e3:.1f} ms, "
        f"{len(result.all_spikes)} spikes as arrays)"
    )
    print(f"   ratio s2gate.run / s2 run: {py_s / cli_s:.3f}  (binding overhead {100 * (py_s / cli_s - 1):+.1f} %)")

    print("2. fit of rose:5 at N=32")
    fit_py = statistics.median(seqgen.fit("rose:5", nodes=32, steps=3400).fit_ms for _ in range(args.repeats))
    out = subprocess.run(
        [str(s2), "seqgen", "fit", "--shape", "rose:5", "--nodes", "32", "--steps", "3400"],
        capture_output=True,
        text=True,
        check=True,
    )
    cli_ms = float(out.stderr.split(" ms)")[0].rsplit(", ", 1)[1])
    fit = seqgen.fit("rose:5", nodes=32, steps=3400)
    print(f"   s2gate: {fit_py:.0f} ms, s2 seqgen fit: {cli_ms:.0f} ms, MSE {fit.mse:.5f}")

    print("3. spikes per second replayed from the simulation service")
    import conftest

    service = conftest.start_service("s2-sim", work / "sim", tokens=False)
    token = (service.data / "local-token").read_text().strip()
    try:
        lab = s2gate.Lab(service.url, token, zenoh=[service.endpoint], prefix=service.prefix)
        big = seqgen.design(nodes=512, steps=args.steps)
        job = lab.submit(big.job, target="sim").wait(timeout=600)
        spikes = len(job.result().all_spikes)
        env = {**os.environ, "S2_TOKEN": token}
        # The Rust client's lines go nowhere: its figure is the stream, not a terminal.
        quiet = dict(env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
        rust_http = timed(
            lambda: subprocess.run([str(s2), "spikes", job.id, "--url", service.url], **quiet), args.repeats
        )[0]
        rust_zenoh = timed(
            lambda: subprocess.run(
                [
                    str(s2),
                    "spikes",
                    job.id,
                    "--via",
                    "zenoh",
                    "--zenoh",
                    service.endpoint,
                    "--zenoh-prefix",
                    service.prefix,
                ],
                **quiet,
            ),
            args.repeats,
        )[0]
        py_http = timed(lambda: sum(len(b.spikes) for b in job.spikes()), args.repeats)[0]
        py_zenoh = timed(lambda: sum(len(b.spikes) for b in job.spikes(via="zenoh")), args.repeats)[0]
        for name, rust, python in [("HTTP ", rust_http, py_http), ("zenoh", rust_zenoh, py_zenoh)]:
            print(
                f"   {name}: Rust client {spikes / rust / 1e6:6.2f} M spikes/s, "
                f"Python {spikes / python / 1e6:6.2f} M spikes/s "
                f"(Python / Rust {rust / python:.2f}; {spikes} spikes in {job.status()['batches']} batches)"
            )
    finally:
        service.stop()

    print("4. s2gate.pynn: get_data of 8,000 Poisson sources over 5 s")
    import s2gate.pynn as sim

    sim.setup(timestep=1.0, seed=2)
    sources = sim.Population(8000, sim.SpikeSourcePoisson(rate=20.0), label="sources")
    sources.record("spikes")
    run_s = timed(lambda: sim.run(5000.0), 1)[0]
    get_s, block = timed(lambda: sources.get_data(), args.repeats)
    spikes = sum(len(t) for t in block.segments[0].spiketrains)
    print(
        f"   run {run_s * 1e3:.0f} ms, get_data {get_s * 1e3:.1f} ms for {spikes} spikes "
        f"(get_data / run {get_s / run_s:.2f})"
    )

    print("5. s2gate.pynn: 1000 runs of 10 ms against one run of 10 s")

    def network():
        sim.setup(timestep=0.1, seed=3)
        drive = sim.Population(200, sim.SpikeSourcePoisson(rate=20.0))
        cells = sim.Population(1000, sim.IF_cond_exp(tau_refrac=2.0))
        connector = sim.FixedProbabilityConnector(0.05, rng=sim.NumpyRNG(seed=4))
        sim.Projection(drive, cells, connector, sim.StaticSynapse(weight=0.02, delay=0.2))
        cells.record("spikes")
        return cells

    network()
    once_s = timed(lambda: sim.run(10_000.0), 1)[0]
    network()
    chunked_s = timed(lambda: [sim.run(10.0) for _ in range(1000)], 1)[0]
    print(f"   one run {once_s:.2f} s, 1000 runs {chunked_s:.2f} s (1000 runs / one {chunked_s / once_s:.2f})")


if __name__ == "__main__":
    main()
