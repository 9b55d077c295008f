"""Three PyNN networks on s2gate.pynn and on NEST (``pyNN.nest``) in the same run: build, run and
data times, how far the firing rates agree, and the share of cells whose spike trains are the
same spike for spike.

    python python/pynn_nest_benchmark.py [--scale S] [--json FILE]

The networks are one script, run by each backend in a process of its own: a Poisson-driven
all-to-all layer of ``IF_curr_exp`` cells (random weights), a synfire chain of ``IF_cond_exp`` groups and a
balanced network of 4,000 ``IF_cond_exp`` cells (3,200 excitatory, 800 inhibitory, 2 %
connectivity, each cell driven by a Poisson source of its own). NEST 3.10 and PyNN 0.13 come
from the package index into ``target/nest-venv`` on the first run; s2gate.pynn is the one of the
Python running this script. Poisson sources differ in their draws between the two (each
simulator its own generator), so their rates agree within the noise of the counts, which the
table gives beside each difference (as if the cells fired independently: it is larger where they
share their input).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
NEST_VENV = ROOT / "target" / "nest-venv"
NEST_PACKAGES = ["nest-simulator==3.10.0", "PyNN==0.13.0", "numpy"]
#: Every network's timestep, ms.
DT = 0.1


def nest_python() -> Path:
    """The Python of ``target/nest-venv``, made with NEST and PyNN from the package index if missing."""
    python = NEST_VENV / "bin" / "python"
    if not python.exists():
        print(f"installing {', '.join(NEST_PACKAGES)} into {NEST_VENV} ...", file=sys.stderr, flush=True)
        venv.create(NEST_VENV, with_pip=True)
        subprocess.run([str(python), "-m", "pip", "install", "--quiet", *NEST_PACKAGES], check=True)
    return python


def networks(sim, scale: float):
    """Each network built on ``sim``: (name, duration in ms, {group: population})."""
    dt = DT

    def poisson_layer():
        sources = sim.Population(int(1000 * scale), sim.SpikeSourcePoisson(rate=10.0), label="poisson")
        layer = sim.Population(int(200 * scale), sim.IF_curr_exp(tau_syn_E=2.0, tau_refrac=2.0), label="layer")
        # Each synapse its own weight (the same on both: PyNN draws them from one seed), so that
        # the cells' inputs differ and their spikes are not one train copied.
        weight = sim.RandomDistribution("uniform", (0.0, 0.14 / scale), rng=sim.NumpyRNG(seed=7))
        sim.Projection(sources, layer, sim.AllToAllConnector(), sim.StaticSynapse(weight=weight, delay=dt))
        return {"layer": layer}

    def synfire():
        cell = sim.IF_cond_exp(tau_m=10.0, tau_syn_E=1.0, tau_refrac=2.0, v_thresh=-55.0)
        groups = [sim.Population(100, cell, label=f"group{k}") for k in range(10)]
        start = sim.Population(100, sim.SpikeSourceArray(spike_times=[5.0]), label="start")
        link = sim.StaticSynapse(weight=0.004, delay=0.5)
        sim.Projection(start, groups[0], sim.AllToAllConnector(), link)
        for pre, post in zip(groups, groups[1:]):
            sim.Projection(pre, post, sim.AllToAllConnector(), link)
        return {f"group{k}": g for k, g in enumerate(groups)}

    def balanced():
        n_exc, n_inh = int(3200 * scale), int(800 * scale)
        cell = sim.IF_cond_exp(
            tau_m=20.0,
            v_rest=-60.0,
            v_thresh=-50.0,
            v_reset=-60.0,
            tau_refrac=5.0,
            e_rev_E=0.0,
            e_rev_I=-80.0,
            tau_syn_E=5.0,
            tau_syn_I=10.0,
            cm=0.2,
        )
        exc = sim.Population(n_exc, cell, label="exc")
        inh = sim.Population(n_inh, cell, label="inh")
        rng = sim.NumpyRNG(seed=20261225)
        connector = sim.FixedProbabilityConnector(0.02, rng=rng)
        for pre, weight, receptor in ((exc, 0.004, "excitatory"), (inh, 0.051, "inhibitory")):
            for post in (exc, inh):
                synapse = sim.StaticSynapse(weight=weight, delay=0.2)
                sim.Projection(pre, post, connector, synapse, receptor_type=receptor)
        for post in (exc, inh):
            drive = sim.Population(post.size, sim.SpikeSourcePoisson(rate=800.0), label=f"drive_{post.label}")
            sim.Projection(drive, post, sim.OneToOneConnector(), sim.StaticSynapse(weight=0.01, delay=dt))
        return {"exc": exc, "inh": inh}

    return [("poisson_layer", 2000.0, poisson_layer), ("synfire", 60.0, synfire), ("balanced", 1000.0, balanced)]


def run_backend(backend: str, scale: float) -> dict:
    """Every network on ``backend``: its times and each group's spike counts."""
    if backend == "nest":
        import pyNN.nest as sim
    else:
        import s2gate.pynn as sim
    out = {}
    for name, duration, build in networks(sim, scale):
        sim.setup(timestep=DT, min_delay=DT, max_delay=1.0, spike_precision="on_grid")
        began = time.perf_counter()
        groups = build()
        for population in groups.values():
            population.record("spikes")
        built = time.perf_counter()
        sim.run(duration)
        ran = time.perf_counter()
        counts, first, trains_of = {}, {}, {}
        for label, population in groups.items():
            trains = population.get_data().segments[0].spiketrains
            counts[label] = [len(t) for t in trains]
            first[label] = min((float(t[0]) for t in trains if len(t)), default=None)
            # In steps, to compare exactly: both simulators stamp spikes on the grid.
            trains_of[label] = [[int(round(float(x) / DT)) for x in t.magnitude] for t in trains]
        got = time.perf_counter()
        sim.end()
        out[name] = {
            "duration_ms": duration,
            "build_s": built - began,
            "run_s": ran - built,
            "data_s": got - ran,
            "counts": counts,
            "first_spike_ms": first,
            "trains": trains_of,
        }
    return out


