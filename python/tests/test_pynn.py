"""The PyNN backend: scenarios in the style of PyNN's system tests, run on the twin and on the
board service, against the same networks written directly as s2gate jobs; the API's shape
against pyNN.mock; refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest
import s2gate
import s2gate.pynn as sim
from conftest import ROOT
from s2gate import spec


def spikes_of(population):
    """(time in ms, neuron) of every spike PyNN gives for ``population``."""
    block = population.get_data("spikes")
    return sorted(
        (float(t), int(train.annotations["source_index"]))
        for train in block.segments[-1].spiketrains
        for t in train.magnitude
    )


def setup_on(target, services, **options):
    """``sim.setup`` on the twin in-process, or on ``target`` through the test lab's gateway."""
    lab = {} if target is None else {"target": target, "url": services["gateway"].url, "token": "ada-token"}
    sim.setup(**options, **lab)


def job_spikes(result, name, dt):
    """A job's spikes as PyNN stamps them: step k's at the step's end, (k + 1)·dt."""
    s = result.spikes[name]
    return sorted(((float(t) + 1) * dt, int(n)) for t, n in zip(s.times, s.ids))


def ring(n=8, weight=20.0, target=None, services=None):
    """A ring of IF_curr_delta cells, each exciting the next: one kick goes round."""
    setup_on(target, services, timestep=1.0)
    kick = sim.Population(1, sim.SpikeSourceArray(spike_times=[5.0]), label="kick")
    cells = sim.Population(n, sim.IF_curr_delta(tau_m=10.0, v_thresh=-55.0, tau_refrac=2.0), label="ring")
    sim.Projection(kick, cells[0:1], sim.AllToAllConnector(), sim.StaticSynapse(weight=weight, delay=1.0))
    sim.Projection(
        cells,
        cells,
        sim.FromListConnector([(i, (i + 1) % n) for i in range(n)]),
        sim.StaticSynapse(weight=weight, delay=2.0),
    )
    cells.record("spikes")
    sim.run(60.0)
    return cells


def test_a_ring_of_delta_cells_is_the_job_written_directly_here_and_on_the_board(services):
    on_board = spikes_of(ring(target="board", services=services))
    cells = ring()
    got = spikes_of(cells)
    sim.end()
    assert on_board == got
    # The same network as a job, by docs/PYNN.md's mapping: the membrane relative to v_rest,
    # scaled so that the largest weight (20 mV) is 127.
    c = 127 / 20.0
    beta = math.exp(-1.0 / 10.0)
    net = spec.Network()
    kick = net.add(spec.Population.spike_source("kick", 1))
    ring_pop = net.add(spec.Population.lif("ring", 8, theta=c * 10.0, beta=beta, refractory=2, v_reset=0.0, v_init=0.0))
    # NEST's grid: the kick at 5 ms is sent in step 4; a delay of D steps is our D.
    net.connect(kick, ring_pop, spec.synapses([0], [0], [127], [1]))
    net.connect(ring_pop, ring_pop, spec.synapses(range(8), [(i + 1) % 8 for i in range(8)], [127] * 8, [2] * 8))
    direct = s2gate.run(spec.JobSpec(net, steps=60, stimulus=[spec.times("kick", {0: [4]})]))
    assert got == job_spikes(direct, "ring", 1.0)
    # Round and round, as NEST has it: a spike stamped t arrives at t + delay and its target
    # crosses in that step, stamped a step later, so neuron k fires at 5 + 1 + 1 + 3k, and again
    # after 8 hops of 3 ms.
    assert [t for t, n in got if n == 0][:2] == [7.0, 31.0]
    assert [t for t, n in got if n == 3][:1] == [16.0]


def feed_forward(target=None, services=None, steps=200.0):
    setup_on(target, services, timestep=0.5, seed=3)
    source = sim.Population(10, sim.SpikeSourcePoisson(rate=80.0, start=0.0, duration=150.0), label="poisson")
    layers = [
        sim.Population(
            6,
            sim.IF_curr_exp(tau_m=15.0, tau_syn_E=3.0, tau_syn_I=6.0, v_thresh=-58.0, i_offset=0.1),
            label=f"layer{k}",
        )
        for k in range(3)
    ]
    rng = sim.NumpyRNG(seed=11)
    sim.Projection(
        source, layers[0], sim.FixedProbabilityConnector(0.5, rng=rng), sim.StaticSynapse(weight=1.2, delay=1.0)
    )
    for pre, post in zip(layers, layers[1:]):
        sim.Projection(pre, post, sim.FixedNumberPreConnector(3, rng=rng), sim.StaticSynapse(weight=1.5, delay=1.5))
        sim.Projection(
            post, pre, sim.OneToOneConnector(), sim.StaticSynapse(weight=-0.8, delay=0.5), receptor_type="inhibitory"
        )
    for layer in layers:
        layer.record(["spikes", "v"])
    source.record("spikes")
    sim.run(steps)
    return source, layers


def test_a_poisson_driven_chain_runs_as_its_job_on_the_twin_and_on_the_board(services):
    source, layers = feed_forward()
    here = [spikes_of(layer) for layer in layers]
    job = sim.last_job()
    assert sum(len(s) for s in here) > 20, "the chain carries activity"
    block = layers[0].get_data()
    v = block.segments[0].analogsignals[0]
    # PyNN's samples: the initial membrane at t = 0, then each step's at its end (N + 1 of them).
    assert str(v.units) == "1.0 mV" and v.shape == (401, 6) and float(v.sampling_period) == 0.5
    assert float(v[0, 0]) == -65.0
    # The second sample is the first step's membrane: -65 mV and the first step of i_offset.
    assert -65.0 < float(v[1, 0]) < -64.9
    # A spike's reset shows in the sample at the end of the spike's step.
    first_time, first_neuron = here[0][0]
    assert abs(float(v[int(round(first_time / 0.5)), first_neuron]) + 65.0) < 1e-6, (
        "reset to v_reset at the spike's step"
    )
    # The mapping of docs/PYNN.md, written out: layer0's inputs are 1.2 nA (excitatory) and
    # 0.8 nA (inhibitory); the larger folded weight sets the scale c.
    dt, tau_m, cm = 0.5, 15.0, 1.0
    beta = math.exp(-dt / tau_m)
    gain = (1 - beta) * tau_m / cm  # mV per nA of a constant current over a step
    c = 127 / (synaptic_gain(dt, tau_m, 3.0) * 1.2)
    params = job["network"]["populations"][1]["params"]
    assert params["beta"] == float(np.float32(beta))
    assert params["alpha_exc"] == float(np.float32(math.exp(-dt / 3.0))) and params["alpha_inh"] == float(
        np.float32(math.exp(-dt / 6.0))
    )
    assert params["theta"] == float(np.float32(c * (-58.0 + 65.0)))
    assert params["bias"] == float(np.float32(c * gain * 0.1))
    assert params["refractory"] == 0  # tau_refrac 0.1 ms is under one step
    # Spike times in ms on the 0.5 ms grid; the job's own run gives the same spikes.
    direct = s2gate.run(job)
    for k in range(len(layers)):
        assert here[k] == job_spikes(direct, f"layer{k}", 0.5)
    quantisation = sim.quantisation()
    assert all(q["worst_error"] <= 0.5 / 127 + 1e-12 for q in quantisation.values()), quantisation
    sim.end()
    # Through the lab's gateway, on the board: the same spikes.
    _, layers_board = feed_forward(target="board", services=services)
    assert [spikes_of(layer) for layer in layers_board] == here
    sim.end()


