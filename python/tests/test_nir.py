"""NIR graphs imported and run (here and on the board service) against a plain numpy simulation
of the discretised continuous model (docs/NIR.md), round trips, refusals and `s2 nir`."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import nir
import numpy as np
import pytest
import s2gate
from conftest import binary
from s2gate import nir as s2nir
from test_native import RECEPTORS, assert_identical, random_job

DT = 1e-3


def reference(nodes, order, edges, inputs, steps, bias=None, dt=DT, reset="v_reset"):
    """The discretised model of docs/NIR.md in float64: per neuron node (in ``order``),
    ``I ← α·I + (1 − α)·w_in·x`` (LIF: I = x), ``v ← β·v + (1 − β)·(v_leak + r·I)``, a spike
    where v ≥ v_threshold, then v = v_reset (``reset="subtract"``: v − v_threshold); ``x`` is
    W·(the pre spikes of one step earlier, and
    ``delay`` steps more). ``edges``: (pre, post, W, delay steps). Returns spikes per node as
    (step, neuron) pairs."""

    def after_spike(node, v):
        return v - node.v_threshold if reset == "subtract" else node.v_reset

    state = {}
    for name in order:
        node = nodes[name]
        size = len(node.v_threshold)
        state[name] = {"v": np.zeros(size), "i": np.zeros(size)}
    history = {name: np.zeros((steps, len(v))) for name, v in inputs.items()}
    for name in order:
        history[name] = np.zeros((steps, len(nodes[name].v_threshold)))
    for t in range(steps):
        for name in order:
            node = nodes[name]
            x = np.zeros(len(node.v_threshold))
            for pre, post, w, delay in edges:
                if post == name and t - 1 - delay >= 0:
                    x += w @ history[pre][t - 1 - delay]
            x = x + (bias or {}).get(name, 0.0)
            s = state[name]
            if isinstance(node, nir.IF):
                s["v"] = s["v"] + dt * node.r * x
                fired = s["v"] >= node.v_threshold
                s["v"] = np.where(fired, after_spike(node, s["v"]), s["v"])
                history[name][t] = fired
                continue
            if isinstance(node, nir.CubaLIF):
                alpha, beta = np.exp(-dt / node.tau_syn), np.exp(-dt / node.tau_mem)
                s["i"] = alpha * s["i"] + (1 - alpha) * node.w_in * x
            else:
                beta = np.exp(-dt / node.tau)
                s["i"] = x
            s["v"] = beta * s["v"] + (1 - beta) * (node.v_leak + node.r * s["i"])
            fired = s["v"] >= node.v_threshold
            s["v"] = np.where(fired, after_spike(node, s["v"]), s["v"])
            history[name][t] = fired
        for name, spikes in inputs.items():
            history[name][t] = [t in spikes.get(k, ()) for k in range(len(history[name][t]))]
    return {name: sorted(zip(*np.nonzero(h))) for name, h in history.items()}


def spikes_of(result, population):
    s = result.spikes[population]
    return sorted(zip(s.times.tolist(), s.ids.tolist()))


def as_pairs(found):
    return [(int(t), int(n)) for t, n in found]


def input_node(size):
    return nir.Input(input_type={"input": np.array([size])})


def test_a_two_layer_lif_network_runs_as_its_discretised_model(services):
    rng = np.random.default_rng(1)
    tau = 0.02
    beta = np.exp(-DT / tau)
    # r = 1/(1 − β): a weight of w adds w to the membrane, so integer weights quantise exactly.
    w1 = rng.integers(-3, 6, size=(8, 4)).astype(float)
    w2 = rng.integers(-2, 5, size=(3, 8)).astype(float)

    def layer(n, th):
        return nir.LIF(
            tau=np.full(n, tau), r=np.full(n, 1 / (1 - beta)), v_leak=np.zeros(n), v_threshold=np.full(n, th)
        )

    nodes = {
        "in": input_node(4),
        "fc1": nir.Linear(weight=w1),
        "lif1": layer(8, 4.5),
        "fc2": nir.Linear(weight=w2),
        "lif2": layer(3, 3.5),
        "out": nir.Output(output_type={"output": np.array([3])}),
    }
    graph = nir.NIRGraph(
        nodes=nodes, edges=[("in", "fc1"), ("fc1", "lif1"), ("lif1", "fc2"), ("fc2", "lif2"), ("lif2", "out")]
    )
    stimulus = {k: sorted(rng.choice(200, size=40, replace=False).tolist()) for k in range(4)}
    imported = s2nir.from_nir(graph, DT, steps=200, stimulus={"in": stimulus})
    assert all(q.exact for q in imported.quantisation.values()), imported.quantisation
    result = s2gate.run(imported.job)
    expected = reference(
        nodes, ["lif1", "lif2"], [("in", "lif1", w1, 0), ("lif1", "lif2", w2, 0)], {"in": stimulus}, 200
    )
    assert len(expected["lif2"]) > 10
    for layer_name in ("lif1", "lif2"):
        assert spikes_of(result, layer_name) == as_pairs(expected[layer_name]), layer_name
    # The board runs it too, bit for bit.
    on_board = services["gateway"].lab().submit(imported.job, target="board").wait(timeout=60).result()
    assert_identical(on_board, result)


def test_a_recurrent_cuba_layer_with_real_weights_quantises_within_its_reported_error(services):
    rng = np.random.default_rng(2)
    n = 6
    w_in = rng.uniform(0.5, 2.0, size=(n, 2))
    w_rec = rng.uniform(-0.6, 0.6, size=(n, n))
    np.fill_diagonal(w_rec, 0)
    cuba = nir.CubaLIF(
        tau_syn=np.full(n, 0.005),
        tau_mem=np.full(n, 0.02),
        r=np.full(n, 40.0),
        v_leak=np.zeros(n),
        v_threshold=np.full(n, 1.0),
        w_in=np.full(n, 2.0),
    )
    nodes = {
        "in": input_node(2),
        "fc": nir.Linear(weight=w_in),
        "rec": nir.Linear(weight=w_rec),
        "cuba": cuba,
        "out": nir.Output(output_type={"output": np.array([n])}),
    }
    edges = [("in", "fc"), ("fc", "cuba"), ("cuba", "rec"), ("rec", "cuba"), ("cuba", "out")]
    graph = nir.NIRGraph(nodes=nodes, edges=edges)
    stimulus = {0: list(range(5, 300, 7)), 1: list(range(9, 300, 11))}
    imported = s2nir.from_nir(graph, DT, steps=300, stimulus={"in": stimulus})
    q = imported.quantisation["cuba"]
    assert not q.exact and 0 < q.worst_error <= 0.5 / 127 + 1e-12, q
    print(
        f"recurrent CubaLIF: weight scale {q.scale:.4g}, worst weight error {100 * q.worst_error:.3f} % of the largest"
    )
    result = s2gate.run(imported.job)
    expected = as_pairs(
        reference(nodes, ["cuba"], [("in", "cuba", w_in, 0), ("cuba", "cuba", w_rec, 0)], {"in": stimulus}, 300)["cuba"]
    )
    got = spikes_of(result, "cuba")
    assert len(expected) > 20
    # Quantisation moves a few spikes by a step at most: counts agree within 5 %, times within one step.
    assert abs(len(got) - len(expected)) <= 0.05 * len(expected), (len(got), len(expected))
    matched = sum(any(abs(t - u) <= 1 and n == m for u, m in expected) for t, n in got)
    assert matched >= 0.95 * len(got), (matched, len(got))
    # The board runs the imported job bit for bit as the twin does.
    assert_identical(services["gateway"].lab().submit(imported.job, target="board").wait(timeout=60).result(), result)


def test_a_delay_line_delays_each_hop_by_its_steps_plus_one(services):
    tau = 0.01
    beta = np.exp(-DT / tau)

    def cell():
        return nir.LIF(
            tau=np.array([tau]), r=np.array([1 / (1 - beta)]), v_leak=np.zeros(1), v_threshold=np.array([0.5])
        )

    nodes = {
        "in": input_node(1),
        "w0": nir.Linear(weight=np.ones((1, 1))),
        "d0": nir.Delay(delay=np.array([3 * DT])),
        "a": cell(),
        "w1": nir.Linear(weight=np.ones((1, 1))),
        "d1": nir.Delay(delay=np.array([5 * DT])),
        "b": cell(),
        "out": nir.Output(output_type={"output": np.array([1])}),
    }
    edges = [("in", "w0"), ("w0", "d0"), ("d0", "a"), ("a", "w1"), ("w1", "d1"), ("d1", "b"), ("b", "out")]
    # A nested graph is flattened: the same line inside a subgraph gives the same job.
    imported = s2nir.from_nir(nir.NIRGraph(nodes=nodes, edges=edges), DT, steps=100, stimulus={"in": {0: [10, 50]}})
    result = s2gate.run(imported.job)
    assert spikes_of(result, "a") == [(14, 0), (54, 0)]
    assert spikes_of(result, "b") == [(20, 0), (60, 0)]
    assert_identical(services["gateway"].lab().submit(imported.job, target="board").wait(timeout=60).result(), result)
    inner = nir.NIRGraph(
        nodes={
            "i": input_node(1),
            "w": nir.Linear(weight=np.ones((1, 1))),
            "d": nir.Delay(delay=np.array([3 * DT])),
            "a": cell(),
            "o": nir.Output(output_type={"output": np.array([1])}),
        },
        edges=[("i", "w"), ("w", "d"), ("d", "a"), ("a", "o")],
    )
    outer = nir.NIRGraph(
        nodes={"in": input_node(1), "sub": inner, "out": nir.Output(output_type={"output": np.array([1])})},
        edges=[("in", "sub"), ("sub", "out")],
    )
    nested = s2gate.run(s2nir.from_nir(outer, DT, steps=100, stimulus={"in": {0: [10, 50]}}).job)
    assert spikes_of(nested, "sub.a") == [(14, 0), (54, 0)]
    with pytest.raises(s2nir.NirError, match="not whole steps"):
        s2nir.from_nir(nir.NIRGraph(nodes={**nodes, "d0": nir.Delay(delay=np.array([2.5 * DT]))}, edges=edges), DT)
    with pytest.raises(s2nir.NirError, match="at most 7"):
        s2nir.from_nir(nir.NIRGraph(nodes={**nodes, "d0": nir.Delay(delay=np.array([9 * DT]))}, edges=edges), DT)


def lif_only_job(seed):
    """A random job of lif populations (equal trace decays), as NIR can carry them."""
    job = random_job(seed)
    for p in job["network"]["populations"]:
        if p["model"] != "spike_source":
            p["model"] = "lif"
            p["params"].pop("alpha_gain", None)
            p["params"]["alpha_inh"] = p["params"]["alpha_exc"]
            p["params"]["beta"] = max(p["params"]["beta"], 0.5)
    for projection in job["network"]["projections"]:
        if projection["receptor"] not in RECEPTORS["lif"]:
            projection["receptor"] = "exc"
        kind, body = next(iter(projection["connector"].items()))
        if kind == "list":  # one delay per projection, as NIR's Delay has
            for synapse in body:
                synapse["delay"] = body[0]["delay"]
    return job


@pytest.mark.parametrize("seed", range(8))
def test_to_nir_then_from_nir_gives_back_the_job_bit_for_bit(tmp_path, seed):
    job = lif_only_job(seed)
    graph = s2nir.to_nir(job, dt=DT)
    nir.write(tmp_path / "job.nir", graph)
    back = s2nir.from_nir(nir.read(tmp_path / "job.nir", type_check=False), DT).job
    assert_identical(s2gate.run(back), s2gate.run(job))
    params = {p["name"]: p.get("params", {}) for p in back["network"]["populations"]}
    for p in job["network"]["populations"]:
        for key, value in p.get("params", {}).items():
            mine = np.float32(np.asarray(value, dtype=np.float64))
            theirs = np.float32(np.asarray(params[p["name"]].get(key, value), dtype=np.float64))
            assert np.array_equal(
                np.broadcast_to(mine, theirs.shape).view(np.uint32), np.broadcast_to(theirs, mine.shape).view(np.uint32)
            ), (p["name"], key)
    assert back["run"] == job["run"] and back["stimulus"] == job["stimulus"]


def test_an_if_node_has_no_leak_and_fires_on_an_exact_threshold_hit():
    # Inputs of 1 onto a threshold of 3: the third input reaches it exactly.
    nodes = {
        "in": input_node(1),
        "fc": nir.Linear(weight=np.array([[1.0]])),
        "if": nir.IF(r=np.full(1, 1 / DT), v_threshold=np.full(1, 3.0), v_reset=np.zeros(1)),
        "out": nir.Output(output_type={"output": np.array([1])}),
    }
    edges = [("in", "fc"), ("fc", "if"), ("if", "out")]
    imported = s2nir.from_nir(
        nir.NIRGraph(nodes=nodes, edges=edges, type_check=False), DT, steps=12, stimulus={"in": {0: [0, 1, 2, 5, 6, 7]}}
    )
    population = next(p for p in imported.job["network"]["populations"] if p["name"] == "if")
    assert population["params"]["beta"] == 1.0
    assert spikes_of(s2gate.run(imported.job), "if") == [(3, 0), (8, 0)]
    back = s2nir.to_nir(imported.job, dt=DT)
    assert isinstance(back.nodes["if"], nir.IF)


def test_a_reset_nir_cannot_carry_is_refused_naming_it():
    job = lif_only_job(0)
    job["network"]["populations"][1].setdefault("params", {})["reset"] = "subtract"
    with pytest.raises(s2nir.NirError, match="resets by 'subtract'"):
        s2nir.to_nir(job, dt=DT)


BRAILLE = os.path.join(os.path.dirname(__file__), "data", "braille_noDelay_noBias_subtract.nir")


def test_the_nir_papers_braille_rnn_imports_with_subtractive_reset_and_runs_as_trained(services):
    """The NIR paper's Braille reader (12 taxels → 40 recurrent CubaLIF → 7 letters, trained in
    snnTorch with reset by subtraction, dt = 0.1 ms; data/README.md) under reset="subtract" runs as
    its discretised model with subtraction; NIR's own reset to v_reset would run another network."""
    graph = nir.read(BRAILLE)
    rng = np.random.default_rng(3)
    stimulus = {k: sorted(rng.choice(256, size=int(rng.integers(4, 20)), replace=False).tolist()) for k in range(12)}
    imported = s2nir.from_nir(graph, 1e-4, steps=256, stimulus={"input": stimulus}, reset="subtract")
    spiking = [p for p in imported.job["network"]["populations"] if p["model"] == "lif"]
    assert [p["name"] for p in spiking] == ["lif1.lif", "lif2"]
    assert all(p["params"]["reset"] == "subtract" for p in spiking)
    result = s2gate.run(imported.job)
    nodes = graph.nodes
    edges = [
        ("input", "lif1.lif", nodes["fc1"].weight, 0),
        ("lif1.lif", "lif1.lif", nodes["lif1.w_rec"].weight, 0),
        ("lif1.lif", "lif2", nodes["fc2"].weight, 0),
    ]
    expected = reference(nodes, ["lif1.lif", "lif2"], edges, {"input": stimulus}, 256, dt=1e-4, reset="subtract")
    hidden, wrong_reset = (
        spikes_of(result, "lif1.lif"),
        reference(nodes, ["lif1.lif"], edges[:2], {"input": stimulus}, 256, dt=1e-4)["lif1.lif"],
    )
    want = as_pairs(expected["lif1.lif"])
    assert len(want) > 50
    # Quantised weights move a few spikes by a step: counts within 5 %, times within one step.
    assert abs(len(hidden) - len(want)) <= 0.05 * len(want), (len(hidden), len(want))
    matched = sum(any(abs(t - u) <= 1 and n == m for u, m in want) for t, n in hidden)
    assert matched >= 0.9 * len(hidden), (matched, len(hidden))
    assert abs(len(wrong_reset) - len(want)) > 0.1 * len(want), "reset to v_reset is another network"
    print(
        f"Braille RNN, reset by subtraction: {len(hidden)} hidden spikes against {len(want)} in float64; "
        f"{len(wrong_reset)} with NIR's reset to v_reset"
    )
    assert_identical(services["gateway"].lab().submit(imported.job, target="board").wait(timeout=60).result(), result)
    # Per node: only lif2 resets to zero; the others keep NIR's reset.
    per_node = s2nir.from_nir(graph, 1e-4, steps=8, reset={"lif2": "zero"}).job["network"]["populations"]
    assert [p.get("params", {}).get("reset") for p in per_node if p["model"] == "lif"] == [None, "zero"]


