"""PyNN's network as one s2gate job: the mapping of docs/PYNN.md."""

from __future__ import annotations

from typing import Any, Dict, List, Optional, Tuple

import numpy as np
from pyNN.connectors import AllToAllConnector, OneToOneConnector

from ..spec import FORMAT, binary32_param
from .simulator import RELAY_STEPS, Unsupported, delay_steps, population_name, spike_times
from .standardmodels import (
    IF_cond_exp,
    IF_curr_alpha,
    IF_curr_delta,
    IF_curr_exp,
    Izhikevich,
    SpikeSourceArray,
    SpikeSourcePoisson,
    SpikeSourcePoissonRefractory,
    _Native,
)

RECEPTORS = {"excitatory": "exc", "inhibitory": "inh", "gain": "gain"}
# PyNN's integrate-and-fire cells: a membrane in mV over v_rest, of tau_m and cm.
_IF_CELLS = (IF_curr_exp, IF_curr_alpha, IF_curr_delta, IF_cond_exp)


def _values(population, name: str) -> np.ndarray:
    value = population._parameters[name]
    if hasattr(value, "evaluate"):
        value = value.evaluate(simplify=False)
    return np.broadcast_to(np.asarray(value, dtype=float), (population.size,)).astype(float)


class _Era:
    """A source population's parameters over steps [first, end) (end None: the rest of the run)."""

    def __init__(self, parameters: dict, size: int, first: int, end: Optional[int]):
        self._parameters, self.size, self.first, self.end = parameters, size, first, end


def _eras(population, steps: int) -> List[_Era]:
    """The eras of a source population's parameters: each ``set()`` between runs ended one
    (``Population._eras``: the parameters in force until a step), the current ones go on."""
    eras, first = [], 0
    for until, parameters in population._eras:
        eras.append(_Era(parameters, population.size, first, until))
        first = until
    eras.append(_Era(population._parameters, population.size, first, None))
    return [era for era in eras if era.first < steps and (era.end is None or era.end > era.first)]


def _source_generators(cell, era: _Era, name: str, seed: int, dt: float, steps: int) -> List[dict]:
    """The generators of a source population's era: its stored spike times, or its Poisson
    process over the era's steps."""
    if isinstance(cell, SpikeSourceArray):
        trains = era._parameters["spike_times"]
        trains = trains.evaluate(simplify=False) if hasattr(trains, "evaluate") else trains
        trains = np.broadcast_to(np.asarray(trains, dtype=object), (era.size,))
        times = []
        for i, train in enumerate(trains):
            # A spike at t is sent in the step that ends at t (stamped t, as NEST's grid has it).
            steps_of_train = sorted({int(round(t / dt)) - 1 for t in spike_times(train)})
            if steps_of_train and steps_of_train[0] < 0:
                raise Unsupported(
                    f"{name}: a spike at {min(spike_times(train)):g} ms, before the first step ends "
                    f"(a spike is stamped at the end of the step it is sent in: {dt:g} ms at the earliest)"
                )
            spikes = [s for s in steps_of_train if s >= era.first and (era.end is None or s < era.end)]
            if spikes:
                times.append({"neuron": i, "steps": spikes})
        return [{"times": times}] if times or era.first == 0 else []
    kind = type(cell).__name__
    start, duration = _values(era, "start"), _values(era, "duration")
    if np.any(start != start[0]) or np.any(duration != duration[0]):
        raise Unsupported(f"{name}: a {kind}'s start and duration must be the same for every neuron")
    rate = _values(era, "rate")
    if isinstance(cell, SpikeSourcePoissonRefractory):
        # A dead time of tau_refrac after each spike, at the hazard that keeps the mean
        # rate (NEST's): ISIs are tau_refrac plus an exponential of mean 1000/rate − tau_refrac.
        dead = _values(era, "tau_refrac")
        if np.any(rate * dead >= 1000.0):
            raise Unsupported(f"{name}: a {kind}'s rate × tau_refrac must stay under 1 (1000 ms·Hz)")
        probability = np.where(rate > 0, dt / (1000.0 / np.maximum(rate, 1e-300) - dead), 0.0)
        dead_steps = np.maximum(np.rint(dead / dt).astype(int) - 1, 0)
    else:
        probability = rate * dt / 1000.0
    if np.any(probability > 1) or np.any(probability < 0):
        raise Unsupported(f"{name}: rate × timestep must be a probability per step (0..1): at most {1000.0 / dt:g} Hz")
    first = max(int(round(start[0] / dt)), era.first)
    stop = start[0] + duration[0]
    # PyNN's default duration (1e10 ms) runs past any run: no stop but the era's. A stop past
    # this run is kept, so that the job does not change as runs go on.
    stop_step = int(round(stop / dt)) if np.isfinite(stop) and stop / dt < 2**32 - 1 else None
    if era.end is not None:
        stop_step = era.end if stop_step is None else min(stop_step, era.end)
    if stop_step is not None and stop_step <= first:
        return []
    # One seed for every era: a step's draw depends only on (seed, neuron, step).
    generator = {"p": binary32_param(probability), "seed": seed, "start": first, "stop": stop_step}
    if isinstance(cell, SpikeSourcePoissonRefractory):
        generator["refractory"] = int(dead_steps[0]) if np.all(dead_steps == dead_steps[0]) else dead_steps.tolist()
        return [{"poisson_refractory": generator}]
    return [{"poisson": generator}]