def synaptic_gain(dt, tau_m, tau_syn, cm=1.0):
    """docs/PYNN.md's mV per nA of synaptic current, written out: NEST's P21 of iaf_psc_exp."""
    return tau_syn * tau_m / (cm * (tau_m - tau_syn)) * (math.exp(-dt / tau_m) - math.exp(-dt / tau_syn))


def psp(cell, dt, tau_m=20.0, tau_syn=5.0, cm=0.5, weight=0.5):
    """One spike of ``weight`` nA into a ``cell`` that cannot fire: the job's model, the
    samples' times after the spike's arrival, and the membrane there."""
    sim.setup(timestep=dt)
    source = sim.Population(1, sim.SpikeSourceArray(spike_times=[2.0]))
    target = sim.Population(1, cell(tau_m=tau_m, tau_syn_E=tau_syn, cm=cm, v_rest=-65.0, v_thresh=0.0))
    sim.Projection(source, target, sim.AllToAllConnector(), sim.StaticSynapse(weight=weight, delay=dt))
    target.record("v")
    sim.run(60.0)
    v = target.get_data().segments[0].analogsignals[0]
    model = sim.last_job()["network"]["populations"][1]["model"]
    sim.end()
    return model, np.clip(np.asarray(v.times) - (2.0 + dt), 0.0, None), np.asarray(v)[:, 0]


def assert_exact(got, exact):
    peak = float(np.max(exact) + 65.0)
    assert peak > 1.0
    assert float(np.max(np.abs(got - exact))) < 1e-5 * peak, float(np.max(np.abs(got - exact)))


@pytest.mark.parametrize("dt", [1.0, 0.1])
def test_a_psp_is_the_exact_solution_at_every_sample(dt):
    # One spike of 0.5 nA into an IF_curr_exp cell that cannot fire: every sample of its membrane
    # is the continuous equations' solution at that time (NEST's iaf_psc_exp on the grid), to
    # binary32, at a coarse step and a fine one. Holding the current over each step instead, as
    # this backend once did, overshot the peak by about dt/(2·tau_syn): 10 % at dt = 1 ms.
    tau_m, tau_syn, cm, weight = 20.0, 5.0, 0.5, 0.5
    model, after, got = psp(sim.IF_curr_exp, dt)
    exact = -65.0 + weight * tau_syn * tau_m / (cm * (tau_m - tau_syn)) * (
        np.exp(-after / tau_m) - np.exp(-after / tau_syn)
    )
    assert model == "lif"
    assert_exact(got, exact)


@pytest.mark.parametrize("dt", [1.0, 0.1])
def test_an_alpha_psp_is_the_exact_solution_at_every_sample(dt):
    # The same spike into an IF_curr_alpha cell: every sample is the continuous solution of its
    # alpha current, w·(t/τ_syn)·e^(1 − t/τ_syn), at that time.
    tau_m, tau_syn, cm, weight = 20.0, 5.0, 0.5, 0.5
    model, after, got = psp(sim.IF_curr_alpha, dt)
    c = 1.0 / tau_m - 1.0 / tau_syn
    exact = -65.0 + weight * np.e / (tau_syn * cm) * np.exp(-after / tau_m) * (
        after * np.exp(c * after) / c - np.expm1(c * after) / c**2
    )
    assert model == "lif_alpha"
    assert_exact(got, exact)


def conductance_psp(times, arrival, weight, tau_m, tau_syn, cm, e_rev, v_init, v_rest=-65.0):
    """IF_cond_exp's membrane, ``c_m dv/dt = c_m (v_rest − v)/τ_m + g(t)·(E − v)`` with
    ``g = w·e^(−(t − arrival)/τ_syn)`` from the arrival, by the classical Runge-Kutta method in
    steps of 1 µs, sampled at ``times``."""
    h = 0.001

    def slope(t, v):
        g = weight * math.exp(-(t - arrival) / tau_syn) if t >= arrival else 0.0
        return (v_rest - v) / tau_m + g * (e_rev - v) / cm

    samples, v, t = {}, v_init, 0.0
    wanted = {int(round(x / h)) for x in times}
    for k in range(int(round(max(times) / h)) + 1):
        if k in wanted:
            samples[k] = v
        t = k * h
        k1 = slope(t, v)
        k2 = slope(t + h / 2, v + h / 2 * k1)
        k3 = slope(t + h / 2, v + h / 2 * k2)
        k4 = slope(t + h, v + h * k3)
        v += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.array([samples[int(round(x / h))] for x in times])


@pytest.mark.parametrize(
    "receptor, weight, e_rev, v_init, bound",
    [
        ("excitatory", 0.05, 0.0, -65.0, 0.003),
        # Below the inhibitory reversal potential, inhibition depolarises: a conductance, not a current.
        ("inhibitory", 0.05, -70.0, -75.0, 0.012),
    ],
)
def test_a_conductance_psp_follows_the_continuous_equations(receptor, weight, e_rev, v_init, bound):
    # One spike into an IF_cond_exp cell that cannot fire, at dt = 0.1 ms: every sample is the
    # continuous equations' solution within a small part of the PSP's size (the driving force is
    # held over each step; the leak and the conductance's decay are exact).
    dt, tau_m, tau_syn, cm, arrival = 0.1, 20.0, 5.0, 0.5, 2.1
    sim.setup(timestep=dt)
    source = sim.Population(1, sim.SpikeSourceArray(spike_times=[2.0]))
    reversal = {"e_rev_E": e_rev} if receptor == "excitatory" else {"e_rev_I": e_rev}
    parameters = dict(tau_m=tau_m, tau_syn_E=tau_syn, tau_syn_I=tau_syn, cm=cm, v_thresh=0.0, **reversal)
    cell = sim.Population(1, sim.IF_cond_exp(**parameters), initial_values={"v": v_init})
    sim.Projection(
        source, cell, sim.AllToAllConnector(), sim.StaticSynapse(weight=weight, delay=dt), receptor_type=receptor
    )
    cell.record("v")
    sim.run(60.0)
    v = cell.get_data().segments[0].analogsignals[0]
    times = np.asarray(v.times)
    got = np.asarray(v)[:, 0]
    expected = conductance_psp(times, arrival, weight, tau_m, tau_syn, cm, e_rev, v_init)
    without = conductance_psp(times, arrival, 0.0, tau_m, tau_syn, cm, e_rev, v_init)
    size = float(np.max(np.abs(expected - without)))
    assert size > 0.5, size
    assert float(np.max(expected - without)) > 0.5, "the PSP depolarises"
    assert float(np.max(np.abs(got - expected))) < bound * size, float(np.max(np.abs(got - expected))) / size
    sim.end()


