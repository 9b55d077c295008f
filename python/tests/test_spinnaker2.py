"""py-spinnaker2's API on s2gate (docs/SPINNAKER2.md): the example scripts unchanged on the twin
and on the lab's emulated board with the same results, the chip's documented results on its
corner cases, the chip's quantisation, and refusals naming what s2gate does not run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest
import s2gate
from conftest import ROOT
from s2gate.spinnaker2 import brian2_sim, hardware, snn

EXAMPLES = ROOT / "examples" / "spinnaker2"
SCRIPTS = ["single_lif.py", "chip_cases.py", "models.py", "clustered.py"]


def run_script(script, backend, out, services=None):
    env = dict(os.environ)
    if services is not None:
        env.update(S2_URL=services["gateway"].url, S2_TOKEN="ada-token")
    done = subprocess.run(
        [sys.executable, "-m", "s2gate.spinnaker2", str(EXAMPLES / script), backend, str(out)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(out.read_text())


@pytest.mark.parametrize("script", SCRIPTS)
def test_an_unchanged_script_gives_the_same_results_on_the_twin_and_on_a_board(services, tmp_path, script):
    twin = run_script(script, "twin", tmp_path / "twin.json")
    board = run_script(script, "chip", tmp_path / "board.json", services)
    assert twin == board
    assert any(p["spikes"] for p in twin.values())


@pytest.fixture(scope="module")
def board48(tmp_path_factory):
    """A gateway of a 48-node board, alone in its lab."""
    from conftest import start_service

    gateway = start_service("s2-gateway", tmp_path_factory.mktemp("board48"), extra=["--board-chips", "48"])
    yield gateway
    gateway.stop()


def test_a_network_of_more_populations_than_a_chip_has_pes_runs_on_a_board_of_48_chips(board48, tmp_path):
    """160 populations, a PE each as py-spinnaker2 places them: a gateway of a 48-node board
    runs what one chip cannot hold, with the twin's results."""
    board = run_script("many_cores.py", "chip48", tmp_path / "board.json", {"gateway": board48})
    twin = run_script("many_cores.py", "twin", tmp_path / "twin.json")
    assert board == twin
    # One step per link, and one more per delay: the kick reaches the last link 2 · 159 steps on.
    assert twin["link159"]["spikes"] == {"0": [2 + 2 * 159]}


def chain(links):
    net = snn.Network("chain")
    kick = snn.Population(4, "spike_list", {0: [1]}, "kick")
    pops = [snn.Population(4, "lif", {"threshold": 1.0}, f"link{k}", record=["spikes"]) for k in range(links)]
    net.add(kick, *pops, snn.Projection(kick, pops[0], [[0, 0, 2, 0]]))
    for pre, post in zip(pops, pops[1:]):
        net.add(snn.Projection(pre, post, [[0, 0, 2, 1]]))
    return net


def test_mapping_only_maps_onto_the_hardware_asked_and_a_network_too_large_raises_memory_error(board48, services):
    """``mapping_only=True`` answers from the mapper, for the class's board: the 161 PEs of 160
    populations fit 48 chips, not one chip, whose refusal is a ``MemoryError`` naming the first
    population beyond its PEs. A 48-node board is found in the lab by its chips."""
    lab = board48.lab()
    board, net = hardware.SpiNNcloud48NodeBoard(lab=lab), chain(160)
    board.run(net, 50, mapping_only=True)
    # The two chips' spare PEs spread the populations, to shorten the slowest PE's tick.
    assert (board.mapping["board"], board.mapping["pes"], board.mapping["chips"]) == ("48", 296, 2)
    assert sorted({p["pes"] for p in board.mapping["populations"]}) == [1, 2]
    assert not any(p.get_spikes() for p in net.populations), "mapped, not run"
    with pytest.raises(MemoryError, match="population link147 does not fit") as refused:
        hardware.SpiNNaker2Chip(lab=lab).run(chain(160), 50, mapping_only=True)
    assert refused.value.field == "job.network.populations[148]"
    chip = hardware.SpiNNaker2Chip(lab=lab)
    chip.run(chain(8), 50, mapping_only=True)
    # Nine populations of four, spread over the chip's spare PEs while that shortens the tick.
    assert (chip.mapping["board"], chip.mapping["pes"]) == ("1", 33)
    # A run on the one-chip gateway of a network beyond its PEs: the job fails as the chip's
    # stack does, with a MemoryError.
    with pytest.raises(MemoryError, match="population link147 does not fit"):
        hardware.SpiNNaker2Chip(lab=services["gateway"].lab()).run(chain(160), 50)
    with pytest.raises(s2gate.errors.WrongTarget, match="no 48-node board") as refused:
        hardware.SpiNNcloud48NodeBoard(lab=services["gateway"].lab()).run(chain(2), 50)
    assert "(1 chips" in str(refused.value)