def _initial(population, name: str) -> np.ndarray:
    """A state variable's initial values, one per neuron."""
    return np.broadcast_to(np.asarray(population._initial[name], dtype=float), (population.size,))


def _steps(values: np.ndarray) -> Any:
    """Whole steps, one or one per neuron."""
    whole = [int(v) for v in np.rint(values)]
    return whole[0] if all(v == whole[0] for v in whole) else whole


def _synaptic_gain(tau_m: np.ndarray, tau_syn: np.ndarray, cm: np.ndarray, dt: float) -> np.ndarray:
    """mV at a step's end per nA of synaptic current at its start, the current decaying with
    τ_syn within the step as the membrane integrates it: the exact solution, NEST's propagator
    P21 of ``iaf_psc_exp``, e^(−dt/τ_m)/c_m · (1 − e^(−dt·x))/x with x = 1/τ_syn − 1/τ_m
    (dt/c_m · e^(−dt/τ_m) where τ_syn = τ_m)."""
    x = 1.0 / tau_syn - 1.0 / tau_m
    equal = np.abs(x) * dt < 1e-12
    ratio = np.where(equal, dt, -np.expm1(-dt * x) / np.where(equal, 1.0, x))
    return np.exp(-dt / tau_m) / cm * ratio


def _alpha_gains(tau_m: np.ndarray, tau_syn: np.ndarray, cm: np.ndarray, dt: float):
    """An alpha current's gains, per nA of its peak: the mV at a step's end of its current at the
    step's start, P32·dt·e/τ_syn (P32 as P21 above, the current normalised by its rise's e/τ_syn
    and held in units of dt), and its rise's weight against it, P31/(P32·dt), NEST's propagator
    P31 of ``iaf_psc_alpha``: e^(−dt/τ_m)/c_m·(dt·e^(c·dt)/c − (e^(c·dt) − 1)/c²), c = 1/τ_m −
    1/τ_syn (dt²/(2·c_m)·e^(−dt/τ_m) where τ_syn = τ_m)."""
    p32 = _synaptic_gain(tau_m, tau_syn, cm, dt)
    c = 1.0 / tau_m - 1.0 / tau_syn
    equal = np.abs(c) * dt < 1e-6
    safe = np.where(equal, 1.0, c)
    p31 = np.where(
        equal,
        dt * dt / (2.0 * cm) * np.exp(-dt / tau_m),
        np.exp(-dt / tau_m) / cm * (dt * np.exp(safe * dt) / safe - np.expm1(safe * dt) / safe**2),
    )
    return p32 * dt * np.e / tau_syn, p31 / (p32 * dt)