def test_a_conductance_cells_job_is_written_by_the_documented_formulas():
    # docs/PYNN.md's IF_cond_exp row, written out: mV over rest, reversal potentials over rest,
    # one int8 scale per receptor (127 for its largest weight), g_unit = P21 · µS per unit.
    dt, tau_m, tau_e, tau_i, cm = 0.1, 15.0, 3.0, 8.0, 0.4
    sim.setup(timestep=dt)
    source = sim.Population(2, sim.SpikeSourceArray(spike_times=[[1.0, 4.0], [2.0]]), label="in")
    cell = sim.Population(
        2,
        sim.IF_cond_exp(tau_m=tau_m, tau_syn_E=tau_e, tau_syn_I=tau_i, cm=cm, v_rest=-60.0, e_rev_I=-75.0),
        label="cond",
    )
    connect = sim.FromListConnector([(0, 0, 0.02, 0.2), (1, 1, 0.01, 0.1)])
    sim.Projection(source, cell, connect, receptor_type="excitatory")
    inhibition = sim.StaticSynapse(weight=0.1, delay=0.1)
    sim.Projection(source, cell, sim.OneToOneConnector(), inhibition, receptor_type="inhibitory")
    cell.record("spikes")
    sim.run(10.0)
    job = sim.last_job()
    report = sim.quantisation()
    sim.end()
    population = job["network"]["populations"][1]
    params = population["params"]
    assert population["model"] == "lif_cond"
    f32 = lambda x: float(np.float32(x))  # noqa: E731
    assert params["theta"] == f32(10.0) and params["v_reset"] == f32(-5.0)
    assert params["e_exc"] == f32(60.0) and params["e_inh"] == f32(-15.0)
    assert params["beta"] == f32(math.exp(-dt / tau_m)) and params["alpha_inh"] == f32(math.exp(-dt / tau_i))
    assert params["g_unit_exc"] == pytest.approx(synaptic_gain(dt, tau_m, tau_e, cm) * 0.02 / 127, rel=1e-6)
    assert params["g_unit_inh"] == pytest.approx(synaptic_gain(dt, tau_m, tau_i, cm) * 0.1 / 127, rel=1e-6)
    weights = [[s["weight"] for s in p["connector"]["list"]] for p in job["network"]["projections"][:1]]
    assert weights == [[127, 64]]
    assert job["network"]["projections"][1]["connector"]["one_to_one"]["weight"] == 127
    assert report["0: in→cond"]["weight_scale"] == pytest.approx(127 / 0.02)
    assert report["1: in→cond"]["weight_scale"] == pytest.approx(127 / 0.1)


def test_delays_past_eight_steps_arrive_exactly_through_relay_chains():
    # A spike at 1 ms reaches each cell exactly its delay later, at 0.1 ms, up to 25.6 ms (and
    # the cell fires in that step, stamped at its end, as NEST does): delays
    # past 8 steps leave from the pre population's relay chain (8 steps a link, then 0..7 more).
    steps = [1, 8, 9, 16, 17, 40, 256]
    sim.setup(timestep=0.1)
    source = sim.Population(1, sim.SpikeSourceArray(spike_times=[1.0]), label="kick")
    cells = sim.Population(len(steps), sim.IF_curr_delta(v_thresh=-60.0), label="cells")
    connections = [(0, j, 10.0, d * 0.1) for j, d in enumerate(steps)]
    sim.Projection(source, cells, sim.FromListConnector(connections))
    cells.record("spikes")
    sim.run(40.0)
    trains = cells.get_data().segments[0].spiketrains
    job = sim.last_job()
    sim.end()
    got = [round(float(t[0]) / 0.1) if len(t) else None for t in trains]
    # The kick is sent in step 9; a delay of d steps reaches the cell in step 10 + d, where it
    # crosses its threshold, its spike stamped at that step's end.
    assert got == [11 + d for d in steps], got
    names = [p["name"] for p in job["network"]["populations"]]
    assert [n for n in names if "~relay" in n] == [f"kick~relay{8 * k}" for k in range(1, 33)]
    with pytest.raises(sim.Unsupported, match=r"delays must be 1..256 steps"):
        sim.setup(timestep=0.1)
        kick = sim.Population(1, sim.SpikeSourceArray(spike_times=[1.0]))
        late = sim.StaticSynapse(delay=25.7)
        sim.Projection(kick, sim.Population(1, sim.IF_curr_delta()), sim.AllToAllConnector(), late)
    sim.end()


def test_delays_off_the_grid_round_to_its_nearest_step_as_nests_do_and_are_reported():
    sim.setup(timestep=0.1)
    a = sim.Population(3, sim.SpikeSourceArray(spike_times=[1.0]), label="a")
    b = sim.Population(3, sim.IF_curr_delta(v_thresh=-60.0), label="b")
    # 0.25 ms is 2.5 steps: NEST's floor(d/dt + 0.5) makes it 3; 0.1499 is 1, 0.33 is 3.
    connections = [(0, 0, 10.0, 0.25), (1, 1, 10.0, 0.1499), (2, 2, 10.0, 0.33)]
    sim.Projection(a, b, sim.FromListConnector(connections))
    b.record("spikes")
    sim.run(3.0)
    got = spikes_of(b)
    job, report = sim.last_job(), sim.quantisation()
    sim.end()
    assert [s["delay"] for s in job["network"]["projections"][0]["connector"]["list"]] == [3, 1, 3]
    assert [(round(t, 9), n) for t, n in got] == [(1.2, 1), (1.4, 0), (1.4, 2)]
    assert report["0: a→b"]["worst_delay_error_ms"] == pytest.approx(0.05)