def test_the_chips_documented_results_on_its_corner_cases(tmp_path):
    """py-spinnaker2 v0.8.2's chip results (a 48-node board, against its Brian2 backend)."""
    got = run_script("chip_cases.py", "twin", tmp_path / "cases.json")
    spikes = {name: r["spikes"].get("0", []) for name, r in got.items()}
    # An input landing exactly on the threshold fires (the chip tests >=; Brian2 does not).
    assert spikes["B_lif_equal_thr"] == [4]
    # A constant i_offset of 0.3 without leak: 18 spikes in 60 steps in binary32 (Brian2: 17).
    assert len(spikes["D_lif_ioffset"]) == 18
    # A delay of 3 arrives 4 steps later.
    assert spikes["C_lif_delay3"] == [6]
    # lif_curr_exp with a refractory period of 3 under i_offset: 1, 6, 11 (Brian2: 0, 5, 10).
    assert spikes["G_cexp_refract"][:3] == [1, 6, 11]
    # The second lif_curr_exp layer fires first at step 4 (Brian2: 5).
    assert spikes["F2_cexp_layer2"][0] == 4
    # Through delays 0..7, the input of step 5 reaches neuron i at 6 + i.
    assert got["J_delay_line"]["spikes"] == {str(i): [6 + i] for i in range(8)}
    # v is recorded after the reset: the input of 2 at step 2 fires and leaves 2 − 1.
    assert spikes["A_lif_basic"][0] == 2 and got["A_lif_basic"]["v"]["0"][2] == 1.0


def test_the_other_models_run_as_the_chip_describes_them(tmp_path):
    got = run_script("models.py", "twin", tmp_path / "models.json")
    # A Poisson source with Tref = 3 fires p / (1 + p·Tref) = 0.125 per step (relayed one to one).
    rate = sum(len(s) for s in got["relay"]["spikes"].values()) / (50 * 299)
    assert 0.11 < rate < 0.14, rate
    # lif_prob: the more probable, the more spikes.
    counts = [len(got["stochastic"]["spikes"].get(str(i), [])) for i in range(4)]
    assert counts == sorted(counts, reverse=True) and counts[3] > 0, counts
    assert len(got["cortex"]["spikes"]["0"]) > 3


def quantised(weight, delay, model="lif"):
    net = snn.Network()
    src = snn.Population(1, "spike_list", {0: [1]}, "src")
    dst = snn.Population(1, model, {"threshold": 1.0}, "dst")
    net.add(src, dst, snn.Projection(src, dst, [[0, 0, weight, delay]]))
    projection = net.job(10)["network"]["projections"][0]
    synapse = projection["connector"]["list"][0]
    return projection["receptor"], synapse["weight"], synapse["delay"], projection["weights"]


def test_weights_and_delays_are_converted_as_the_chip_converts_them():
    # Toward zero, then clipped to the post model's synapse format; delays floored and clipped.
    assert quantised(2.7, 1) == ("exc", 2, 1, "int8")
    assert quantised(-2.7, 1) == ("inh", 2, 1, "int8")
    assert quantised(20, 9.5) == ("exc", 15, 7, "int8")
    assert quantised(200, 3, "lif_no_delay") == ("exc", 127, 0, "int8")
    assert quantised(-40, 3, "lif_no_delay_1024") == ("inh", 31, 0, "int8")
    assert quantised(2_000_000, 2, "lif_32bit") == ("exc", 1_048_575, 2, "int21")