def _membrane(population, dt: float) -> Dict[str, np.ndarray]:
    """An IF cell's decays and input gains: β = e^(−dt/τ_m), α = e^(−dt/τ_syn); the membrane's
    mV per nA of a constant current over a step, (1 − β)·τ_m/c_m (``gain``, for ``i_offset``),
    and per nA of each receptor's synaptic current (``synaptic_exc``, ``synaptic_inh``; for
    IF_cond_exp the current of a conductance, g·(E − V), its driving force held over the step)."""
    tau_m, cm = _values(population, "tau_m"), _values(population, "cm")
    beta = np.exp(-dt / tau_m)
    out = {"beta": beta, "gain": (1 - beta) * tau_m / cm}
    if isinstance(population.celltype, (IF_curr_exp, IF_curr_alpha, IF_cond_exp)):
        for receptor, tau in (("exc", "tau_syn_E"), ("inh", "tau_syn_I")):
            tau_syn = _values(population, tau)
            out[f"alpha_{receptor}"] = np.exp(-dt / tau_syn)
            if isinstance(population.celltype, IF_curr_alpha):
                out[f"synaptic_{receptor}"], out[f"rise_{receptor}"] = _alpha_gains(tau_m, tau_syn, cm, dt)
            else:
                out[f"synaptic_{receptor}"] = _synaptic_gain(tau_m, tau_syn, cm, dt)
    return out


def _synapses(projection):
    """The projection's synapses grouped by the real populations they join (a view or an
    assembly is parts of populations): ``{(pre, post): (pre, post, weight, delay)}`` with
    indices in those populations."""
    c = projection.connections
    pre_ids = projection.pre.all_cells[np.array([x.presynaptic_index for x in c], dtype=int)] if c else []
    post_ids = projection.post.all_cells[np.array([x.postsynaptic_index for x in c], dtype=int)] if c else []
    groups: Dict[Tuple[int, int], Any] = {}
    for connection, pre, post in zip(c, pre_ids, post_ids):
        key = (id(pre.parent), id(post.parent))
        entry = groups.setdefault(key, (pre.parent, post.parent, [], [], [], []))
        entry[2].append(pre.parent.id_to_index(int(pre)))
        entry[3].append(post.parent.id_to_index(int(post)))
        entry[4].append(connection.weight)
        entry[5].append(connection.delay)
    return [
        (pre, post, np.array(i, dtype=int), np.array(j, dtype=int), np.array(w, dtype=float), np.array(d, dtype=float))
        for pre, post, i, j, w, d in groups.values()
    ]


def _per_unit(added, population, *receptors: str) -> float:
    """Integer weight per unit of what the receptors' synapses onto ``population`` add: int8's
    127 for the largest."""
    values = [v for r in receptors for v in added.get((id(population), r), []) if v.size]
    largest = max((float(np.max(np.abs(v))) for v in values), default=0.0)
    return 127.0 / largest if largest > 0 else 1.0