def chain(cell, label, groups, kicks, weight, delays, runtime, target=None, services=None):
    """``groups`` groups of 20 ``cell``s labelled ``label`` and their number, the first kicked by
    20 sources at ``kicks`` (ms), each group exciting the next all to all with ``weight``, the
    first of ``delays`` from the sources, the second between groups: each group's spikes, and the
    job."""
    setup_on(target, services, timestep=0.1)
    start = sim.Population(20, sim.SpikeSourceArray(spike_times=kicks), label="start")
    cells = [sim.Population(20, cell, label=f"{label}{k}") for k in range(groups)]
    first, between = delays
    sim.Projection(start, cells[0], sim.AllToAllConnector(), sim.StaticSynapse(weight=weight, delay=first))
    for pre, post in zip(cells, cells[1:]):
        sim.Projection(pre, post, sim.AllToAllConnector(), sim.StaticSynapse(weight=weight, delay=between))
    for group in cells:
        group.record("spikes")
    sim.run(runtime)
    spikes, job = [spikes_of(group) for group in cells], sim.last_job()
    sim.end()
    return spikes, job


def conductance_chain(target=None, services=None):
    """Three groups of IF_cond_exp cells, each link 13 steps long (a relay chain), twice kicked."""
    cell = sim.IF_cond_exp(tau_m=10.0, tau_syn_E=1.0, tau_refrac=2.0, v_thresh=-55.0)
    return chain(cell, "cond", 3, [1.0, 30.0], 0.02, (0.5, 1.3), 60.0, target, services)


def test_conductance_cells_and_relay_chains_give_the_twins_spikes_on_the_board(services):
    here, job = conductance_chain()
    on_board, _ = conductance_chain(target="board", services=services)
    assert all(len(group) == 40 for group in here), [len(group) for group in here]
    assert on_board == here
    assert {p["model"] for p in job["network"]["populations"]} == {"spike_source", "lif_cond", "lif"}


def test_a_cell_records_no_conductance():
    sim.setup(timestep=0.1)
    cell = sim.Population(1, sim.IF_cond_exp())
    with pytest.raises(sim.Unsupported, match="recording gsyn_exc: s2gate records spikes and membrane voltages"):
        cell.record(["v", "gsyn_exc"])
    sim.end()


def synfire(target=None, services=None):
    """Four groups of IF_curr_exp cells, one kick."""
    cell = sim.IF_curr_exp(tau_m=10.0, tau_syn_E=0.5, v_thresh=-60.0, tau_refrac=2.0)
    return chain(cell, "group", 4, [1.0], 0.6, (0.5, 0.5), 20.0, target, services)[0]


def test_a_synfire_chain_of_groups_keeps_its_volley_here_and_on_the_board(services):
    volleys = synfire()
    assert all(len(v) == 20 for v in volleys), [len(v) for v in volleys]
    firsts = [min(t for t, _ in v) for v in volleys]
    assert firsts == sorted(firsts) and firsts[-1] - firsts[0] < 10.0
    assert synfire(target="board", services=services) == volleys
    # The same chain written directly as a job, by docs/PYNN.md's mapping.
    dt, tau_m = 0.1, 10.0
    beta = math.exp(-dt / tau_m)
    c = 127 / (synaptic_gain(dt, tau_m, 0.5) * 0.6)
    net = spec.Network()
    cells = [
        net.add(
            spec.Population.lif(
                f"group{k}",
                20,
                theta=c * 5.0,
                beta=beta,
                alpha_exc=math.exp(-dt / 0.5),
                alpha_inh=math.exp(-dt / 5.0),
                refractory=20,
                v_reset=0.0,
                v_init=0.0,
                bias=0.0,
            )
        )
        for k in range(4)
    ]
    start = net.add(spec.Population.spike_source("start", 20))
    # NEST's grid: the start at 1 ms is sent in step 9; a delay of 5 steps is our delay 5.
    net.connect(start, cells[0], spec.all_to_all(127, delay=5, allow_self=True))
    for pre, post in zip(cells, cells[1:]):
        net.connect(pre, post, spec.all_to_all(127, delay=5, allow_self=True))
    direct = s2gate.run(spec.JobSpec(net, steps=200, stimulus=[spec.times("start", {i: [9] for i in range(20)})]))
    assert volleys == [job_spikes(direct, f"group{k}", dt) for k in range(4)]


def chunked_runs(chunks, every):
    sim.setup(timestep=0.1, seed=9)
    drive = sim.Population(40, sim.SpikeSourcePoisson(rate=50.0), label="drive")
    cells = sim.Population(30, sim.IF_cond_exp(tau_refrac=2.0), label="cells")
    sim.Projection(
        drive,
        cells,
        sim.FixedProbabilityConnector(0.3, rng=sim.NumpyRNG(seed=5)),
        sim.StaticSynapse(weight=0.03, delay=0.2),
    )
    sim.Projection(
        cells,
        cells,
        sim.FixedProbabilityConnector(0.2, rng=sim.NumpyRNG(seed=6)),
        sim.StaticSynapse(weight=0.05, delay=1.5),
        receptor_type="inhibitory",
    )
    cells.record(["spikes", "v"])
    for _ in range(chunks):
        sim.run(every)
    block = cells.get_data()
    spikes = spikes_of(cells)
    v = block.segments[0].analogsignals[0].magnitude
    simulation = sim.simulator.state.simulation
    sim.end()
    return spikes, v, simulation


def test_a_run_goes_on_from_where_the_last_stopped():
    # 50 runs of 4 ms are one run of 200 ms, spike for spike and sample for sample, and each
    # ran only its own steps: the in-process simulation goes on, nothing is run twice.
    (once, v_once, _), (chunked, v_chunked, simulation) = chunked_runs(1, 200.0), chunked_runs(50, 4.0)
    assert len(once) > 100 and chunked == once
    assert v_chunked.shape == v_once.shape == (2001, 30) and np.array_equal(v_chunked, v_once)
    assert simulation.native.steps_done == 2000 and len(simulation.parts) == 50
    assert [part.steps for part in simulation.parts] == [40] * 50


def test_runs_continue_reset_starts_again_and_the_api_has_pynns_shape(tmp_path):
    cells = ring()
    first = spikes_of(cells)
    sim.run(40.0)  # run(60); run(40) is run(100)
    assert sim.get_current_time() == 100.0
    longer = spikes_of(cells)
    assert [s for s in longer if s[0] < 60.0] == first
    # A change after a run would rewrite what the run recorded: refused until reset().
    projection = sim.simulator.state.projections[-1]
    with pytest.raises(sim.Unsupported, match="reset"):
        projection.set(weight=10.0)
    with pytest.raises(sim.Unsupported, match="reset"):
        cells.set(v_thresh=-50.0)
    sim.reset()
    assert sim.get_current_time() == 0.0
    # Views (of views too), assemblies, projections' get and set, as PyNN has them.
    view = cells[2:5]
    assert view[1:3].get("tau_m") == 10.0
    view[1:3].set(tau_m=12.0)
    assert list(cells.get("tau_m")) == [10.0] * 3 + [12.0] * 2 + [10.0] * 3
    cells.set(tau_m=10.0)
    sim.run(60.0)
    assert spikes_of(cells) == first
    sim.reset()
    assert isinstance(view, sim.PopulationView) and view.size == 3
    assert isinstance(cells + view, sim.Assembly)
    weights = projection.get("weight", format="array")
    assert np.nanmax(weights) == 20.0
    projection.set(weight=10.0)
    assert np.nanmax(projection.get("weight", format="array")) == 10.0
    cells.set(v_thresh=-50.0)
    assert cells.get("v_thresh") == -50.0
    cells.write_data(str(tmp_path / "ring.pkl"))
    assert (tmp_path / "ring.pkl").stat().st_size > 0
    import pyNN.mock as mock

    for name in [
        "setup",
        "run",
        "run_until",
        "reset",
        "end",
        "get_current_time",
        "get_time_step",
        "Population",
        "PopulationView",
        "Assembly",
        "Projection",
        "StaticSynapse",
        "AllToAllConnector",
        "OneToOneConnector",
        "FromListConnector",
        "FixedProbabilityConnector",
        "FixedNumberPreConnector",
        "SpikeSourceArray",
        "SpikeSourcePoisson",
        "IF_curr_exp",
        "create",
        "connect",
        "record",
        "initialize",
        "NumpyRNG",
    ]:
        assert hasattr(sim, name) and hasattr(mock, name), name
    sim.end()