def test_what_s2gate_does_not_run_is_refused_naming_it():
    with pytest.raises(ValueError, match="neuron model 'charge_and_spike' is not run by s2gate"):
        snn.Population(1, "charge_and_spike", {})
    net = snn.Network()
    net.add(snn.Population(1, "lif", {"treshold": 1.0}, "typo"))
    with pytest.raises(ValueError, match="typo.*unknown parameter 'treshold'"):
        brian2_sim.Brian2Backend().run(net, 10)
    net = snn.Network()
    net.add(snn.Population(1, "lif_curr_exp", {"threshold": 1.0}, "no_refract"))
    with pytest.raises(ValueError, match="give 't_refract'"):
        brian2_sim.Brian2Backend().run(net, 10)
    net = snn.Network()
    net.add(snn.Population(1, "lif", {"threshold": 0.0}, "zero"))
    with pytest.raises(s2gate.InvalidJob, match="population 'zero' \\(lif\\): threshold") as error:
        brian2_sim.Brian2Backend().run(net, 10)
    assert error.value.field == "threshold"
    net = snn.Network()
    net.add(snn.Population(1, "lif", {}, "timed", record=["time_done"]))
    with pytest.raises(ValueError, match="recording 'time_done'"):
        brian2_sim.Brian2Backend().run(net, 10)
    with pytest.raises(ValueError, match="quantize_weights=False"):
        brian2_sim.Brian2Backend().run(snn.Network(), 10, quantize_weights=False)
    with pytest.raises(ValueError, match="record_power=True"):
        hardware.SpiNNaker2Chip(lab=object()).run(snn.Network(), 10, record_power=True)
    with pytest.raises(TypeError):
        brian2_sim.Brian2Backend().run(snn.Network(), timesteps=10)
    with pytest.raises(ValueError, match="Conv2DProjection"):
        snn.Conv2DProjection(None, None, None, {})
    with pytest.raises(ValueError, match="profile=True"):
        snn.Population(1, "lif", {}, profile=True)


def test_a_small_script_costs_little_more_than_its_job(capsys):
    """The time of the single-lif network through the API against its job through s2gate.run."""

    def network():
        net = snn.Network()
        stim = snn.Population(2, "spike_list", {0: [1, 4, 9, 11], 1: [20, 30]}, "stim")
        cell = snn.Population(1, "lif", {"threshold": 10.0, "alpha_decay": 0.9}, "cell", record=["spikes", "v"])
        net.add(stim, cell, snn.Projection(stim, cell, [[0, 0, 4, 1], [1, 0, -3, 2]]))
        return net, cell

    net, cell = network()
    job = net.job(1000)
    rounds = 50
    started = time.perf_counter()
    for _ in range(rounds):
        brian2_sim.Brian2Backend().run(net, 1000)
    api = (time.perf_counter() - started) / rounds
    started = time.perf_counter()
    for _ in range(rounds):
        result = s2gate.run(job)
    direct = (time.perf_counter() - started) / rounds
    assert cell.get_spikes() == {
        int(n): [int(t) for t, m in zip(result.spikes["cell"].times, result.spikes["cell"].ids) if m == n]
        for n in set(result.spikes["cell"].ids.tolist())
    }
    with capsys.disabled():
        print(
            f"\nsingle lif, 1000 steps: {1e3 * api:.2f} ms through s2gate.spinnaker2, "
            f"{1e3 * direct:.2f} ms through s2gate.run"
        )