def compare(results: dict) -> list:
    """One row per (network, group): the mean rates, their difference and its noise."""
    rows = []
    for name, ours in results["s2gate"].items():
        theirs = results["nest"][name]
        seconds = ours["duration_ms"] / 1000.0
        for group, counts in ours["counts"].items():
            a, b = sum(counts), sum(theirs["counts"][group])
            cells = len(counts)
            # The counts' Poisson noise, as a fraction of the mean: sqrt(a + b) / ((a + b) / 2).
            noise = 2.0 / (a + b) ** 0.5 if a + b else float("nan")
            same = sum(x == y for x, y in zip(ours["trains"][group], theirs["trains"][group]))
            rows.append(
                {
                    "network": name,
                    "group": group,
                    "same_trains": same / cells,
                    "s2gate_hz": a / cells / seconds,
                    "nest_hz": b / cells / seconds,
                    "difference": (a - b) / b if b else float("nan"),
                    "noise": noise,
                    "first_spike_ms": (ours["first_spike_ms"][group], theirs["first_spike_ms"][group]),
                }
            )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scale", type=float, default=1.0, help="network size factor (1: the sizes above)")
    parser.add_argument("--json", type=Path, help="also write the figures here")
    parser.add_argument("--backend", choices=["s2gate", "nest"], help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.backend:
        print(json.dumps(run_backend(args.backend, args.scale)))
        return
    results = {}
    for backend, python in (("s2gate", Path(sys.executable)), ("nest", nest_python())):
        print(f"running on {backend} ...", file=sys.stderr, flush=True)
        command = [str(python), __file__, "--backend", backend, "--scale", str(args.scale)]
        done = subprocess.run(command, check=True, capture_output=True, text=True)
        results[backend] = json.loads(done.stdout.strip().splitlines()[-1])
    print(f"{'network':<14} {'backend':<7} {'build s':>8} {'run s':>7} {'data s':>7} {'total s':>8}")
    for name in results["s2gate"]:
        for backend in ("s2gate", "nest"):
            r = results[backend][name]
            total = r["build_s"] + r["run_s"] + r["data_s"]
            print(f"{name:<14} {backend:<7} {r['build_s']:8.2f} {r['run_s']:7.2f} {r['data_s']:7.2f} {total:8.2f}")
    print()
    print(
        f"{'network':<14} {'group':<8} {'s2gate Hz':>10} {'NEST Hz':>9} {'diff':>8} {'noise':>7} "
        f"{'same trains':>11}  first spike ms"
    )
    rows = compare(results)
    for row in rows:
        ours, theirs = row["first_spike_ms"]
        first = " / ".join("-" if t is None else f"{t:.1f}" for t in (ours, theirs))
        print(
            f"{row['network']:<14} {row['group']:<8} {row['s2gate_hz']:10.3f} {row['nest_hz']:9.3f} "
            f"{row['difference']:+8.2%} {row['noise']:7.2%} {row['same_trains']:11.0%}  {first}"
        )
    if args.json:
        args.json.write_text(json.dumps({"results": results, "rates": rows}, indent=1))


if __name__ == "__main__":
    main()
