"""NIR (the Neuromorphic Intermediate Representation) to and from s2gate jobs
(``pip install s2gate[nir]``). Every choice and its formula is in ``docs/NIR.md``.

>>> job = s2gate.nir.from_nir(nir.read("model.nir"), dt=1e-3, steps=1000, stimulus={"input": {0: [5, 9]}})
>>> graph = s2gate.nir.to_nir(job, dt=1e-3)

Command line: ``python -m s2gate.nir import FILE.nir --dt 1e-3 --steps 1000 --out job.json``
(also ``s2 nir import …``).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from .errors import S2Error
from .spec import FORMAT, JobLike, binary32_param, job_dict

#: The most synapses an imported graph may expand to (a dense 3162 × 3162 layer): checked before
#: any matrix is expanded into synapses.
MAX_SYNAPSES = 10_000_000

#: The largest node an import takes: the folding works on dense matrices (4096² float64 is
#: 128 MiB), checked before any is made.
MAX_NODE_SIZE = 4096

#: Most steps through the graph's synaptic nodes an import takes (a graph of many parallel
#: routes multiplies them).
MAX_ROUTES = 100_000

#: Delays a synapse can take on the chip, in steps beyond the one-step latency of every edge.
MAX_DELAY = 7

#: An `IF` neuron's membrane "decay": none (MODEL.md allows beta 1, so exact threshold hits fire).
IF_BETA = 1.0

#: A `LI` neuron's threshold: never reached, so it never spikes (its voltage is its output).
NEVER = float(np.finfo(np.float32).max)


#: What a spike may do to the membrane (MODEL.md section 4, step 6).
RESETS = ("v_reset", "subtract", "zero")
#: How time constants become decays, and scaled weights integers.
INTEGRATORS = ("exponential", "forward")
ROUNDINGS = ("round", "truncate")


class NirError(S2Error):
    """A graph (or a job) that cannot be carried across; ``field`` names the node."""

    code = "nir"


def _nir():
    try:
        import nir
    except ImportError as error:  # pragma: no cover - only without the extra
        raise ImportError("NIR needs the nir package: pip install 's2gate[nir]'") from error
    return nir


def _array(value: Any) -> np.ndarray:
    return np.atleast_1d(np.asarray(value, dtype=np.float64))


@dataclass
class Quantisation:
    """How one population's incoming weights became int8: ``scale`` (the membrane's units per
    NIR unit: its theta is ``scale · v_threshold``) and the worst error of a weight, relative to
    the largest weight, after rounding."""

    population: str
    scale: float
    worst_error: float
    exact: bool


@dataclass
class Imported:
    """An imported graph: ``job`` (its JSON object, ready to run) and, per neuron population,
    its :class:`Quantisation`."""

    job: dict
    quantisation: Dict[str, Quantisation] = field(default_factory=dict)


@dataclass
class _Neurons:
    """A neuron node on our model's terms, before its weights' scale is known."""

    name: str
    size: int
    beta: np.ndarray  # membrane decay per step
    alpha: np.ndarray  # synaptic decay per step (0: no synaptic trace)
    gain: np.ndarray  # what one unit of input adds to the membrane, per post neuron
    bias_gain: np.ndarray  # what a constant input of one adds to the membrane per step, at steady state
    threshold: np.ndarray
    v_leak_drive: np.ndarray  # (1 - beta)·v_leak: a constant drive
    v_reset: np.ndarray
    spiking: bool = True


def _neurons(name: str, node: Any, dt: float, integrator: str = "exponential") -> _Neurons:
    nir = _nir()

    def exp_decay(field_name: str) -> np.ndarray:
        # exp(−dt/τ) (forward Euler: 1 − dt/τ), and 0 for τ = 0 (no memory: what to_nir writes
        # for a decay of 0).
        tau = _array(getattr(node, field_name))
        if not np.all(np.isfinite(tau)) or np.any(tau < 0):
            raise NirError(f"node {name!r}: {field_name} must be finite and ≥ 0", field=name)
        safe = np.where(tau > 0, tau, 1.0)
        if integrator == "forward":
            if np.any((tau > 0) & (tau < dt)):
                raise NirError(
                    f"node {name!r}: {field_name} below dt: forward Euler's decay 1 − dt/τ would be negative",
                    field=name,
                )
            return np.where(tau > 0, 1 - dt / safe, 0.0)
        return np.where(tau > 0, np.exp(-dt / safe), 0.0)

    def finite(field_name: str) -> np.ndarray:
        values = _array(getattr(node, field_name))
        if not np.all(np.isfinite(values)):
            raise NirError(f"node {name!r}: {field_name} must be finite", field=name)
        return values

    if isinstance(node, (nir.CubaLIF, nir.CubaLI)):
        beta, alpha = exp_decay("tau_mem"), exp_decay("tau_syn")
        r, w_in = finite("r"), finite("w_in")
        spiking = isinstance(node, nir.CubaLIF)
        # Exponential Euler: the synaptic trace takes (1 − α)·w_in of each input, the membrane
        # (1 − β)·r of the trace; a constant input b holds the trace at w_in·b.
        gain = (1 - beta) * r * (1 - alpha) * w_in
        bias_gain = (1 - beta) * r * w_in
    elif isinstance(node, (nir.LIF, nir.LI)):
        beta, alpha = exp_decay("tau"), None
        r = finite("r")
        spiking = isinstance(node, nir.LIF)
        gain = bias_gain = (1 - beta) * r
    elif isinstance(node, nir.IF):
        r = finite("r")
        beta, alpha, spiking = np.full_like(r, IF_BETA), None, True
        # dv/dt = r·I with I held over the step: dt·r per unit of input.
        gain = bias_gain = dt * r
    else:
        raise NirError(f"node {name!r} is a {type(node).__name__}, which s2gate cannot run", field=name)
    alpha = np.zeros_like(beta) if alpha is None else alpha
    threshold = finite("v_threshold") if spiking else np.full_like(beta, NEVER)
    v_reset = finite("v_reset") if spiking else np.zeros_like(beta)
    v_leak = np.zeros_like(beta) if isinstance(node, nir.IF) else finite("v_leak")
    return _Neurons(name, beta.size, beta, alpha, gain, bias_gain, threshold, (1 - beta) * v_leak, v_reset, spiking)


def _flatten(graph: Any, prefix: str = "") -> Tuple[Dict[str, Any], List[Tuple[str, str]]]:
    """Nested graphs inlined: their Input and Output nodes stay as pass-through nodes."""
    nir = _nir()
    nodes: Dict[str, Any] = {}
    edges: List[Tuple[str, str]] = []
    for name, node in graph.nodes.items():
        if isinstance(node, nir.NIRGraph):
            inner_nodes, inner_edges = _flatten(node, f"{prefix}{name}.")
            nodes.update(inner_nodes)
            edges.extend(inner_edges)
        else:
            nodes[prefix + name] = node
    subgraphs = {name for name, node in graph.nodes.items() if isinstance(node, nir.NIRGraph)}

    def endpoint(name: str, incoming: bool) -> List[str]:
        # An edge to (from) a subgraph goes to its Input (from its Output) nodes.
        if "." in name and name.split(".", 1)[0] in subgraphs:
            return [prefix + name]
        if name in subgraphs:
            inner = graph.nodes[name]
            kind = nir.Input if incoming else nir.Output
            return [f"{prefix}{name}.{n}" for n, v in inner.nodes.items() if isinstance(v, kind)]
        return [prefix + name]

    for source, target in graph.edges:
        for s in endpoint(source, incoming=False):
            for t in endpoint(target, incoming=True):
                edges.append((s, t))
    return nodes, edges


@dataclass
class _Path:
    """A signal path from a population (a neuron node or an Input) to a neuron node through
    synaptic nodes: its matrix (post × pre), delays in steps (post × pre) and constant input."""

    weight: np.ndarray
    delay: np.ndarray
    bias: np.ndarray
    #: The channel the weights go to when a `Linear` of ``to_nir`` says (its metadata): a job's
    #: negative excitatory weights stay excitatory, so the traces round the same way.
    receptor: Optional[str] = None


def _paths(nodes: Dict[str, Any], edges: List[Tuple[str, str]], is_population, dt: float):
    """Every path between populations, synaptic nodes folded in order."""
    nir = _nir()
    successors: Dict[str, List[str]] = {}
    for source, target in edges:
        successors.setdefault(source, []).append(target)
    found: List[Tuple[str, str, _Path]] = []
    visits = [0]

    def walk(origin: str, at: str, path: _Path, depth: int) -> None:
        if depth > len(nodes):
            raise NirError(f"a loop of synaptic nodes without a neuron, through {at!r}", field=at)
        for target in successors.get(at, []):
            node = nodes[target]
            visits[0] += 1
            if visits[0] > MAX_ROUTES:
                raise NirError(f"the graph has over {MAX_ROUTES} routes between its populations", field=target)
            if is_population(target):
                size = _size(node)
                if path.weight.shape[0] != size:
                    raise NirError(
                        f"node {target!r}: {size} neurons fed a signal of {path.weight.shape[0]}", field=target
                    )
                found.append((origin, target, path))
                continue
            try:
                step(origin, target, node, path, depth)
            except ValueError as error:  # a shape numpy cannot broadcast, a bad array
                raise NirError(f"node {target!r}: {error}", field=target) from None

    def step(origin: str, target: str, node: Any, path: _Path, depth: int) -> None:
        """Fold one synaptic node into the path and walk on."""
        n_out = path.weight.shape[0]
        if isinstance(node, (nir.Linear, nir.Affine)):
            w = np.atleast_2d(np.asarray(node.weight, dtype=np.float64))
            if w.shape[1] != n_out:
                raise NirError(f"node {target!r}: a {w.shape} weight after a signal of {n_out}", field=target)
            bias = w @ path.bias + (_array(node.bias) if isinstance(node, nir.Affine) else 0.0)
            weight = w @ path.weight
            delay = _mix_delays(w, path, target)
            receptor = (node.metadata or {}).get("s2gate_receptor") if path.receptor is None else None
            walk(origin, target, _Path(weight, delay, np.broadcast_to(bias, (w.shape[0],)).copy(), receptor), depth + 1)
        elif isinstance(node, nir.Scale):
            s = np.broadcast_to(_array(node.scale), (n_out,))
            walk(origin, target, _Path(path.weight * s[:, None], path.delay, path.bias * s, path.receptor), depth + 1)
        elif isinstance(node, nir.Delay):
            steps = np.broadcast_to(_array(node.delay), (n_out,)) / dt
            whole = np.rint(steps)
            if np.any(np.abs(steps - whole) > 1e-6) or np.any(whole < 0):
                raise NirError(f"node {target!r}: delays {node.delay} are not whole steps of dt={dt}", field=target)
            walk(origin, target, _Path(path.weight, path.delay + whole[:, None], path.bias, path.receptor), depth + 1)
        elif isinstance(node, nir.Output):
            return
        else:
            raise NirError(f"node {target!r} is a {type(node).__name__}, which s2gate cannot run", field=target)

    for name, node in nodes.items():
        _check_node(name, node, is_population(name))
    for name in nodes:
        if is_population(name):
            size = _size(nodes[name])
            walk(name, name, _Path(np.eye(size), np.zeros((size, size)), np.zeros(size)), 0)
    return found


def _check_node(name: str, node: Any, population: bool) -> None:
    """Every width at most MAX_NODE_SIZE, every array finite: before any matrix is made."""
    nir = _nir()
    arrays = {
        nir.Linear: ("weight",),
        nir.Affine: ("weight", "bias"),
        nir.Scale: ("scale",),
        nir.Delay: ("delay",),
    }
    widths = [_size(node)] if population or isinstance(node, (nir.Input, nir.Output)) else []
    for kind, fields in arrays.items():
        if isinstance(node, kind):
            for field_name in fields:
                values = np.asarray(getattr(node, field_name), dtype=np.float64)
                widths.extend(values.shape)
                if not np.all(np.isfinite(values)):
                    raise NirError(f"node {name!r}: {field_name} must be finite", field=name)
    if any(w > MAX_NODE_SIZE for w in widths):
        raise NirError(f"node {name!r} is {max(widths)} wide, over the {MAX_NODE_SIZE} an import takes", field=name)


def _mix_delays(w: np.ndarray, path: "_Path", node: str) -> np.ndarray:
    """Delays through a matrix: the synapse from pre element i to post element j keeps the delay
    of the routes by which i reaches j (through the elements k with w[j, k] ≠ 0 and a route
    i → k), which must be one."""
    out = np.zeros((w.shape[0], path.delay.shape[1]))
    if not np.any(path.delay):
        return out
    nonzero = w != 0
    for i in range(path.delay.shape[1]):
        used = nonzero & (path.weight[:, i] != 0)[None, :]
        routes = np.broadcast_to(path.delay[:, i], used.shape)
        low = np.where(used, routes, np.inf).min(axis=1)
        high = np.where(used, routes, -np.inf).max(axis=1)
        reached = used.any(axis=1)
        if np.any(reached & (low != high)):
            j = int(np.argmax(reached & (low != high)))
            raise NirError(
                f"node {node!r}: the synapse from element {i} to {j} would need several delays "
                f"({low[j]:.0f} and {high[j]:.0f} steps)",
                field=node,
            )
        out[:, i] = np.where(reached, low, 0.0)
    return out


def _size(node: Any) -> int:
    """Elements of a node's signal: an Input's input, any other node's output (NIR's nodes
    set their types as they are made)."""
    types = node.input_type if isinstance(node, _nir().Input) else node.output_type
    return int(np.prod(next(iter(types.values()))))


def from_nir(
    graph: Any,
    dt: float,
    steps: Optional[int] = None,
    stimulus: Optional[Mapping[str, Mapping[int, Iterable[int]]]] = None,
    batch_steps: Optional[int] = None,
    name: Optional[str] = None,
    record_voltages: bool = False,
    reset: Union[str, Mapping[str, str]] = "v_reset",
    integrator: str = "exponential",
    weights: str = "round",
) -> Imported:
    """A NIR graph as a job stepped every ``dt`` seconds: ``Input`` nodes become spike sources
    (``stimulus`` gives their spike steps, ``{input_name: {neuron: [steps]}}``), ``LIF``,
    ``CubaLIF``, ``IF``, ``LI`` and ``CubaLI`` nodes become ``lif`` populations, and the
    ``Linear``, ``Affine``, ``Scale`` and ``Delay`` nodes between them become int8 projections
    (one scale per population, reported). Nested graphs are flattened. Other nodes are refused
    naming them. A graph made by :func:`to_nir` brings back from its metadata what NIR has no
    place for (refractory periods, initial voltages, the run, the stimulus) unless given here;
    otherwise ``steps`` is 1000 and ``batch_steps`` 100.

    ``reset`` is what a spike does to the membrane, which a NIR graph cannot say: ``"v_reset"``
    (NIR's nodes' own semantics, the default), ``"subtract"`` (the threshold is subtracted: a graph
    trained with subtractive reset, snnTorch's ``reset_mechanism="subtract"``, py-spinnaker2's
    ``s2_nir`` default) or ``"zero"``; one mode for every neuron node, or ``{node: mode}`` for
    some (the others ``"v_reset"``).

    ``integrator`` turns time constants into decays: ``"exponential"`` (``e^(−dt/τ)``, the
    default) or ``"forward"`` (forward Euler, ``1 − dt/τ``, as snnTorch's exports are trained);
    ``weights`` makes scaled weights integers by ``"round"`` (to nearest, the default) or
    ``"truncate"`` (toward zero, as py-spinnaker2 and the chip do)."""
    nir = _nir()
    if not dt > 0:
        raise NirError(f"dt must be a positive number of seconds, not {dt}", field="dt")
    for option, value, choices in (("integrator", integrator, INTEGRATORS), ("weights", weights, ROUNDINGS)):
        if value not in choices:
            raise NirError(f"{option} {value!r} is none of {', '.join(choices)}", field=option)
    resets = dict(reset) if isinstance(reset, Mapping) else None
    for mode in [reset] if resets is None else resets.values():
        if mode not in RESETS:
            raise NirError(f"reset {mode!r} is none of {', '.join(RESETS)}", field="reset")
    nodes, edges = _flatten(graph)
    stored = graph.metadata.get("s2gate") if isinstance(graph.metadata, dict) else None
    try:
        stored = json.loads(stored) if isinstance(stored, str) else {}
    except ValueError as error:
        raise NirError(f"the graph's s2gate metadata is not JSON: {error}", field="metadata") from None
    run = stored.get("run", {})
    steps = steps if steps is not None else run.get("steps", 1000)
    batch_steps = batch_steps if batch_steps is not None else run.get("batch_steps", 100)
    name = name if name is not None else stored.get("name", "")
    neurons: Dict[str, _Neurons] = {}
    inputs: Dict[str, int] = {}
    for node_name, node in nodes.items():
        fed = any(t == node_name for _, t in edges)
        feeds = any(s == node_name for s, _ in edges)
        if isinstance(node, (nir.Input, nir.Output)) and (fed if isinstance(node, nir.Input) else feeds):
            # A nested graph's Input (fed from outside) or Output (feeding on): a pass-through.
            nodes[node_name] = nir.Scale(np.ones(_size(node)))
        elif isinstance(node, nir.Input):
            inputs[node_name] = _size(node)
        elif isinstance(node, (nir.LIF, nir.CubaLIF, nir.IF, nir.LI, nir.CubaLI)):
            if isinstance(node, (nir.LI, nir.CubaLI)) and any(
                s == node_name and not isinstance(nodes[t], nir.Output) for s, t in edges
            ):
                raise NirError(
                    f"node {node_name!r} is a {type(node).__name__}: it never spikes, so it cannot drive other nodes",
                    field=node_name,
                )
            neurons[node_name] = _neurons(node_name, node, dt, integrator)
    for node_name in resets or {}:
        if node_name not in neurons:
            raise NirError(
                f"reset for {node_name!r}, which is not a neuron node of the graph (neuron nodes: {sorted(neurons)})",
                field="reset",
            )
    paths = _paths(nodes, edges, lambda n: n in neurons or n in inputs, dt)
    synapses = sum(int(np.count_nonzero(p.weight)) for _, _, p in paths)
    if synapses > MAX_SYNAPSES:
        raise NirError(
            f"the graph expands to {synapses} synapses, over the {MAX_SYNAPSES} an import may make", field="graph"
        )

    populations: List[dict] = []
    for input_name, size in inputs.items():
        populations.append({"name": input_name, "size": size, "model": "spike_source", "record": {"spikes": True}})
    quantisation: Dict[str, Quantisation] = {}
    projections: List[dict] = []
    for post_name, cell in neurons.items():
        incoming = [(pre, path) for pre, post, path in paths if post == post_name]
        folded = [cell.gain[:, None] * path.weight for _, path in incoming]
        largest = max((float(np.max(np.abs(f))) for f in folded if f.size), default=0.0)
        integral = all(np.allclose(f, np.rint(f), rtol=0, atol=1e-9 * max(largest, 1)) for f in folded)
        # Whole weights stay as they are (one past int8 is several synapses, up to 8 of them);
        # others are scaled so that the largest is 127.
        exact = integral and largest <= 8 * 127
        scale = 1.0 if exact or largest == 0 else 127.0 / largest
        worst = 0.0
        for (pre, path), f in zip(incoming, folded):
            quantised = np.rint(f * scale) if weights == "round" else np.trunc(f * scale)
            if largest > 0:
                worst = max(worst, float(np.max(np.abs(quantised - f * scale))) / (largest * scale))
            delays = path.delay
            if np.any(delays > MAX_DELAY):
                raise NirError(
                    f"a delay of {int(delays.max())} steps from {pre!r} to {post_name!r}: at most {MAX_DELAY}",
                    field=post_name,
                )
            if path.receptor in ("exc", "inh"):
                # One channel, as the job had it (inhibitory weights are written negated).
                channels = [(path.receptor, quantised if path.receptor == "exc" else -quantised)]
            else:
                channels = [
                    ("exc", np.where(quantised > 0, quantised, 0)),
                    ("inh", np.where(quantised < 0, -quantised, 0)),
                ]
            for receptor, chosen in channels:
                if np.any(chosen):
                    projections.append(
                        {"pre": pre, "post": post_name, "receptor": receptor, "connector": _connector(chosen, delays)}
                    )
        quantisation[post_name] = Quantisation(post_name, scale, worst, exact)
        bias = cell.v_leak_drive + sum((cell.bias_gain * path.bias for _, path in incoming), np.zeros(cell.size))
        threshold = cell.threshold * scale if cell.spiking else cell.threshold
        params = {
            "theta": binary32_param(threshold),
            "beta": binary32_param(cell.beta),
            "alpha_exc": binary32_param(cell.alpha),
            "alpha_inh": binary32_param(cell.alpha),
            "bias": binary32_param(bias * scale),
            "v_reset": binary32_param(cell.v_reset * scale),
        }
        mode = reset if resets is None else resets.get(post_name, "v_reset")
        if mode != "v_reset" and cell.spiking:
            params["reset"] = mode
        record: Dict[str, Any] = {"spikes": cell.spiking}
        if record_voltages or not cell.spiking:
            record["voltages"] = "all"
        populations.append({"name": post_name, "size": cell.size, "model": "lif", "params": params, "record": record})
    populations = _restore(populations, stored.get("populations", {}))
    if "order" in stored:
        # A job's own order of populations (and without the Input nodes NIR's type inference
        # puts before a population that nothing drives).
        by_name = {p["name"]: p for p in populations}
        populations = [by_name[n] for n in stored["order"] if n in by_name]
        kept = set(stored["order"])
        projections = [p for p in projections if p["pre"] in kept]
    for p in stimulus or {}:
        if p not in inputs:
            raise NirError(
                f"stimulus for {p!r}, which is not an Input node of the graph (inputs: {sorted(inputs)})", field=p
            )
    if stimulus is None:
        stim = stored.get("stimulus", [])
    else:
        stim = [
            {
                "population": p,
                "generators": [
                    {"times": [{"neuron": int(n), "steps": [int(t) for t in when]} for n, when in spikes.items()]}
                ],
            }
            for p, spikes in stimulus.items()
        ]
    job = {
        "format": FORMAT,
        "name": name,
        "network": {"populations": populations, "projections": projections},
        "stimulus": stim,
        "run": {"steps": int(steps), "batch_steps": int(batch_steps)},
    }
    return Imported(job, quantisation)


def _restore(populations: List[dict], extra: Mapping[str, Any]) -> List[dict]:
    """Parameters NIR has no place for, carried in the graph's metadata by :func:`to_nir`."""
    for population in populations:
        for key, value in extra.get(population["name"], {}).items():
            if key == "record":
                population["record"] = value
            else:
                population.setdefault("params", {})[key] = value
    return populations


def _connector(weights: np.ndarray, delays: np.ndarray) -> dict:
    """The simplest connector that makes exactly these synapses (post × pre, zeros absent)."""
    post, pre = weights.shape
    present = weights != 0
    values = weights[present]
    delay_values = delays[present]
    if (
        values.size
        and np.all(values == values[0])
        and np.all(delay_values == delay_values[0])
        and -128 <= values[0] <= 127
    ):
        w, d = int(values[0]), int(delay_values[0])
        if pre == post and np.array_equal(present, np.eye(pre, dtype=bool)):
            return {"one_to_one": {"weight": w, "delay": d}}
        off_diagonal = ~np.eye(post, pre, dtype=bool)
        if np.array_equal(present, np.ones_like(present)):
            return {"all_to_all": {"weight": w, "delay": d, "allow_self": True}}
        if np.array_equal(present, off_diagonal):
            return {"all_to_all": {"weight": w, "delay": d, "allow_self": False}}
    rows, cols = np.nonzero(present)
    synapses = []
    for j, i in sorted(zip(rows, cols), key=lambda ji: (ji[1], ji[0])):
        # A weight past int8 is several synapses: duplicates add up (MODEL.md, section 5).
        weight = int(weights[j, i])
        while weight:
            part = max(-128, min(127, weight))
            synapses.append({"pre": int(i), "post": int(j), "weight": part, "delay": int(delays[j, i])})
            weight -= part
    return {"list": synapses}


def _matrix(projection: dict, pre: int, post: int) -> Tuple[np.ndarray, np.ndarray]:
    """A projection's synapses as (weight, delay) matrices, post × pre."""
    weight, delay = np.zeros((post, pre)), np.zeros((post, pre))
    kind, body = next(iter(projection["connector"].items()))
    if kind == "one_to_one":
        for i in range(pre):
            weight[i, i] += body["weight"]
            delay[i, i] = body.get("delay", 0)
    elif kind == "all_to_all":
        weight += body["weight"]
        delay += body.get("delay", 0)
        if not body.get("allow_self", False):
            np.fill_diagonal(weight, 0) if pre == post else [
                weight.__setitem__((k, k), 0) for k in range(min(pre, post))
            ]
    elif kind == "ring_shift":
        for i in range(pre):
            j = (i + body["offset"]) % post
            weight[j, i] += body["weight"]
            delay[j, i] = body.get("delay", 0)
    else:
        for synapse in body:
            weight[synapse["post"], synapse["pre"]] += synapse["weight"]
            delay[synapse["post"], synapse["pre"]] = synapse.get("delay", 0)
    return weight, delay


def to_nir(job: JobLike, dt: float = 1e-3) -> Any:
    """The job as a NIR graph at step ``dt``: spike sources as ``Input`` nodes, ``lif``
    populations as ``CubaLIF`` (as ``LIF`` without synaptic traces), each projection as a
    ``Linear`` (inhibitory weights negative) and, with delays, a ``Delay``. Refused naming the
    population: gain and gated neurons (NIR has no multiplicative synapse), excitatory and
    inhibitory traces that decay differently. What NIR has no place for — refractory periods,
    initial voltages, the run, the stimulus — travels in the graph's metadata, so that
    :func:`from_nir` gives back the same job."""
    nir = _nir()
    from . import validate

    validate(job)  # a job with a bad field is refused naming it, as everywhere
    spec = job_dict(job)
    populations = {p["name"]: p for p in spec["network"]["populations"]}
    for name, p in populations.items():
        if p["size"] > MAX_NODE_SIZE:
            raise NirError(
                f"population {name!r} has {p['size']} neurons, over the {MAX_NODE_SIZE} an export takes "
                "(its matrices are dense)",
                field=name,
            )
    nodes: Dict[str, Any] = {}
    extra: Dict[str, Dict[str, Any]] = {}
    for name, p in populations.items():
        size = p["size"]
        if p["model"] == "spike_source":
            nodes[name] = nir.Input(input_type={"input": np.array([size])})
            continue
        if p["model"] in ("lif_gain", "lif_gated"):
            raise NirError(f"population {name!r} is {p['model']}: NIR has no multiplicative (gain) synapse", field=name)
        if p["model"] != "lif":
            raise NirError(f"population {name!r} is {p['model']}: NIR has no such neuron node", field=name)
        reset = p.get("params", {}).get("reset", "v_reset")
        if reset != "v_reset":
            raise NirError(f"population {name!r} resets by {reset!r}: NIR's neuron nodes reset to v_reset", field=name)
        params = {
            key: np.broadcast_to(np.asarray(p.get("params", {}).get(key, default), dtype=np.float64), (size,))
            for key, default in [
                ("theta", 1.0),
                ("beta", 0.0),
                ("bias", 0.0),
                ("alpha_exc", 0.0),
                ("alpha_inh", 0.0),
                ("v_reset", 0.0),
            ]
        }
        if not np.array_equal(params["alpha_exc"], params["alpha_inh"]):
            raise NirError(
                f"population {name!r}: its excitatory and inhibitory traces decay differently; "
                "NIR's CubaLIF has one synaptic time constant",
                field=name,
            )
        beta, alpha = params["beta"], params["alpha_exc"]
        with np.errstate(divide="ignore"):
            tau_mem = np.where(beta > 0, -dt / np.log(np.where(beta > 0, beta, 0.5)), 0.0)
            tau_syn = np.where(alpha > 0, -dt / np.log(np.where(alpha > 0, alpha, 0.5)), 0.0)
        kept = {k: p["params"][k] for k in ("refractory", "v_init") if k in p.get("params", {})}
        kept["record"] = p.get("record", {"spikes": True})
        extra[name] = kept
        if np.all(beta == 1) and np.all(alpha == 0):
            # No leak: an IF node, whose gain dt·r = 1 adds 1 per unit of weight; it has no leak
            # voltage, so a bias cannot go with it.
            if np.any(params["bias"] != 0):
                raise NirError(f"population {name!r}: a bias without leak (beta 1) has no NIR node", field=name)
            nodes[name] = nir.IF(
                r=np.full(size, 1.0 / dt), v_threshold=params["theta"].copy(), v_reset=params["v_reset"].copy()
            )
        elif np.any(beta == 1):
            raise NirError(
                f"population {name!r}: NIR's IF has neither synaptic traces nor neurons with leak beside it", field=name
            )
        elif np.all(alpha == 0):
            # gain = (1 − beta)·r = 1: a weight of 1 adds 1 to the membrane.
            nodes[name] = nir.LIF(
                tau=tau_mem,
                r=1.0 / (1 - beta),
                v_leak=params["bias"] / (1 - beta),
                v_threshold=params["theta"].copy(),
                v_reset=params["v_reset"].copy(),
            )
        else:
            nodes[name] = nir.CubaLIF(
                tau_syn=tau_syn,
                tau_mem=tau_mem,
                r=1.0 / (1 - beta),
                v_leak=params["bias"] / (1 - beta),
                v_threshold=params["theta"].copy(),
                v_reset=params["v_reset"].copy(),
                w_in=1.0 / (1 - alpha),
            )
    edges: List[Tuple[str, str]] = []
    for k, projection in enumerate(spec["network"]["projections"]):
        pre, post = projection["pre"], projection["post"]
        weight, delay = _matrix(projection, populations[pre]["size"], populations[post]["size"])
        if projection["receptor"] == "inh":
            weight = -weight
        elif projection["receptor"] == "gain":
            raise NirError(
                f"projection {k} targets the gain channel: NIR has no multiplicative synapse",
                field=f"network.projections[{k}]",
            )
        linear = f"projection{k}"
        nodes[linear] = nir.Linear(weight=weight, metadata={"s2gate_receptor": projection["receptor"]})
        present = delay[weight != 0]
        if present.size and np.any(present != present[0]):
            raise NirError(
                f"projection {k}: its synapses have different delays; NIR's Delay is one per signal element",
                field=f"network.projections[{k}]",
            )
        steps = float(present[0]) if present.size else 0.0
        if steps:
            nodes[f"{linear}.delay"] = nir.Delay(delay=np.full(weight.shape[0], steps * dt))
            edges += [(pre, linear), (linear, f"{linear}.delay"), (f"{linear}.delay", post)]
        else:
            edges += [(pre, linear), (linear, post)]
    for name, p in populations.items():
        if p["model"] != "spike_source" and p.get("record", {}).get("spikes", True):
            nodes[f"{name}.output"] = nir.Output(output_type={"output": np.array([p["size"]])})
            edges.append((name, f"{name}.output"))
    metadata = {
        "s2gate": json.dumps(
            {
                "name": spec.get("name", ""),
                "run": spec["run"],
                "stimulus": spec.get("stimulus", []),
                "populations": extra,
                "order": list(populations),
            }
        )
    }
    # No type inference: it would put an Input before every population that nothing drives.
    return nir.NIRGraph(nodes=nodes, edges=edges, metadata=metadata, type_check=False)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``python -m s2gate.nir import FILE.nir --dt DT [--steps N] [--out job.json]`` and
    ``… export JOB.json --dt DT --out FILE.nir``."""
    parser = argparse.ArgumentParser(prog="s2 nir", description="NIR graphs to and from s2gate jobs")
    commands = parser.add_subparsers(dest="command", required=True)
    imports = commands.add_parser("import", help="a NIR file as a job (JSON)")
    imports.add_argument("file")
    imports.add_argument("--dt", type=float, required=True, help="seconds per step")
    imports.add_argument("--steps", type=int, help="steps to run (default: the graph's own from s2gate, else 1000)")
    imports.add_argument(
        "--reset",
        choices=RESETS,
        default="v_reset",
        help="what a spike does to the membrane, which NIR cannot say (default: v_reset, NIR's own)",
    )
    imports.add_argument(
        "--integrator",
        choices=INTEGRATORS,
        default="exponential",
        help="time constants as exponential-Euler decays (default) or forward Euler's 1 - dt/tau",
    )
    imports.add_argument(
        "--weights",
        choices=ROUNDINGS,
        default="round",
        help="scaled weights rounded to nearest (default) or truncated toward zero, as the chip does",
    )
    imports.add_argument("--out", help="write the job here instead of standard output")
    exports = commands.add_parser("export", help="a job (JSON) as a NIR file")
    exports.add_argument("job")
    exports.add_argument("--dt", type=float, required=True, help="seconds per step")
    exports.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    nir = _nir()
    try:
        if args.command == "import":
            # Without nir's type inference, which would put an Input before every undriven node.
            imported = from_nir(
                nir.read(args.file, type_check=False),
                args.dt,
                steps=args.steps,
                reset=args.reset,
                integrator=args.integrator,
                weights=args.weights,
            )
            for q in imported.quantisation.values():
                print(
                    f"{q.population}: weight scale {q.scale:.6g}, worst weight error {100 * q.worst_error:.3f} %"
                    f"{' (exact)' if q.exact else ''}",
                    file=sys.stderr,
                )
            text = json.dumps(imported.job, indent=2)
            if args.out:
                with open(args.out, "w", encoding="utf-8") as file:
                    file.write(text)
            else:
                print(text)
        else:
            nir.write(args.out, to_nir(args.job, args.dt))
    except (S2Error, OSError, ValueError, KeyError) as error:
        # A refusal, a missing or unreadable file, a graph nir itself cannot read.
        print(f"s2 nir: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