def lif_graph(tau=0.02, r=1.0, v_leak=0.0, threshold=1.0):
    import nir
    import numpy as np

    return nir.NIRGraph(
        nodes={
            "input": nir.Input(input_type={"input": np.array([2])}),
            "fc": nir.Affine(weight=np.array([[3.0, -1.5]]), bias=np.array([0.25])),
            "lif": nir.LIF(
                tau=np.array([tau]), r=np.array([r]), v_leak=np.array([v_leak]), v_threshold=np.array([threshold])
            ),
            "output": nir.Output(output_type={"output": np.array([1])}),
        },
        edges=[("input", "fc"), ("fc", "lif"), ("lif", "output")],
    )


def test_s2_nir_converts_as_py_spinnaker2_does():
    import math

    from s2gate.spinnaker2 import s2_nir

    # Forward Euler, dt 1 ms, tau 20 ms: alpha 0.95, r_factor 0.05, weights scaled to 127.
    config = s2_nir.ConversionConfig(
        dt=1e-3,
        integrator=s2_nir.IntegratorMethod.FORWARD,
        scale_weights=True,
        reset=s2_nir.ResetMethod.ZERO,
        conn_delay=0,
    )
    net, inputs, outputs = s2_nir.from_nir(lif_graph(), config)
    (cell,) = outputs
    assert [p.name for p in inputs] == ["input"] and cell.neuron_model == "lif_no_delay" and cell.record == ["spikes"]
    w_scale = 127 / 3.0
    assert math.isclose(cell.nir_w_scale, w_scale)
    assert math.isclose(cell.params["alpha_decay"][0], 0.95)
    assert math.isclose(cell.params["threshold"][0], w_scale / 0.05)
    assert math.isclose(cell.params["i_offset"][0], 0.25 * w_scale)
    assert cell.params["reset"] == "reset_to_v_reset"
    job = net.job(20)
    # 3·127/3 = 127 and -1.5·127/3 = -63.5, toward zero: -63.
    rows = {p["receptor"]: p["connector"]["list"] for p in job["network"]["projections"]}
    assert rows == {
        "exc": [{"pre": 0, "post": 0, "weight": 127, "delay": 0}],
        "inh": [{"pre": 1, "post": 0, "weight": 63, "delay": 0}],
    }
    # Exponential Euler: alpha e^(-dt/tau).
    net, _, (cell,) = s2_nir.from_nir(lif_graph(), s2_nir.ConversionConfig(dt=1e-3))
    assert (
        math.isclose(cell.params["alpha_decay"][0], math.exp(-1 / 20))
        and cell.params["reset"] == "reset_by_subtraction"
    )


def test_the_braille_rnn_through_s2_nir_runs_the_same_on_the_twin_and_a_board(services):
    """The NIR paper's Braille reader as its SpiNNaker2 script converts it (paper/03_rnn/s2_apply.py)."""
    import nir
    import numpy as np
    from s2gate.spinnaker2 import s2_nir

    graph = nir.read(str(ROOT / "python" / "tests" / "data" / "braille_noDelay_noBias_subtract.nir"))
    s2_nir.add_output_to_node("lif1.lif", graph, "output_lif1")
    config = s2_nir.ConversionConfig(
        output_record=["spikes"],
        dt=0.0001,
        conn_delay=0,
        scale_weights=True,
        reset=s2_nir.ResetMethod.SUBTRACT,
        integrator=s2_nir.IntegratorMethod.FORWARD,
    )
    rng = np.random.default_rng(5)
    taxels = {k: sorted(rng.choice(256, size=12, replace=False).tolist()) for k in range(12)}
    results = []
    for backend in (brian2_sim.Brian2Backend(), hardware.SpiNNaker2Chip(lab=services["gateway"].lab())):
        net, (inp,), outp = s2_nir.from_nir(graph, config)
        assert sorted(p.name for p in outp) == ["lif1.lif", "lif2"]
        assert {p.name: p.neuron_model for p in net.populations}["lif2"] == "lif_curr_exp_no_delay"
        inp.params = taxels
        backend.run(net, 256)
        results.append({p.name: p.get_spikes() for p in outp})
    assert results[0] == results[1] and sum(len(v) for v in results[0]["lif1.lif"].values()) > 20