def test_the_papers_gain_neurons_are_written_in_pynn():
    sim.setup(timestep=1.0)
    drive = sim.Population(1, sim.SpikeSourceArray(spike_times=list(np.arange(2.0, 100.0, 2.0))), label="drive")
    gate = sim.Population(1, sim.SpikeSourceArray(spike_times=list(np.arange(10.0, 100.0, 10.0))), label="gate")
    cell = sim.Population(1, sim.LifGain(theta=3.0, beta=0.5, alpha_exc=0.5, alpha_gain=0.9), label="gained")
    # (PyNN's OneToOneConnector fails on one-neuron populations; AllToAll is the same here.)
    sim.Projection(
        drive, cell, sim.AllToAllConnector(), sim.StaticSynapse(weight=2, delay=1.0), receptor_type="excitatory"
    )
    sim.Projection(gate, cell, sim.AllToAllConnector(), sim.StaticSynapse(weight=1, delay=1.0), receptor_type="gain")
    cell.record("spikes")
    sim.run(100.0)
    got = spikes_of(cell)
    job = sim.last_job()
    sim.end()
    net = spec.Network()
    d = net.add(spec.Population.spike_source("drive", 1))
    g = net.add(spec.Population.spike_source("gate", 1))
    c = net.add(spec.Population.lif_gain("gained", 1, theta=3.0, beta=0.5, alpha_exc=0.5, alpha_gain=0.9))
    # NEST's grid: a spike at t ms is sent in step t − 1; a delay of 1 ms is our delay 1.
    net.connect(d, c, spec.one_to_one(2, delay=1))
    net.connect(g, c, spec.one_to_one(1, delay=1), receptor="gain")
    direct = s2gate.run(
        spec.JobSpec(
            net,
            steps=100,
            stimulus=[spec.times("drive", {0: range(1, 98, 2)}), spec.times("gate", {0: range(9, 90, 10)})],
        )
    )
    assert got == job_spikes(direct, "gained", 1.0) and got
    assert job["network"]["populations"][2]["model"] == "lif_gain"


def test_what_s2gate_cannot_do_is_refused_naming_it():
    sim.setup(timestep=0.1)
    with pytest.raises(sim.Unsupported, match="alpha-shaped synaptic conductances"):
        sim.IF_cond_alpha()
    with pytest.raises(sim.Unsupported, match="STDP"):
        sim.STDPMechanism()
    with pytest.raises(sim.Unsupported, match="counter-based draws"):
        sim.NoisyCurrentSource(mean=1.0, rng=sim.NumpyRNG(seed=3))
    a = sim.Population(2, sim.IF_curr_exp(), label="a")
    b = sim.Population(2, sim.IF_curr_exp(), label="b")
    # Delays are refused where they are given, naming the projection.
    with pytest.raises(sim.Unsupported, match="a→b: delays must be 1..256 steps"):
        sim.Projection(a, b, sim.OneToOneConnector(), sim.StaticSynapse(weight=1.0, delay=30.0))
    fine = sim.Projection(a, b, sim.OneToOneConnector(), sim.StaticSynapse(weight=1.0, delay=0.3))
    with pytest.raises(sim.Unsupported, match="1..256 steps"):
        fine.set(delay=50.0)
    with pytest.raises(sim.Unsupported, match="SpikeSourceGamma"):
        sim.SpikeSourceGamma()
    with pytest.raises(sim.Unsupported, match="at most 10000 Hz"):
        sim.Population(1, sim.SpikeSourcePoisson(rate=20000.0))
        sim.run(1.0)
    # A refused run leaves the clock where it was.
    assert sim.get_current_time() == 0.0
    sim.setup(timestep=0.1)
    # A projection's cost is its synapses (3200 × 3200 at 2 %, PyNN's VA benchmark, builds); the
    # pairs a connector draws for are bounded before it starts.
    big = sim.Population(3200, sim.IF_curr_exp())
    sparse = sim.Projection(big, big, sim.FixedProbabilityConnector(0.02, rng=sim.NumpyRNG(seed=1)))
    assert 190_000 < len(sparse) < 220_000
    with pytest.raises(sim.Unsupported, match="more than 2000000 synapses"):
        sim.Projection(big, big, sim.AllToAllConnector(), sim.StaticSynapse(weight=0.1, delay=0.1))
    with pytest.raises(sim.Unsupported, match="pre-post pairs"):
        huge = sim.Population(20_000, sim.IF_curr_exp())
        sim.Projection(huge, huge, sim.FixedProbabilityConnector(0.001))
    with pytest.raises(sim.Unsupported, match="MPI"):
        sim.setup(timestep=0.1, num_processes=2)


def test_refusals_name_what_they_refuse_passed_as_a_class_or_an_instance():
    sim.setup(timestep=0.1)
    # A refused cell passed as a class, as PyNN allows, is the same named refusal.
    with pytest.raises(sim.Unsupported, match="IF_cond_alpha: alpha-shaped"):
        sim.Population(3, sim.IF_cond_alpha, {})
    messages = set()
    refusals = (
        sim.IF_cond_alpha,
        sim.EIF_cond_exp_isfa_ista,
        sim.HH_cond_exp,
        sim.TsodyksMarkramSynapse,
        sim.SpikeSourceGamma,
    )
    for refused in refusals:
        with pytest.raises(sim.Unsupported) as caught:
            refused()
        assert str(caught.value).startswith(refused.__name__ + ": ")
        messages.add(str(caught.value).split(": ", 1)[1])
    assert len(messages) == 5, "each refusal says its own reason"
    # STDP and composed cells, and their parts, are named refusals, not missing attributes.
    for refused in (sim.SpikePairRule, sim.AdditiveWeightDependence, sim.PointNeuron, sim.LIF, sim.AlphaPSR):
        with pytest.raises(sim.Unsupported, match=refused.__name__):
            refused()
    with pytest.raises(sim.Unsupported, match="off_grid"):
        sim.setup(timestep=0.1, spike_precision="off_grid")