def test_a_reset_mode_or_node_the_import_does_not_know_is_refused_naming_it():
    graph = nir.read(BRAILLE)
    with pytest.raises(s2nir.NirError, match="reset 'sideways' is none of v_reset, subtract, zero") as error:
        s2nir.from_nir(graph, 1e-4, reset="sideways")
    assert error.value.field == "reset"
    with pytest.raises(s2nir.NirError, match="reset for 'fc1', which is not a neuron node"):
        s2nir.from_nir(graph, 1e-4, reset={"fc1": "subtract"})


def test_what_nir_cannot_carry_is_refused_naming_it():
    seq = s2gate.seqgen.design(nodes=8, steps=100)
    with pytest.raises(s2nir.NirError, match="multiplicative") as raised:
        s2nir.to_nir(seq.job)
    first_gain = next(p["name"] for p in seq.job["network"]["populations"] if p["model"] in ("lif_gain", "lif_gated"))
    assert raised.value.field == first_gain
    conv = nir.NIRGraph(
        nodes={
            "in": input_node(4),
            "conv": nir.Conv1d(
                input_shape=4, weight=np.ones((1, 1, 2)), stride=1, padding=0, dilation=1, groups=1, bias=np.zeros(1)
            ),
            "out": nir.Output(output_type={"output": np.array([3])}),
        },
        edges=[("in", "conv"), ("conv", "out")],
        type_check=False,
    )
    conv.nodes["lif"] = nir.LIF(tau=np.ones(3), r=np.ones(3), v_leak=np.zeros(3), v_threshold=np.ones(3))
    conv.edges.append(("conv", "lif"))
    with pytest.raises(s2nir.NirError, match="'conv' is a Conv1d") as raised:
        s2nir.from_nir(conv, DT)
    assert raised.value.field == "conv"
    with pytest.raises(s2nir.NirError, match="dt must be"):
        s2nir.from_nir(conv, 0.0)
    # A hostile size is refused before any matrix is made.
    huge = nir.NIRGraph(
        nodes={
            "in": input_node(10**7),
            "lif": nir.LIF(tau=np.ones(3), r=np.ones(3), v_leak=np.zeros(3), v_threshold=np.ones(3)),
        },
        edges=[("in", "lif")],
        type_check=False,
    )
    with pytest.raises(s2nir.NirError, match="over the 4096") as raised:
        s2nir.from_nir(huge, DT)
    assert raised.value.field == "in"