def build_job(state, steps: int):
    """The job of everything built so far, for ``steps`` steps; the membrane scale of each IF
    population (for its voltages) and the quantisation of each projection."""
    dt = state.dt
    populations: List[dict] = []
    stimulus: List[dict] = []
    scales: Dict[int, Tuple[float, float]] = {}
    membranes = {id(p): _membrane(p, dt) for p in state.populations if isinstance(p.celltype, _IF_CELLS)}
    # Per (post population, receptor), what each synapse adds: to the membrane, in mV (current-
    # based IF cells) or the model's units; to the conductance, in µS (IF_cond_exp).
    added: Dict[Tuple[int, str], List[np.ndarray]] = {}
    # Per (post population, receptor), the integer weight of one unit of ``added``.
    weight_scales: Dict[Tuple[int, str], float] = {}
    synapse_sets = []
    for index, projection in enumerate(state.projections):
        receptor = RECEPTORS.get(projection.receptor_type)
        if receptor is None:
            raise Unsupported(f"receptor type {projection.receptor_type!r}")
        for pre_pop, post_pop, pre, post, weight, delay in _synapses(projection):
            steps_of_delays = delay_steps(delay, projection.label)
            magnitude = np.abs(weight) if receptor == "inh" else weight
            if isinstance(post_pop.celltype, IF_cond_exp):
                value = magnitude
            elif id(post_pop) in membranes:
                gains = membranes[id(post_pop)].get(f"synaptic_{receptor}")
                value = magnitude * (gains[post] if gains is not None else 1.0)
            else:
                value = magnitude
                if np.any(value != np.rint(value)) or np.any(np.abs(value) > 127):
                    units = "whole mV" if isinstance(post_pop.celltype, Izhikevich) else "the model's int8 weights"
                    raise Unsupported(
                        f"{projection.label}: weights onto s2gate's {type(post_pop.celltype).__name__} cells "
                        f"are {units} "
                        "(whole numbers, -128..127)"
                    )
            added.setdefault((id(post_pop), receptor), []).append(value)
            synapse_sets.append(
                (
                    index,
                    projection,
                    pre_pop,
                    post_pop,
                    receptor,
                    pre,
                    post,
                    value,
                    # NEST's grid: a spike sent in step k is stamped k + 1 and arrives D steps
                    # after its stamp, in step k + 1 + D, which our delay d = D gives.
                    steps_of_delays,
                    float(np.max(np.abs(steps_of_delays * dt - delay), initial=0.0)),
                )
            )

    for k, p in enumerate(state.populations):
        name = population_name(p)
        record = {"spikes": bool(p.recorder.recorded.get(_variable(p, "spikes")))}
        voltage_ids = p.recorder.recorded.get(_variable(p, "v"), set())
        if voltage_ids:
            record["voltages"] = {"neurons": sorted(int(p.id_to_index(i)) for i in voltage_ids)}
        cell = p.celltype
        if isinstance(cell, (SpikeSourceArray, SpikeSourcePoisson, SpikeSourcePoissonRefractory)):
            populations.append({"name": name, "size": p.size, "model": "spike_source", "record": record})
            # Each era of its parameters (set() between runs starts one) makes its own generator.
            seed = int(state.seed) + k
            generators = [g for era in _eras(p, steps) for g in _source_generators(cell, era, name, seed, dt, steps)]
            stimulus.append({"population": name, "generators": generators})
        elif isinstance(cell, _IF_CELLS):
            m = membranes[id(p)]
            conductive = isinstance(cell, IF_cond_exp)
            if conductive:
                # lif_cond's arithmetic is the same at any membrane scale: mV it is. Each
                # receptor's conductances get an int8 scale of their own.
                scale = 1.0
                weight_scales.update({(id(p), r): _per_unit(added, p, r) for r in ("exc", "inh")})
            else:
                scale = _per_unit(added, p, *RECEPTORS.values())
                weight_scales.update({(id(p), r): scale for r in RECEPTORS.values()})
            v_rest = _values(p, "v_rest")
            scales[id(p)] = (scale, v_rest)
            v_init = _initial(p, "v")
            for current in ("gsyn_exc", "gsyn_inh") if conductive else ("isyn_exc", "isyn_inh"):
                if current in p._initial and np.any(_initial(p, current) != 0):
                    raise Unsupported(
                        f"{name}: an initial {current} other than 0 (s2gate's synaptic traces start at 0)"
                    )
            if np.any(_values(p, "v_thresh") <= v_rest):
                raise Unsupported(
                    f"{name}: v_thresh at or below v_rest (s2gate's lif fires at a threshold above its rest): "
                    f"v_thresh {_values(p, 'v_thresh').min():g} mV, v_rest {v_rest.max():g} mV"
                )
            params = {
                "theta": binary32_param(scale * (_values(p, "v_thresh") - v_rest)),
                "beta": binary32_param(m["beta"]),
                "bias": binary32_param(scale * m["gain"] * _values(p, "i_offset")),
                "refractory": _steps(_values(p, "tau_refrac") / dt),
                "v_init": binary32_param(scale * (v_init - v_rest)),
                "alpha_exc": binary32_param(m.get("alpha_exc", np.zeros(p.size))),
                "alpha_inh": binary32_param(m.get("alpha_inh", np.zeros(p.size))),
            }
            if getattr(cell, "reset", "v_reset") == "subtract":
                params["reset"] = "subtract"
            else:
                params["v_reset"] = binary32_param(scale * (_values(p, "v_reset") - v_rest))
            if conductive:
                # A trace unit's conductance: the step's fraction of the driving force per µS
                # (P21, mV per nA = per µS·mV), times the µS of one integer weight.
                for receptor, reversal in (("exc", "e_rev_E"), ("inh", "e_rev_I")):
                    params[f"e_{receptor}"] = binary32_param(scale * (_values(p, reversal) - v_rest))
                    unit = 1.0 / weight_scales[(id(p), receptor)]
                    params[f"g_unit_{receptor}"] = binary32_param(m[f"synaptic_{receptor}"] * unit)
            model = "lif_cond" if conductive else "lif"
            if isinstance(cell, IF_curr_alpha):
                model = "lif_alpha"
                params.update({f"rise_{r}": binary32_param(m[f"rise_{r}"]) for r in ("exc", "inh")})
            populations.append({"name": name, "size": p.size, "model": model, "params": params, "record": record})
        elif isinstance(cell, Izhikevich):
            b, v_init = _values(p, "b"), _initial(p, "v")
            if not np.allclose(_initial(p, "u"), b * v_init, rtol=1e-12, atol=0):
                raise Unsupported(
                    f"{name}: an initial u other than b·v (s2gate's izhikevich starts u at b·v, "
                    "MODEL.md section 3): set it with initialize(u=b*v) or leave v and b at their defaults"
                )
            params = {key: binary32_param(_values(p, key)) for key in ("a", "b", "c", "d")}
            params["bias"] = binary32_param(1000.0 * _values(p, "i_offset"))
            params["v_init"] = binary32_param(v_init)
            populations.append(
                {"name": name, "size": p.size, "model": "izhikevich", "params": params, "record": record}
            )
        elif isinstance(cell, _Native):
            params = {key: binary32_param(_values(p, key)) for key in cell.default_parameters}
            params["refractory"] = _steps(_values(p, "refractory"))
            params["v_init"] = binary32_param(_initial(p, "v"))
            populations.append({"name": name, "size": p.size, "model": cell.model, "params": params, "record": record})
        else:
            raise Unsupported(f"{name}: cell type {type(cell).__name__}")

    projections, quantisation = [], {}
    # Per pre population, the links of its relay chain that its synapses need.
    relays: Dict[int, Tuple[Any, int]] = {}
    for index, projection, pre_pop, post_pop, receptor, pre, post, value, delays, delay_error in synapse_sets:
        scale = weight_scales.get((id(post_pop), receptor), 1.0)
        quantised = np.rint(value * scale)
        if np.any(np.abs(quantised) > 127):
            raise Unsupported(f"{projection.label}: a weight past int8 after scaling")
        worst = float(np.max(np.abs(quantised - value * scale)) / 127.0) if value.size else 0.0
        # Keyed by index too: PyNN's default labels ("A→B") repeat for exc and inh projections.
        key = f"{index}: {projection.label}"
        previous = quantisation.get(key, {"worst_error": 0.0, "worst_delay_error_ms": 0.0})
        # Integer weight per unit of PyNN weight (nA; mV onto IF_curr_delta; µS onto
        # IF_cond_exp): the membrane's scale times the cell's synaptic gain of the receptor.
        gains = membranes.get(id(post_pop), {}).get(f"synaptic_{receptor}")
        current = gains is not None and not isinstance(post_pop.celltype, IF_cond_exp)
        quantisation[key] = {
            "weight_scale": scale * float(np.mean(gains)) if current else scale,
            "membrane_scale": scales.get(id(post_pop), (1.0, None))[0],
            "worst_error": max(worst, previous["worst_error"]),
            # Delays off the grid are rounded to its nearest step, as NEST rounds them.
            "worst_delay_error_ms": max(delay_error, previous["worst_delay_error_ms"]),
        }
        if receptor == "inh":
            quantised = np.abs(quantised)
        # A synapse of delay d leaves from link d // 8 of its pre population's relay chain.
        links = delays // RELAY_STEPS
        relays[id(pre_pop)] = (pre_pop, max(relays.get(id(pre_pop), (None, 0))[1], int(links.max(initial=0))))
        for link in np.unique(links):
            part = links == link
            delay = delays[part] % RELAY_STEPS
            projections.append(
                {
                    "pre": _relay_name(pre_pop, int(link)),
                    "post": population_name(post_pop),
                    "receptor": receptor,
                    "connector": _connector(projection, pre, post, quantised, delay)
                    if part.all()
                    else _listed(pre[part], post[part], quantised[part], delay),
                }
            )
    for pre_pop, chain in relays.values():
        populations.extend(
            {
                "name": _relay_name(pre_pop, link),
                "size": pre_pop.size,
                "model": "lif",
                "params": {"theta": 0.5},
                "record": {"spikes": False},
            }
            for link in range(1, chain + 1)
        )
        projections.extend(
            {
                "pre": _relay_name(pre_pop, link - 1),
                "post": _relay_name(pre_pop, link),
                "receptor": "exc",
                "connector": {"one_to_one": {"weight": 1, "delay": RELAY_STEPS - 1}},
            }
            for link in range(1, chain + 1)
        )
    job = {
        "format": FORMAT,
        "name": "pynn",
        "network": {"populations": populations, "projections": projections},
        "stimulus": stimulus,
        "run": {"steps": int(steps), "batch_steps": 100},
    }
    currents = _currents(state, membranes, scales)
    if currents:
        job["currents"] = currents
    return job, scales, quantisation