def test_what_a_user_tries_runs_as_pynn_has_it():
    sim.setup(timestep=0.1, min_delay=0.5)
    a = sim.Population(2, sim.IF_curr_exp(), label="a")
    b = sim.Population(3, sim.IF_curr_exp(), label="b")
    # The default delay is the simulation's min_delay; a weight function may give ints.
    projection = sim.Projection(a, b, sim.AllToAllConnector(), sim.StaticSynapse(weight=lambda d: 1))
    assert sorted(projection.get("delay", format="list")) == [(i, j, 0.5) for i in range(2) for j in range(3)]
    assert np.all(projection.get("weight", format="array") == 1.0)
    # Whole-number weights and delays from a list, at a timestep of 1 ms.
    sim.setup(timestep=1.0)
    a = sim.Population(2, sim.IF_curr_exp(), label="a")
    b = sim.Population(3, sim.IF_curr_exp(), label="b")
    listed = sim.Projection(a, b, sim.FromListConnector([(0, 1, 2, 1), (1, 2, 1, 2)], column_names=["weight", "delay"]))
    assert sorted(listed.get(["weight", "delay"], format="list")) == [(0, 1, 2.0, 1.0), (1, 2, 1.0, 2.0)]
    sim.run(5.0)
    # min_delay="auto" (the default) is the network's smallest delay, the timestep before any.
    sim.setup(timestep=0.1)
    assert sim.get_min_delay() == 0.1
    c = sim.Population(2, sim.IF_curr_exp(), label="c")
    sim.Projection(c, c, sim.OneToOneConnector(), sim.StaticSynapse(weight=0.5, delay=0.5))
    sim.Projection(c, c, sim.AllToAllConnector(), sim.StaticSynapse(weight=0.5, delay=0.3))
    assert sim.get_min_delay() == 0.3
    sim.setup(timestep=0.1, min_delay=0.2)
    assert sim.get_min_delay() == 0.2
    # Spike times out of order are refused as PyNN refuses them.
    sim.setup(timestep=0.1)
    with pytest.raises(sim.errors.InvalidParameterValueError, match="neuron 1"):
        sim.Population(2, sim.SpikeSourceArray(spike_times=[[1.0, 2.0], [3.0, 2.5]]))
    # get_data(clear=True) gives what was recorded since, and the run after it goes on.
    sim.setup(timestep=0.1)
    source = sim.Population(1, sim.SpikeSourceArray(spike_times=[1.0, 12.0, 15.0]), label="source")
    cell = sim.Population(1, sim.IF_curr_exp(), label="cell")
    source.record("spikes")
    cell.record("v")
    sim.run(10.0)
    first = source.get_data(clear=True).segments[0]
    assert [list(t.magnitude) for t in first.spiketrains] == [[1.0]]
    assert cell.get_data().segments[0].analogsignals[0].shape == (101, 1)
    sim.run(10.0)
    second = source.get_data(clear=True).segments[0]
    assert [list(t.magnitude) for t in second.spiketrains] == [[12.0, 15.0]]
    assert float(second.spiketrains[0].t_start) == 10.0
    signal = cell.get_data(clear=True).segments[0].analogsignals[0]
    # Since t = 0 for the cell, whose data were not cleared before: 201 samples.
    assert signal.shape == (201, 1) and float(signal.t_start) == 0.0
    # A sampling interval of whole steps takes every fifth sample; another is refused by name.
    sim.setup(timestep=0.1)
    cell = sim.Population(1, sim.IF_curr_exp(i_offset=0.5), label="cell")
    cell.record("v", sampling_interval=0.5)
    sim.run(10.0)
    sampled = cell.get_data().segments[0].analogsignals[0]
    assert sampled.shape == (21, 1) and float(sampled.sampling_period) == 0.5
    every_step = sim.last_job()
    assert every_step["network"]["populations"][0]["record"]["voltages"]
    sim.setup(timestep=0.1)
    with pytest.raises(sim.Unsupported, match="sampling_interval=0.25"):
        sim.Population(1, sim.IF_curr_exp()).record("v", sampling_interval=0.25)


def test_a_sources_set_between_runs_acts_from_then_on():
    def poisson_run(change):
        sim.setup(timestep=1.0, seed=4)
        sources = sim.Population(50, sim.SpikeSourcePoisson(rate=20.0), label="drive")
        array = sim.Population(1, sim.SpikeSourceArray(spike_times=[5.0, 150.0]), label="array")
        sources.record("spikes")
        array.record("spikes")
        sim.run(100.0)
        if change:
            sources.set(rate=200.0)
            array.set(spike_times=[120.0, 130.0])
        sim.run(100.0)
        return spikes_of(sources), spikes_of(array)

    (steady, steady_array), (changed, changed_array) = poisson_run(False), poisson_run(True)
    # The first 100 ms are what they were; after, the new rate and times.
    assert [s for s in changed if s[0] < 100.0] == [s for s in steady if s[0] < 100.0]
    later = sum(1 for s in changed if s[0] >= 100.0)
    assert 50 * 0.1 * 200 * 0.8 < later < 50 * 0.1 * 200 * 1.2, later
    assert steady_array == [(5.0, 0), (150.0, 0)] and changed_array == [(5.0, 0), (120.0, 0), (130.0, 0)]
    # reset() goes back to t = 0 with the parameters last set.
    sim.reset()
    sim.run(50.0)
    # A spike at t ms is sent in the step that ends at t.
    assert sim.last_job()["stimulus"][1]["generators"] == [{"times": [{"neuron": 0, "steps": [119, 129]}]}]


def test_get_data_takes_one_pass_over_the_spikes():
    # 8,000 Poisson sources over 5 s: each neuron's spikes from one sort, not a search each.
    sim.setup(timestep=1.0, seed=2)
    sources = sim.Population(8000, sim.SpikeSourcePoisson(rate=20.0), label="sources")
    sources.record("spikes")
    sim.run(5000.0)
    trains = sources.get_data().segments[0].spiketrains
    assert len(trains) == 8000
    total = sum(len(t) for t in trains)
    assert abs(total / (8000 * 5.0) - 20.0) < 0.5
    counts = sources.get_spike_counts()
    assert sum(counts.values()) == total