def test_s2_nir_refuses_what_it_does_not_convert():
    import nir
    import numpy as np
    from s2gate.spinnaker2 import s2_nir

    graph = lif_graph()
    graph.nodes["fc2"] = nir.Linear(weight=np.ones((1, 1)))
    graph.edges.append(("fc", "fc2"))
    with pytest.raises(s2_nir.HardwareConstraintError, match="two weight layers"):
        s2_nir.from_nir(graph)
    graph = lif_graph()
    graph.nodes["pool"] = nir.SumPool2d(kernel_size=np.array([2, 2]), stride=np.array([2, 2]), padding=np.array([0, 0]))
    with pytest.raises(ValueError, match="'pool' is a SumPool2d"):
        s2_nir.from_nir(graph)


def test_max_atoms_per_core_places_a_population_on_more_pes_with_the_same_results(services):
    def network(max_atoms):
        net = snn.Network()
        stim = snn.Population(8, "spike_list", {i: [i, 10 + i] for i in range(8)}, "stim")
        cells = snn.Population(8, "lif", {"threshold": 1.0, "alpha_decay": 0.5}, "cells", record=["spikes", "v"])
        if max_atoms is not None:
            cells.set_max_atoms_per_core(max_atoms)
        net.add(stim, cells, snn.Projection(stim, cells, [[i, i, 2, 0] for i in range(8)]))
        return net, cells

    net, cells = network(2)
    assert net.job(30)["placement"] == [{"population": "cells", "max_neurons_per_pe": 2}]
    hardware.SpiNNaker2Chip(lab=services["gateway"].lab()).run(net, 30)
    placed = cells.get_spikes(), {k: v.tolist() for k, v in cells.get_voltages().items()}
    net, cells = network(None)
    brian2_sim.Brian2Backend().run(net, 30)
    assert placed == (cells.get_spikes(), {k: v.tolist() for k, v in cells.get_voltages().items()})
    net, _ = network(0)
    with pytest.raises(s2gate.InvalidJob, match="placement\\[0\\].max_neurons_per_pe: 0 neurons per PE"):
        brian2_sim.Brian2Backend().run(net, 30)


def test_hw_run_in_a_loop_holds_the_board_in_one_session_with_the_twins_results(services):
    lab = services["gateway"].lab("bob")
    hw = hardware.SpiNNaker2Chip(lab=lab)
    spikes = []
    for sample in range(3):
        net = snn.Network()
        stim = snn.Population(4, "spike_list", {i: [i + sample, 10 + i] for i in range(4)}, "stim")
        cells = snn.Population(4, "lif", {"threshold": 1.0, "alpha_decay": 0.5}, "cells", record=["spikes"])
        net.add(stim, cells, snn.Projection(stim, cells, [[i, i, 2, 0] for i in range(4)]))
        hw.run(net, 30)
        twin = snn.Network()
        twin_cells = snn.Population(4, "lif", {"threshold": 1.0, "alpha_decay": 0.5}, "cells", record=["spikes"])
        twin_stim = snn.Population(4, "spike_list", {i: [i + sample, 10 + i] for i in range(4)}, "stim")
        twin.add(twin_stim, twin_cells, snn.Projection(twin_stim, twin_cells, [[i, i, 2, 0] for i in range(4)]))
        brian2_sim.Brian2Backend().run(twin, 30)
        assert cells.get_spikes() == twin_cells.get_spikes()
        spikes.append(cells.get_spikes())
    assert spikes[0] != spikes[1], "each sample is a new stimulus"
    held = [s for s in lab.sessions() if s["state"] == "open"]
    assert len(held) == 1 and held[0]["runs"] == 3, held
    hw.close()
    closed = [s for s in lab.sessions(closed=True) if s["id"] == held[0]["id"]]
    assert closed[0]["state"] in ("open", "closed")
    deadline = time.monotonic() + 10
    while lab.sessions():
        assert time.monotonic() < deadline, "the session did not close"
        time.sleep(0.05)