def _currents(state, membranes, scales) -> List[dict]:
    """The job's currents of every current source: per population it reaches and per bias per nA
    among the cells reached there (an IF cell's c·(1 − β)·τ_m/c_m, an Izhikevich cell's 1000, our
    own cells' 1), one injection of each of the source's parts."""
    currents = []
    for index, source in enumerate(state.current_sources):
        for population, indices in source._targets().values():
            k = state.populations.index(population)
            if id(population) in membranes:
                per_nA = scales[id(population)][0] * membranes[id(population)]["gain"]
            elif isinstance(population.celltype, Izhikevich):
                per_nA = np.full(population.size, 1000.0)
            else:
                per_nA = np.ones(population.size)
            chosen = np.asarray(indices, dtype=int)
            for factor in np.unique(per_nA[chosen]):
                reached = chosen[per_nA[chosen] == factor]
                neurons = None if reached.size == population.size else sorted(int(i) for i in reached)
                for part in source.sources(float(factor), source._seed(index, k)):
                    currents.append({"population": population_name(population), "neurons": neurons, "source": part})
    return currents


def _relay_name(population, link: int) -> str:
    """The population whose spikes are ``population``'s, ``link`` × 8 steps later (0: itself):
    link k of its relay chain, `lif` neurons that fire in the step a spike reaches them. The
    name cannot be a population's: those are labels of letters, digits and ``._-``."""
    name = population_name(population)
    return name if link == 0 else f"{name}~relay{link * RELAY_STEPS}"