def test_a_refractory_poisson_source_keeps_its_rate_and_its_dead_time():
    sim.setup(timestep=0.1, seed=5)
    sources = sim.Population(2, sim.SpikeSourcePoissonRefractory(rate=[100.0, 50.0], tau_refrac=[5.0, 2.0]))
    sources.record("spikes")
    sim.run(20000.0)
    job = sim.last_job()
    generator = job["stimulus"][0]["generators"][0]["poisson_refractory"]
    assert generator["refractory"] == [49, 19]
    for train, rate, dead in zip(sources.get_data().segments[0].spiketrains, (100.0, 50.0), (5.0, 2.0)):
        isi = np.diff(train.magnitude)
        assert isi.min() >= dead - 1e-9
        assert abs(len(train) / 20.0 - rate) < 0.05 * rate, len(train)


def test_a_dc_source_is_the_cells_i_offset_and_switches_on_the_grid():
    """A DCSource from 0 gives the voltages of the same current as i_offset, bit for bit; a
    pulse from 10 to 20 ms is the exact solution, switched at the grid's steps as on NEST."""
    sim.setup(timestep=0.1)
    cell = sim.IF_curr_exp(tau_m=20.0, cm=1.0, v_rest=-60.0, v_reset=-60.0, v_thresh=-40.0)
    cells = sim.Population(3, cell, label="cells")
    cells.initialize(v=-60.0)
    cells[0].i_offset = 1.0
    sim.DCSource(amplitude=1.0, start=0.0).inject_into(cells[1:2])
    cells[2].inject(sim.DCSource(amplitude=1.0, start=10.0, stop=20.0))
    cells.record("v")
    sim.run(30.0)
    v = cells.get_data().segments[0].filter(name="v")[0].magnitude
    sim.end()
    assert np.array_equal(v[:, 0], v[:, 1])
    t = np.arange(v.shape[0]) * 0.1
    on, after = (t > 10.0 + 1e-9) & (t <= 20.0 + 1e-9), t > 20.0 + 1e-9
    assert np.all(v[~on & ~after, 2] == -60.0)
    assert np.allclose(v[on, 2], -60.0 + 20.0 * (1 - np.exp(-(t[on] - 10.0) / 20.0)), atol=1e-4)
    peak = 20.0 * (1 - np.exp(-0.5))
    assert np.allclose(v[after, 2], -60.0 + peak * np.exp(-(t[after] - 20.0) / 20.0), atol=1e-4)


def current_cells(target=None, services=None):
    """Four cells, each with one kind of current source, the last with two; the cells' voltages
    and spikes and each source's recorded current."""
    setup_on(target, services, timestep=0.1)
    cells = sim.Population(4, sim.IF_curr_exp(v_thresh=-55.0, tau_refrac=5.0), label="cells")
    sources = [
        sim.DCSource(amplitude=0.9, start=5.0, stop=30.0),
        sim.StepCurrentSource(times=[2.0, 12.0, 33.0], amplitudes=[0.4, 1.2, 0.0]),
        sim.ACSource(start=3.0, stop=40.0, amplitude=0.8, offset=0.7, frequency=100.0, phase=30.0),
        sim.NoisyCurrentSource(mean=0.8, stdev=0.4, start=1.0, stop=45.0, dt=0.5),
    ]
    for k, source in enumerate(sources):
        cells[k].inject(source)
        source.record()
    sources[0].inject_into(cells[3:4])
    cells.record(["v", "spikes"])
    sim.run(50.0)
    segment = cells.get_data().segments[0]
    v = segment.filter(name="v")[0].magnitude
    spikes = [list(np.asarray(train.magnitude)) for train in segment.spiketrains]
    currents = [np.asarray(source.get_data().magnitude)[:, 0] for source in sources]
    job = sim.last_job()
    sim.end()
    return v, spikes, currents, job


def test_current_sources_inject_what_they_record_here_and_on_the_board(services):
    v, spikes, currents, job = current_cells()
    assert sorted(next(iter(c["source"])) for c in job["currents"]) == ["noise", "sine", "steps", "steps"]
    dc, step, ac, noise = currents
    assert all(len(c) == len(v) == 501 for c in currents)
    # Each source's value at sample k is the current of step k: on from its start, off at its stop.
    assert np.all(dc[:50] == 0) and np.allclose(dc[50:300], 0.9) and np.all(dc[300:] == 0)
    assert np.all(step[:20] == 0) and np.allclose(step[20:120], 0.4) and np.allclose(step[120:330], 1.2)
    t = np.arange(501) * 0.1
    on = (t >= 3.0 - 1e-9) & (t < 40.0 - 1e-9)
    sine = np.where(on, 0.7 + 0.8 * np.sin(2 * np.pi * (t - 3.0) / 10.0 + np.pi / 6), 0)
    assert np.allclose(ac, sine, atol=1e-6)
    drawn = noise[10:450]
    assert np.all(noise[:10] == 0) and np.all(noise[450:] == 0)
    assert np.all(drawn.reshape(-1, 5) == drawn.reshape(-1, 5)[:, :1]), "a new value every 0.5 ms"
    assert abs(drawn.mean() - 0.8) < 0.15 and 0.25 < drawn.std() < 0.55
    # The currents move the cells: every cell fires, and the twin's voltages are the board's.
    assert all(spikes), spikes
    board_v, board_spikes, board_currents, _ = current_cells(target="board", services=services)
    assert np.array_equal(board_v, v) and board_spikes == spikes
    assert all(np.array_equal(a, b) for a, b in zip(board_currents, currents))


def test_a_current_sources_change_between_runs_holds_from_then_on():
    """PyNN's electrode tests change an amplitude between runs: the change acts from that time;
    reset() then runs the last parameters from t = 0."""
    sim.setup(timestep=0.1)
    cells = sim.Population(2, sim.IF_curr_exp(v_thresh=-40.0), label="cells")
    dc = sim.DCSource(amplitude=0.0)
    dc.inject_into(cells[0:1])
    ac = sim.ACSource(amplitude=0.5, frequency=50.0, start=0.0)
    ac.inject_into(cells[1:2])
    cells.record("v")
    sim.run(10.0)
    dc.amplitude += 0.5
    ac.amplitude = 1.0
    sim.run(10.0)
    v = cells.get_data().segments[0].filter(name="v")[0].magnitude
    steps = sim.last_job()["currents"]
    assert np.all(v[:101, 0] == -65.0) and np.all(np.diff(v[101:, 0]) > 0)
    sines = [c["source"]["sine"] for c in steps if "sine" in c["source"]]
    assert [(s["start"], s.get("stop")) for s in sines] == [(0, 100), (100, None)]
    # The second era keeps the phase the first reached: 50 Hz is half a turn in 10 ms.
    assert sines[1]["phase"] == (sines[0]["phase"] + 100 * sines[0]["frequency"]) % 2**32
    sim.reset()
    sim.run(5.0)
    v = cells.get_data().segments[-1].filter(name="v")[0].magnitude
    assert np.all(np.diff(v[:, 0]) > 0)
    sim.end()