def test_s2_nir_imports_a_file_through_the_python_package(tmp_path):
    job = lif_only_job(3)
    nir.write(tmp_path / "net.nir", s2nir.to_nir(job, dt=DT))
    env = {**os.environ, "S2_PYTHON": sys.executable}
    out = subprocess.run(
        [
            str(binary("s2")),
            "nir",
            "import",
            str(tmp_path / "net.nir"),
            "--dt",
            str(DT),
            "--out",
            str(tmp_path / "job.json"),
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert "weight scale" in out.stderr
    assert_identical(s2gate.run(json.loads((tmp_path / "job.json").read_text())), s2gate.run(job))
    bad = subprocess.run(
        [str(binary("s2")), "nir", "import", str(tmp_path / "net.nir"), "--dt", "0"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and "dt must be" in bad.stderr
    missing = subprocess.run(
        [str(binary("s2")), "nir", "import", "x.nir", "--dt", "1e-3"],
        env={**os.environ, "S2_PYTHON": "/nonexistent/python"},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert missing.returncode != 0 and "S2_PYTHON" in missing.stderr


def test_affine_bias_scale_and_if_nodes_follow_their_formulas():
    tau = 0.02
    beta = np.exp(-DT / tau)
    w = np.array([[2.0, 0.0], [0.0, 3.0], [1.0, 1.0]])
    b = np.array([0.5, 0.0, 0.2])
    s = np.array([1.0, 2.0, 2.0])
    lif = nir.LIF(tau=np.full(3, tau), r=np.full(3, 1 / (1 - beta)), v_leak=np.zeros(3), v_threshold=np.full(3, 4.5))
    integrate = nir.IF(r=np.full(2, 1 / DT), v_threshold=np.full(2, 2.5))
    nodes = {
        "in": input_node(2),
        "affine": nir.Affine(weight=w, bias=b),
        "scale": nir.Scale(scale=s),
        "lif": lif,
        "fc": nir.Linear(weight=np.array([[1.0, 0.0], [0.0, 2.0]])),
        "if": integrate,
        "out": nir.Output(output_type={"output": np.array([3])}),
    }
    edges = [("in", "affine"), ("affine", "scale"), ("scale", "lif"), ("in", "fc"), ("fc", "if"), ("lif", "out")]
    stimulus = {0: list(range(3, 150, 4)), 1: list(range(5, 150, 9))}
    imported = s2nir.from_nir(
        nir.NIRGraph(nodes=nodes, edges=edges, type_check=False), DT, steps=150, stimulus={"in": stimulus}
    )
    assert all(q.exact for q in imported.quantisation.values()), imported.quantisation
    result = s2gate.run(imported.job)
    expected = reference(
        {"lif": lif, "if": integrate},
        ["lif", "if"],
        [("in", "lif", s[:, None] * w, 0), ("in", "if", np.array([[1.0, 0.0], [0.0, 2.0]]), 0)],
        {"in": stimulus},
        150,
        bias={"lif": s * b},
    )
    for name in ("lif", "if"):
        assert len(expected[name]) > 5
        assert spikes_of(result, name) == as_pairs(expected[name]), name


def test_per_element_delays_cross_a_matrix_when_each_synapse_has_one_route():
    cell = nir.LIF(tau=np.full(2, 0.01), r=np.full(2, 1.0), v_leak=np.zeros(2), v_threshold=np.full(2, 0.01))
    nodes = {
        "in": input_node(2),
        "delay": nir.Delay(delay=np.array([1 * DT, 3 * DT])),
        "fc": nir.Linear(weight=np.eye(2)),
        "lif": cell,
    }
    imported = s2nir.from_nir(
        nir.NIRGraph(nodes=nodes, edges=[("in", "delay"), ("delay", "fc"), ("fc", "lif")], type_check=False), DT
    )
    synapses = imported.job["network"]["projections"][0]["connector"]["list"]
    assert sorted((x["pre"], x["delay"]) for x in synapses) == [(0, 1), (1, 3)]
    # Each pre element reaches each post element by one route through a full matrix too.
    full = {**nodes, "fc": nir.Linear(weight=np.ones((2, 2)))}
    crossed = s2nir.from_nir(
        nir.NIRGraph(nodes=full, edges=[("in", "delay"), ("delay", "fc"), ("fc", "lif")], type_check=False), DT
    )
    assert sorted({(x["pre"], x["delay"]) for x in crossed.job["network"]["projections"][0]["connector"]["list"]}) == [
        (0, 1),
        (1, 3),
    ]
    # One input fanned out, delayed by 1 and 3, and summed again: its synapse would need both.
    one = nir.LIF(tau=np.full(1, 0.01), r=np.ones(1), v_leak=np.zeros(1), v_threshold=np.ones(1))
    forked = {
        "in": input_node(1),
        "fan": nir.Linear(weight=np.ones((2, 1))),
        "delay": nir.Delay(delay=np.array([1 * DT, 3 * DT])),
        "sum": nir.Linear(weight=np.ones((1, 2))),
        "lif": one,
    }
    with pytest.raises(s2nir.NirError, match="several delays") as raised:
        s2nir.from_nir(
            nir.NIRGraph(
                nodes=forked,
                edges=[("in", "fan"), ("fan", "delay"), ("delay", "sum"), ("sum", "lif")],
                type_check=False,
            ),
            DT,
        )
    assert raised.value.field == "sum"
    bad = {**nodes, "lif": nir.LIF(tau=np.full(2, -1.0), r=np.ones(2), v_leak=np.zeros(2), v_threshold=np.ones(2))}
    with pytest.raises(s2nir.NirError, match="tau must be finite and ≥ 0"):
        s2nir.from_nir(
            nir.NIRGraph(nodes=bad, edges=[("in", "delay"), ("delay", "fc"), ("fc", "lif")], type_check=False), DT
        )


def test_forward_euler_and_truncated_weights_are_the_imports_options():
    nodes = {
        "in": input_node(2),
        "fc": nir.Linear(weight=np.array([[1.0, 0.37]])),
        "lif": nir.LIF(tau=np.full(1, 0.02), r=np.full(1, 1.0), v_leak=np.zeros(1), v_threshold=np.full(1, 0.5)),
        "out": nir.Output(output_type={"output": np.array([1])}),
    }
    graph = nir.NIRGraph(nodes=nodes, edges=[("in", "fc"), ("fc", "lif"), ("lif", "out")], type_check=False)
    default = s2nir.from_nir(graph, DT, steps=10)
    forward = s2nir.from_nir(graph, DT, steps=10, integrator="forward", weights="truncate")

    def beta(imported):
        return next(p for p in imported.job["network"]["populations"] if p["name"] == "lif")["params"]["beta"]

    assert beta(default) == float(np.float32(np.exp(-DT / 0.02)))
    assert beta(forward) == float(np.float32(1 - DT / 0.02))

    # Scaled so that 1 is 127: 0.37 is 46.99, rounded 47, toward zero 46.
    def weights(imported):
        return sorted(
            s["weight"] for p in imported.job["network"]["projections"] for s in p["connector"].get("list", [])
        )

    assert weights(default) == [47, 127] and weights(forward) == [46, 127]
    with pytest.raises(s2nir.NirError, match="integrator 'backward' is none of exponential, forward") as error:
        s2nir.from_nir(graph, DT, integrator="backward")
    assert error.value.field == "integrator"
    with pytest.raises(s2nir.NirError, match="weights 'floor' is none of round, truncate"):
        s2nir.from_nir(graph, DT, weights="floor")
    with pytest.raises(s2nir.NirError, match="tau below dt"):
        s2nir.from_nir(graph, 0.05, integrator="forward")
