"""The native module against the command line, bit for bit, and the local API's corners."""

from __future__ import annotations

import json
import random
import time

import numpy as np
import pytest
import s2gate
from conftest import ROOT
from s2gate import seqgen, spec

#: Each model's synapse channels (proto/src/job.rs, `Model::receptors`).
RECEPTORS = {"lif": ["exc", "inh"], "lif_gain": ["exc", "gain"], "lif_gated": ["exc", "inh", "gain"]}


def random_job(seed: int) -> dict:
    """A random valid job: LIF, gain and gated populations, random connectors and weights, every
    kind of stimulus, some voltages recorded."""
    rng = random.Random(seed)
    populations = [{"name": "src", "size": rng.randint(1, 6), "model": "spike_source", "record": {"spikes": True}}]
    for k in range(rng.randint(1, 4)):
        model = rng.choice(["lif", "lif_gain", "lif_gated"])
        size = rng.randint(1, 12)
        params = {
            "theta": rng.choice([0.5, 1.0, 2.5, [rng.uniform(0.3, 3) for _ in range(size)]]),
            "beta": rng.choice([0.0, 0.5, 0.9, 0.99]),
            "alpha_exc": rng.choice([0.0, 0.5, 0.9]),
            "alpha_inh": rng.choice([0.0, 0.7]),
            "refractory": rng.randint(0, 4),
            "bias": rng.choice([0.0, 0.05, -0.02]),
        }
        if model != "lif":
            params["alpha_gain"] = rng.choice([0.9, 0.99])
        voltages = rng.choice(["none", "all", {"neurons": [0]}])
        populations.append(
            {
                "name": f"p{k}",
                "size": size,
                "model": model,
                "params": params,
                "record": {"spikes": True, "voltages": voltages},
            }
        )
    projections = []
    for _ in range(rng.randint(1, 8)):
        pre = rng.choice(populations)
        post = rng.choice(populations[1:])
        receptor = rng.choice(RECEPTORS[post["model"]])
        weight, delay = rng.randint(-128, 127), rng.randint(0, 7)
        same = pre["size"] == post["size"]
        kind = rng.choice(["all_to_all", "list"] + (["one_to_one", "ring_shift"] if same else []))
        if kind == "one_to_one":
            connector = {"one_to_one": {"weight": weight, "delay": delay}}
        elif kind == "all_to_all":
            connector = {"all_to_all": {"weight": weight, "delay": delay, "allow_self": rng.random() < 0.5}}
        elif kind == "ring_shift":
            connector = {"ring_shift": {"offset": rng.randint(-3, 3), "weight": weight, "delay": delay}}
        else:
            connector = {
                "list": [
                    {
                        "pre": rng.randrange(pre["size"]),
                        "post": rng.randrange(post["size"]),
                        "weight": rng.randint(-128, 127),
                        "delay": rng.randint(0, 7),
                    }
                    for _ in range(rng.randint(1, 10))
                ]
            }
        projections.append({"pre": pre["name"], "post": post["name"], "receptor": receptor, "connector": connector})
    steps = rng.randint(50, 400)
    size = populations[0]["size"]
    generators = [
        {"periodic": {"isi": rng.randint(2, 20), "phase": rng.randint(0, 5), "start": 0, "stop": None}},
        {"poisson": {"p": rng.uniform(0.01, 0.3), "seed": rng.randint(0, 2**32), "start": 0, "stop": steps // 2}},
        {"times": [{"neuron": rng.randrange(size), "steps": sorted(rng.sample(range(steps), 5))}]},
        {"schedule": [{"from": 10, "to": steps // 3, "isi": rng.randint(2, 9), "phase": 0}]},
    ]
    stimulus = [{"population": "src", "generators": rng.sample(generators, rng.randint(1, 4))}]
    return {
        "format": 1,
        "name": f"random-{seed}",
        "network": {"populations": populations, "projections": projections},
        "stimulus": stimulus,
        "run": {"steps": steps, "batch_steps": rng.choice([1, 7, 50, 100])},
    }


def cli_result(s2, tmp_path, job, *extra) -> s2gate.Result:
    (tmp_path / "job.json").write_text(json.dumps(job))
    s2("run", str(tmp_path / "job.json"), "--out", str(tmp_path / "r.json"), *extra)
    return s2gate.Result.load(str(tmp_path / "r.json"))


def assert_identical(a: s2gate.Result, b: s2gate.Result) -> None:
    assert a.populations == b.populations and a.sizes == b.sizes
    assert a.batches == b.batches
    assert np.array_equal(a.all_spikes, b.all_spikes)
    assert a.voltages.keys() == b.voltages.keys()
    for population, traces in a.voltages.items():
        for neuron in traces:
            assert np.array_equal(a.voltage_bits(population, neuron), b.voltage_bits(population, neuron)), (
                population,
                neuron,
            )
    assert a.summary["spike_counts"] == b.summary["spike_counts"]


@pytest.mark.parametrize("seed", range(24))
def test_a_run_in_python_is_the_command_lines_bit_for_bit(s2, tmp_path, seed):
    job = random_job(seed)
    s2gate.validate(job)
    local = s2gate.run(job)
    assert_identical(local, cli_result(s2, tmp_path, job))
    # The reference engine, the oracle, agrees too.
    assert_identical(s2gate.run(job, engine="reference"), local)


def test_the_sequence_generator_mirrors_s2_seqgen(s2, tmp_path):
    args = dict(
        nodes=16, steps=3000, speed_isi=12, radius_isi=[8 + k % 5 for k in range(16)], switches=[(1500, "descending")]
    )
    design = seqgen.design(**args)
    radius = ",".join(str(r) for r in args["radius_isi"])
    cli = s2(
        "seqgen",
        "design",
        "--nodes",
        "16",
        "--steps",
        "3000",
        "--speed-isi",
        "12",
        "--radius-isi",
        radius,
        "--switch",
        "1500:descending",
        "--spec",
        str(tmp_path / "spec.json"),
    )
    assert design.job == json.loads(cli.stdout)
    assert design.spec == json.loads((tmp_path / "spec.json").read_text())
    assert design.tuning["t_ref"] == 9

    result = s2gate.run(design.job)
    assert_identical(result, cli_result(s2, tmp_path, design.job))
    result.save(str(tmp_path / "mine.json"))
    decoded = s2("seqgen", "decode", str(tmp_path / "mine.json"), "--json", str(tmp_path / "t.json"))
    assert "rotation" in decoded.stdout
    trajectory = result.decode()
    assert trajectory.data == json.loads((tmp_path / "t.json").read_text())
    assert trajectory.rotation == "mixed" or len(trajectory) > 10

    fit = seqgen.fit("rose:5", nodes=32, steps=3400)
    cli = s2("seqgen", "fit", "--shape", "rose:5", "--nodes", "32", "--steps", "3400")
    assert f"readout ISI per node: {fit.isis}".replace("'", "") in cli.stderr.replace("'", "")
    assert fit.design.job == json.loads(cli.stdout)
    assert fit.mse < 0.01

    tuning = seqgen.tune(nodes=16, t_isi=10)
    cli = s2("seqgen", "tune", "--nodes", "16", "--t-isi", "10", "--json")
    assert tuning.curve == json.loads(cli.stdout)
    assert tuning.clean.any() and np.nanmax(tuning.dwell) > np.nanmin(tuning.dwell)


def test_a_wanted_dwell_is_met_as_the_command_line_meets_it(s2):
    design = seqgen.design(nodes=16, steps=5000, dwell=30)
    cli = s2("seqgen", "design", "--nodes", "16", "--steps", "5000", "--dwell", "30")
    assert design.job == json.loads(cli.stdout)
    assert isinstance(design.speed_isi, float)


def test_builders_make_the_examples_job():
    net = s2gate.Network()
    src = net.add(s2gate.Population.spike_source("input", 1))
    relay = net.add(s2gate.Population.lif("relay", 1, theta=1.0, beta=0.0, alpha_exc=0.0))
    net.connect(src, relay, s2gate.one_to_one(weight=2))
    job = s2gate.JobSpec(net, steps=400, batch_steps=20, name="relay")
    example = json.loads((ROOT / "examples" / "relay.json").read_text())
    assert_identical(s2gate.run(job), s2gate.run(example))
    # A file's path and JSON text are jobs too.
    assert_identical(s2gate.run(str(ROOT / "examples" / "relay.json")), s2gate.run(job.to_json()))
    # With an input, the relay fires one step after each.
    job.stimulus = [s2gate.times("input", {0: [10, 20]})]
    assert s2gate.run(job).spikes["relay"].times.tolist() == [11, 21]


def test_bad_jobs_and_parameters_raise_naming_the_field():
    job = json.loads((ROOT / "examples" / "wta5.json").read_text())
    job["network"]["populations"][0]["size"] = 0
    job["network"]["projections"][0]["connector"] = {"all_to_all": {"weight": 300}}
    with pytest.raises(s2gate.InvalidJob) as raised:
        s2gate.validate(job)
    fields = [field for field, _ in raised.value.problems]
    assert fields[0] == "network.populations[0].size"
    assert "network.projections[0].connector.all_to_all.weight" in fields
    assert raised.value.code == "invalid_job"
    job = json.loads((ROOT / "examples" / "wta5.json").read_text())
    job["run"]["steps"] = "many"
    with pytest.raises(s2gate.InvalidJob) as raised:
        s2gate.run(job)
    assert raised.value.field == "run.steps"
    with pytest.raises(s2gate.SeqGenError) as raised:
        seqgen.design(nodes=16, t_isi=1)
    assert raised.value.field == "t_isi"
    with pytest.raises(s2gate.SeqGenError) as raised:
        seqgen.design(nodes=16, speed_isi=12, dwell=30)
    assert raised.value.field == "dwell"
    # The CLI's short directions too.
    assert seqgen.design(nodes=8, direction="desc").job == seqgen.design(nodes=8, direction="descending").job
    with pytest.raises(s2gate.SeqGenError) as raised:
        seqgen.design(nodes=16, direction="sideways")
    assert raised.value.field == "direction"
    with pytest.raises(ValueError):
        s2gate.run(job, engine="quantum")


def test_progress_is_reported_and_results_round_trip(tmp_path):
    # Long enough (0.4 s here) to outlast the 100 ms between reports on a machine several times
    # faster.
    design = seqgen.design(nodes=512, steps=1_000_000)
    seen = []
    result = s2gate.run(design.job, progress=lambda done, total: seen.append((done, total)))
    assert seen[-1] == (1_000_000, 1_000_000)
    assert any(done < total for done, total in seen), "reported on the way, not only at the end"
    again = s2gate.Result.from_json(result.to_json())
    assert_identical(again, result)
    with pytest.raises(ValueError, match="not a run result"):
        s2gate.Result.from_json('{"format": 1}')


def test_a_raising_progress_callback_stops_the_run():
    design = seqgen.design(nodes=512, steps=2_000_000)
    calls = []

    def stop(done, total):
        calls.append(done)
        raise KeyboardInterrupt

    started = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        s2gate.run(design.job, progress=stop)
    # It stopped at the first report, long before the 2 million steps' several seconds.
    assert len(calls) == 1 and calls[0] < 2_000_000 and time.monotonic() - started < 2.0


def test_the_plots_draw(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    design = seqgen.design(nodes=16, steps=4000, record_voltages=True)
    result = s2gate.run(design.job)
    for name, draw in [
        ("raster", result.plot_raster),
        ("polar", result.plot_polar),
        ("voltages", result.plot_voltages),
    ]:
        ax = draw()
        ax.figure.savefig(tmp_path / f"{name}.png")
        plt.close(ax.figure)
        assert (tmp_path / f"{name}.png").stat().st_size > 5000, name
    ax = seqgen.plot_tuning(seqgen.tune(nodes=8))
    assert len(ax.lines) == 2
    ax.figure.savefig(tmp_path / "tuning.png")
    assert (tmp_path / "tuning.png").stat().st_size > 5000
    ax = seqgen.fit("rose:5", nodes=32, steps=3400).plot()
    assert len(ax.lines) >= 2


def test_the_builders_make_every_new_model_and_generator_as_its_example_job():
    """Population.alif / izhikevich / lif_prob / lif_cond / qubo_neuron, poisson_refractory and int21 weights write the
    jobs of examples/models, which run to the same bits."""
    examples = ROOT / "examples" / "models"
    net = s2gate.Network()
    kick = net.add(s2gate.Population.spike_source("kick", 1, record_spikes=True))
    cortex = net.add(
        s2gate.Population.izhikevich(
            "cortex", 2, a=0.02, b=0.2, c=[-65.0, -50.0], d=[8.0, 2.0], bias=10.0, v_init=-65.0
        )
    )
    cortex.record_voltages = "all"
    net.connect(kick, cortex, s2gate.all_to_all(weight=20, allow_self=True))
    built = s2gate.JobSpec(net, steps=200, stimulus=[s2gate.times("kick", {0: [100]})])
    assert_identical(s2gate.run(built), s2gate.run(examples / "izhikevich.json"))

    net = s2gate.Network()
    stochastic = net.add(
        s2gate.Population.lif_prob(
            "stochastic",
            4,
            theta=1.0,
            beta=0.5,
            bias=0.6,
            firing_prob=[1.0, 0.5, 0.25, 0.1],
            seed=2026,
            reset="subtract",
        )
    )
    stochastic.record_voltages = "all"
    assert_identical(s2gate.run(s2gate.JobSpec(net, steps=100)), s2gate.run(examples / "lif_prob.json"))

    net = s2gate.Network()
    drive = net.add(s2gate.Population.spike_source("drive", 2))
    cells = net.add(
        s2gate.Population.lif_cond(
            "cells",
            2,
            theta=1.0,
            beta=0.875,
            alpha_exc=0.5,
            alpha_inh=0.5,
            e_exc=4.0,
            e_inh=-0.5,
            g_unit_exc=1 / 64,
            g_unit_inh=1 / 64,
        )
    )
    cells.record_voltages = "all"
    net.connect(drive, cells, s2gate.one_to_one(weight=4), receptor="exc")
    net.connect(drive, cells, s2gate.synapses([1], [1], [4]), receptor="inh")
    built = s2gate.JobSpec(net, steps=40, stimulus=[s2gate.periodic("drive", isi=1)])
    assert_identical(s2gate.run(built), s2gate.run(examples / "lif_cond.json"))

    # py-spinnaker2's Max-Cut graph: Q is +1 between neighbours, -degree on the diagonal.
    edges = [(i, (i + 1) % 8) for i in range(8)] + [(0, 2), (1, 5), (3, 6), (4, 7), (2, 5)]
    q = np.zeros((8, 8), dtype=int)
    for i, j in edges:
        q[i, j] = q[j, i] = 1
    np.fill_diagonal(q, -q.sum(axis=1))
    net = s2gate.Network()
    nodes = net.add(s2gate.Population.qubo_neuron("nodes", 8, theta=0.15, beta=0.5, seed=7))
    nodes.record_voltages = "all"
    pre, post = np.nonzero(q)
    net.connect(nodes, nodes, s2gate.synapses(pre, post, q[pre, post]))
    result = s2gate.run(s2gate.JobSpec(net, steps=300))
    assert_identical(result, s2gate.run(examples / "qubo_neuron.json"))
    ids, steps = result.spikes["nodes"].ids, result.spikes["nodes"].times
    cuts = [
        sum((i in chosen) != (j in chosen) for i, j in edges)
        for chosen in (set(ids[steps == t].tolist()) for t in range(300))
    ]
    assert max(cuts) == 11, "the largest cut of the graph"

    net = s2gate.Network()
    src = net.add(s2gate.Population.spike_source("src", 3, record_spikes=True))
    adapting = net.add(
        s2gate.Population.alif("adapting", 3, theta=1.0, beta=0.5, alpha_adapt=0.875, adapt_increment=0.5)
    )
    net.connect(src, adapting, s2gate.one_to_one(weight=300_000), weights="int21")
    dead = s2gate.poisson_refractory("src", p=0.5, seed=3, refractory=[0, 2, 5])
    job = s2gate.JobSpec(net, steps=300, stimulus=[dead])
    assert s2gate.job_dict(job)["network"]["projections"][0]["weights"] == "int21"
    source_spikes = s2gate.run(job).spikes["src"]
    counts = [int(np.count_nonzero(source_spikes.ids == k)) for k in range(3)]
    # p / (1 + p·T): about 150, 75 and 43 of 300 steps.
    assert counts[0] > counts[1] > counts[2] > 0, counts
    with pytest.raises(s2gate.InvalidJob, match="outside int8"):
        net.projections[0].weights = "int8"
        s2gate.run(job)


@pytest.mark.parametrize("seed", range(6))
def test_a_simulation_run_in_parts_is_the_run_in_one(seed):
    """_native.Simulation: runs of 7, 0 and 33 steps, each from where the last stopped, are one
    run of 40 steps, bit for bit (each part's steps numbered from its own first)."""
    job = random_job(seed)
    whole = s2gate.Result(s2gate._native.run(json.dumps(job), steps=40))
    simulation = s2gate._native.Simulation(json.dumps(job), "reference" if seed % 2 else "fast")
    parts = [s2gate.Result(simulation.advance(n)) for n in (7, 0, 33)]
    assert simulation.steps_done == 40 and [p.steps for p in parts] == [7, 0, 33]
    offsets = [0, 7, 7]
    spikes = np.concatenate([p.all_spikes + np.array([offset, 0, 0], dtype="<u4") for p, offset in zip(parts, offsets)])
    assert np.array_equal(spikes, whole.all_spikes)
    for population, traces in whole.voltages.items():
        for neuron, values in traces.items():
            joined = np.concatenate([p.voltages[population][neuron] for p in parts])
            assert np.array_equal(joined.view("<u4"), values.view("<u4")), (population, neuron)
    with pytest.raises(ValueError, match="2\\^32 - 1"):
        simulation.advance(2**32 - 41)
    with pytest.raises(s2gate.errors.InvalidJob):
        s2gate._native.Simulation(json.dumps({**job, "format": 99}))


def test_a_job_spec_injects_currents_into_the_neurons_it_names():
    """spec's current builders: a step current adds to the bias of the neurons named, from its
    first step, as MODEL.md §6b says; a sine peaks at exactly its amplitude."""
    network = spec.Network()
    network.add(spec.Population("n", 3, "lif", {"theta": 100.0, "beta": 1.0}, record_voltages="all"))
    currents = [
        spec.current_steps("n", [(2, 0.5), (4, 0.0)], neurons=[1]),
        spec.sine_current("n", amplitude=2.0, period_steps=4, start=1, neurons=[2]),
    ]
    result = s2gate.run(spec.JobSpec(network, steps=6, currents=currents))
    v = {n: list(result.voltages["n"][n]) for n in range(3)}
    assert v[0] == [0.0] * 6
    assert v[1] == [0.0, 0.0, 0.5, 1.0, 1.0, 1.0]
    assert v[2] == [0.0, 0.0, 2.0, 2.0, 0.0, 0.0]


def test_a_current_sources_values_are_bounded_and_checked_before_the_work():
    """The recorded current of PyNN's sources comes from the native arithmetic: a noise drawn
    every 0 steps and more steps than a run may have are refused before any value is made."""
    noise = json.dumps({"noise": {"mean": 0.5, "stdev": 0.25, "seed": 3, "interval": 0}})
    with pytest.raises(ValueError, match="interval"):
        s2gate._native.current_values(noise, 0, 10)
    steps = json.dumps({"steps": [{"step": 2, "amplitude": 0.5}]})
    with pytest.raises(ValueError, match="over the limit"):
        s2gate._native.current_values(steps, 0, 2**31)
    assert s2gate._native.current_values(steps, 0, 4) == [0.0, 0.0, 0.5, 0.5]