def test_step_current_source_times_are_checked_and_put_on_the_grid_as_pynns_backends_do():
    sim.setup(timestep=0.1)
    with pytest.raises(ValueError, match="negative"):
        sim.StepCurrentSource(times=[0.4, -0.6, 0.8], amplitudes=[0.5, -0.5, 0.5])
    with pytest.raises(ValueError, match="increasing"):
        sim.StepCurrentSource(times=[0.4, 0.2, 0.8], amplitudes=[0.5, -0.5, 0.5])
    step = sim.StepCurrentSource(times=[0.41, 0.42, 0.86], amplitudes=[0.5, -0.5, 0.5])
    assert np.allclose(step.times, [0.4, 0.9]) and list(step.amplitudes) == [-0.5, 0.5]
    with pytest.raises(ValueError, match="multiple of the timestep"):
        sim.NoisyCurrentSource(mean=1.0, dt=0.25)
    spikes = sim.Population(1, sim.SpikeSourceArray(spike_times=[1.0]))
    with pytest.raises(TypeError, match="spike source"):
        spikes.inject(sim.DCSource(amplitude=1.0))
    sim.end()


@pytest.mark.parametrize("what", ["scenarios", "examples"])
def test_pynns_own_system_scenarios_and_examples_pass_or_are_refused_by_name(tmp_path, what):
    """PyNN 0.13's test/system/scenarios and examples/ (python/pynn_scenarios.py): none fails;
    the README's count of those that pass holds."""
    import json
    import subprocess
    import sys

    out = tmp_path / "report.json"
    command = [sys.executable, str(ROOT / "python" / "pynn_scenarios.py"), "--json", str(out)]
    subprocess.run(command + (["--examples"] if what == "examples" else []), check=True)
    report = json.loads(out.read_text())
    failed = [(r["scenario"], r["reason"]) for r in report["scenarios"] if r["outcome"] == "failed"]
    assert not failed, failed
    assert all(r["reason"] for r in report["scenarios"] if r["outcome"] in ("refused", "skipped"))
    readme = (ROOT / "README.md").read_text()
    counts = report["counts"]
    assert f"{counts['passed']} of {len(report['scenarios'])} {'pass' if what == 'scenarios' else 'run'}" in readme


def test_izhikevich_cells_are_our_izhikevich_at_a_timestep_of_1_ms():
    """PyNN's Izhikevich cells (i_offset in nA, weights in mV) run as examples/models/izhikevich.json."""
    sim.setup(timestep=1.0)
    kick = sim.Population(1, sim.SpikeSourceArray(spike_times=[100.0]), label="kick")
    cortex = sim.Population(
        2, sim.Izhikevich(a=0.02, b=0.2, c=[-65.0, -50.0], d=[8.0, 2.0], i_offset=0.01), label="cortex"
    )
    cortex.initialize(v=-65.0, u=0.2 * -65.0)
    sim.Projection(kick, cortex, sim.AllToAllConnector(), sim.StaticSynapse(weight=20.0, delay=1.0))
    cortex.record(["spikes", "v"])
    sim.run(200.0)
    got = spikes_of(cortex)
    voltages = cortex.get_data().segments[-1].filter(name="v")[0].magnitude
    with pytest.raises(Exception, match="u"):
        cortex.record("u")
    sim.end()
    example = s2gate.run(str(ROOT / "examples" / "models" / "izhikevich.json"))
    assert got == job_spikes(example, "cortex", 1.0) and len(got) > 8
    expected = np.stack([example.voltages["cortex"][n] for n in range(2)], axis=1)
    assert float(voltages[0, 0]) == -65.0 and len(voltages) == len(expected) + 1
    assert np.array_equal(voltages[1:].astype(np.float32).view(np.uint32), expected.view(np.uint32))


def test_izhikevich_cells_refuse_what_our_izhikevich_is_not():
    sim.setup(timestep=0.1)
    with pytest.raises(sim.Unsupported, match="in steps of 1 ms; this simulation's timestep is 0.1 ms"):
        sim.Izhikevich()
    sim.setup(timestep=1.0)
    cells = sim.Population(1, sim.Izhikevich(b=0.25), label="cells")  # PyNN's initial u, -14, is not b·v = -17.5
    with pytest.raises(sim.Unsupported, match="cells: an initial u other than b·v"):
        sim.run(10.0)
    cells.initialize(u=0.25 * -70.0)
    source = sim.Population(1, sim.SpikeSourceArray(spike_times=[1.0]), label="source")
    sim.Projection(source, cells, sim.AllToAllConnector(), sim.StaticSynapse(weight=2.5, delay=1.0))
    with pytest.raises(sim.Unsupported, match="onto s2gate's Izhikevich cells are whole mV"):
        sim.run(10.0)
    sim.end()


def test_a_delta_cell_that_subtracts_its_threshold_keeps_the_charge_above_it():
    """IF_curr_delta_subtract is our lif with reset: subtract; IF_curr_delta resets to v_reset."""
    counts = {}
    for cell_type in (sim.IF_curr_delta_subtract, sim.IF_curr_delta):
        sim.setup(timestep=1.0)
        drive = sim.Population(1, sim.SpikeSourceArray(spike_times=list(np.arange(1.0, 100.0, 1.0))), label="drive")
        cell = sim.Population(1, cell_type(tau_m=1e9, v_rest=-65.0, v_thresh=-55.0, tau_refrac=0.0), label="cell")
        sim.Projection(drive, cell, sim.AllToAllConnector(), sim.StaticSynapse(weight=4.0, delay=1.0))
        cell.record("spikes")
        sim.run(100.0)
        counts[cell_type.__name__] = spikes_of(cell)
        job = sim.last_job()
        sim.end()
    params = job["network"]["populations"][1]["params"]
    assert "reset" not in params
    # By subtraction 4 mV a step crosses 10 mV twice every 5 steps; reset to v_reset, once every 3.
    subtracting = counts["IF_curr_delta_subtract"]
    assert len(subtracting) == 39 and len(counts["IF_curr_delta"]) == 32, {k: len(v) for k, v in counts.items()}
    # The same as the job written directly: theta 10 mV in units of 127/4, no leak to speak of.
    c = 127 / 4.0
    net = spec.Network()
    drive_pop = net.add(spec.Population.spike_source("drive", 1))
    cell_pop = net.add(spec.Population.lif("cell", 1, theta=c * 10.0, beta=math.exp(-1.0 / 1e9), reset="subtract"))
    net.connect(drive_pop, cell_pop, spec.one_to_one(127))
    direct = s2gate.run(spec.JobSpec(net, steps=100, stimulus=[spec.times("drive", {0: range(1, 100)})]))
    assert subtracting == job_spikes(direct, "cell", 1.0)