def _listed(pre, post, weights, delays) -> dict:
    """A list connector of these synapses."""
    return {
        "list": [
            {"pre": int(i), "post": int(j), "weight": int(w), "delay": int(d)}
            for i, j, w, d in zip(pre, post, weights, delays)
        ]
    }


def _connector(projection, pre, post, weights, delays) -> dict:
    """Our structured connector where PyNN's is one of ours with one weight and delay; else the list."""
    whole = type(projection.pre).__name__ == "Population" and type(projection.post).__name__ == "Population"
    uniform = whole and weights.size and np.all(weights == weights[0]) and np.all(delays == delays[0])
    if uniform and isinstance(projection._connector, OneToOneConnector):
        return {"one_to_one": {"weight": int(weights[0]), "delay": int(delays[0])}}
    if (
        uniform
        and isinstance(projection._connector, AllToAllConnector)
        and weights.size
        == projection.pre.size * projection.post.size
        - (
            0
            if projection.pre is not projection.post or projection._connector.allow_self_connections
            else projection.pre.size
        )
    ):
        same = projection.pre is projection.post
        return {
            "all_to_all": {
                "weight": int(weights[0]),
                "delay": int(delays[0]),
                "allow_self": bool(not same or projection._connector.allow_self_connections),
            }
        }
    return _listed(pre, post, weights, delays)


def _variable(population, name: str):
    for variable in population.recorder.recorded:
        if variable.name == name:
            return variable
    return None
