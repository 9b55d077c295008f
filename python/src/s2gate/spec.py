"""Jobs as Python objects: typed builders that serialise to the job JSON of ``proto/src/job.rs``.

A job may also be a plain ``dict`` in that JSON's shape, its JSON text, or the path of a JSON
file: every function of s2gate that takes a job takes any of these (:func:`job_json`).

>>> net = Network()
>>> src = net.add(Population.spike_source("input", 1))
>>> out = net.add(Population.lif("relay", 1, theta=1.0, beta=0.0, alpha_exc=0.0))
>>> net.connect(src, out, one_to_one(weight=2))
>>> job = JobSpec(net, steps=400, stimulus=[times("input", {0: [10, 20]})])
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Union

import numpy as np

#: The job format this package writes (``FORMAT_VERSION``).
FORMAT = 1

Number = Union[int, float]
PerNeuron = Union[Number, Sequence[Number], np.ndarray]
#: A neuron parameter: a per-neuron value, or (``reset``) the name of a reset mode.
Param = Union[PerNeuron, str]


def _per_neuron(value: Param) -> Any:
    """A scalar, or one value per neuron (a list or a numpy array) as a JSON list."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [v.item() if isinstance(v, np.generic) else v for v in value]
    return value.item() if isinstance(value, np.generic) else value


def binary32_param(values: np.ndarray) -> Any:
    """A parameter computed in float64 as the job format keeps it: rounded to binary32, one
    value when every neuron's is the same, else one per neuron."""
    as_f32 = np.asarray(values, dtype=np.float32).astype(np.float64)
    return float(as_f32[0]) if np.all(as_f32 == as_f32[0]) else as_f32.tolist()


@dataclass
class Population:
    """A population of ``size`` neurons of one ``model``: ``lif``, ``lif_gain``, ``lif_gated``,
    ``alif``, ``izhikevich``, ``lif_prob``, ``qubo_neuron``, ``lif_cond``, ``lif_alpha`` or
    ``spike_source``. ``params`` holds
    the neuron parameters of ``proto/MODEL.md``
    that the model reads (``theta``, ``beta``, ``bias``, ``refractory``, ``alpha_exc``,
    ``alpha_inh``, ``alpha_gain``, ``v_reset``, ``v_init``; ``alif``'s ``alpha_adapt`` and
    ``adapt_increment``; ``izhikevich``'s ``a``, ``b``, ``c``, ``d``; ``lif_prob``'s
    ``firing_prob`` and ``seed``; ``qubo_neuron``'s ``seed``), each a scalar or one value per
    neuron, and ``reset``: ``"v_reset"``
    (the default), ``"subtract"`` or ``"zero"``. ``record_voltages`` is ``None``, ``"all"`` or a
    list of neuron indices."""

    name: str
    size: int
    model: str = "lif"
    params: Dict[str, Param] = field(default_factory=dict)
    record_spikes: bool = True
    record_voltages: Union[None, str, Sequence[int]] = None

    @classmethod
    def lif(cls, name: str, size: int, **params: Param) -> "Population":
        """Leaky integrate-and-fire neurons."""
        return cls(name, size, "lif", params)

    @classmethod
    def lif_gain(cls, name: str, size: int, **params: Param) -> "Population":
        """LIF neurons whose excitatory input is multiplied by a gain trace (the paper's gain synapses)."""
        return cls(name, size, "lif_gain", params)

    @classmethod
    def lif_gated(cls, name: str, size: int, **params: Param) -> "Population":
        """LIF neurons gated by their gain input."""
        return cls(name, size, "lif_gated", params)

    @classmethod
    def alif(cls, name: str, size: int, **params: Param) -> "Population":
        """LIF neurons with an adaptive threshold: ``theta + a``, ``a`` raised by
        ``adapt_increment`` at each spike and decaying by ``alpha_adapt`` each step."""
        return cls(name, size, "alif", params)

    @classmethod
    def lif_prob(cls, name: str, size: int, **params: Param) -> "Population":
        """LIF neurons that, at or above their threshold, fire with probability ``firing_prob``
        per step, drawn from the population's ``seed`` (reproducible on every engine)."""
        return cls(name, size, "lif_prob", params)

    @classmethod
    def qubo_neuron(cls, name: str, size: int, **params: Param) -> "Population":
        """py-spinnaker2's neurons for QUBO problems: ``v = beta·v − 0.1·S − 0.15·v·(v² − 1)``
        plus Gaussian noise of mean ``0.1·theta`` and spread ``theta``, drawn from the
        population's ``seed`` (reproducible on every engine); a spike at ``v ≥ theta``. Reads
        ``theta``, ``beta``, ``v_reset``, ``v_init``, ``reset``, the traces' decays and ``seed``."""
        return cls(name, size, "qubo_neuron", params)

    @classmethod
    def lif_cond(cls, name: str, size: int, **params: Param) -> "Population":
        """LIF neurons whose synapses are conductances (PyNN's ``IF_cond_exp``): each trace times
        ``g_unit_exc`` / ``g_unit_inh`` pulls ``v`` toward ``e_exc`` / ``e_inh``,
        ``S = G_exc·(e_exc − v) + G_inh·(e_inh − v)``; then ``lif``'s membrane. Reads ``lif``'s
        parameters and ``e_exc``, ``e_inh``, ``g_unit_exc``, ``g_unit_inh``."""
        return cls(name, size, "lif_cond", params)

    @classmethod
    def lif_alpha(cls, name: str, size: int, **params: Param) -> "Population":
        """LIF neurons with alpha-shaped synaptic currents (PyNN's ``IF_curr_alpha``): each
        channel's input enters its rise, from which its current rises, then both decay;
        ``S = (S_exc + rise_exc·R_exc) − (S_inh + rise_inh·R_inh)``; then ``lif``'s membrane.
        Reads ``lif``'s parameters and ``rise_exc``, ``rise_inh``."""
        return cls(name, size, "lif_alpha", params)

    @classmethod
    def izhikevich(cls, name: str, size: int, **params: Param) -> "Population":
        """Izhikevich's neurons (``a``, ``b``, ``c``, ``d``, input current ``bias``, ``v_init`` in
        millivolts), integrated as the chip does: 1 ms steps, ``v`` in two half steps."""
        return cls(name, size, "izhikevich", params)

    @classmethod
    def spike_source(cls, name: str, size: int, record_spikes: bool = False) -> "Population":
        """Neurons that fire when their stimulus says."""
        return cls(name, size, "spike_source", record_spikes=record_spikes)

    def to_dict(self) -> dict:
        """The population's JSON object."""
        record: Dict[str, Any] = {"spikes": self.record_spikes}
        if self.record_voltages == "all":
            record["voltages"] = "all"
        elif self.record_voltages is not None:
            record["voltages"] = {"neurons": [int(n) for n in self.record_voltages]}
        out: Dict[str, Any] = {"name": self.name, "size": int(self.size), "model": self.model, "record": record}
        if self.params:
            out["params"] = {key: _per_neuron(value) for key, value in self.params.items()}
        return out


@dataclass
class Connector:
    """How a projection's neurons connect; made by :func:`one_to_one`, :func:`all_to_all`,
    :func:`ring_shift` or :func:`synapses`."""

    kind: str
    body: Any

    def to_dict(self) -> dict:
        """The connector's JSON object."""
        return {self.kind: self.body}


def one_to_one(weight: int, delay: int = 0) -> Connector:
    """Neuron i to neuron i, with an int8 ``weight`` and a ``delay`` of 0–7 steps."""
    return Connector("one_to_one", {"weight": int(weight), "delay": int(delay)})


def all_to_all(weight: int, delay: int = 0, allow_self: bool = False) -> Connector:
    """Every neuron to every neuron (but itself, unless ``allow_self``)."""
    return Connector("all_to_all", {"weight": int(weight), "delay": int(delay), "allow_self": bool(allow_self)})


def ring_shift(offset: int, weight: int, delay: int = 0) -> Connector:
    """Neuron i to neuron (i + offset) mod size."""
    return Connector("ring_shift", {"offset": int(offset), "weight": int(weight), "delay": int(delay)})


def synapses(
    pre: Iterable[int], post: Iterable[int], weight: Iterable[int], delay: Optional[Iterable[int]] = None
) -> Connector:
    """An explicit list of synapses, given as parallel sequences (or numpy arrays)."""
    pre, post, weight = (np.asarray(a, dtype=np.int64).ravel() for a in (pre, post, weight))
    delays = np.zeros_like(pre) if delay is None else np.asarray(delay, dtype=np.int64).ravel()
    if not (len(pre) == len(post) == len(weight) == len(delays)):
        raise ValueError("synapses: pre, post, weight and delay need the same length")
    body = [
        {"pre": int(a), "post": int(b), "weight": int(w), "delay": int(d)}
        for a, b, w, d in zip(pre, post, weight, delays)
    ]
    return Connector("list", body)


@dataclass
class Projection:
    """Synapses from population ``pre`` to ``post`` onto a ``receptor``: ``exc``, ``inh`` or ``gain``;
    ``weights`` is their format on the chip, ``int8`` (the default) or ``int21``."""

    pre: str
    post: str
    connector: Connector
    receptor: str = "exc"
    weights: str = "int8"

    def to_dict(self) -> dict:
        """The projection's JSON object."""
        out = {"pre": self.pre, "post": self.post, "receptor": self.receptor, "connector": self.connector.to_dict()}
        if self.weights != "int8":
            out["weights"] = self.weights
        return out


@dataclass
class Network:
    """Populations and the projections between them."""

    populations: List[Population] = field(default_factory=list)
    projections: List[Projection] = field(default_factory=list)

    def add(self, population: Population) -> Population:
        """Add a population; returns it, for :meth:`connect`."""
        self.populations.append(population)
        return population

    def connect(
        self,
        pre: Union[Population, str],
        post: Union[Population, str],
        connector: Connector,
        receptor: str = "exc",
        weights: str = "int8",
    ) -> Projection:
        """Project ``pre`` onto ``post``'s ``receptor`` through ``connector``, its weights of the
        format ``weights`` (``int8`` or ``int21``)."""
        name = lambda p: p.name if isinstance(p, Population) else str(p)  # noqa: E731
        projection = Projection(name(pre), name(post), connector, receptor, weights)
        self.projections.append(projection)
        return projection

    def to_dict(self) -> dict:
        """The network's JSON object."""
        return {
            "populations": [p.to_dict() for p in self.populations],
            "projections": [p.to_dict() for p in self.projections],
        }


@dataclass
class Stimulus:
    """Generators of one spike-source population: made by :func:`times`, :func:`periodic`,
    :func:`schedule` or :func:`poisson`; several for one population merge."""

    population: str
    generators: List[dict]

    def to_dict(self) -> dict:
        """The stimulus' JSON object."""
        return {"population": self.population, "generators": self.generators}


def times(population: str, steps: Mapping[int, Iterable[int]]) -> Stimulus:
    """Neuron ``n`` fires at each step of ``steps[n]``."""
    body = [{"neuron": int(n), "steps": [int(s) for s in when]} for n, when in steps.items()]
    return Stimulus(population, [{"times": body}])


def periodic(
    population: str, isi: PerNeuron, phase: PerNeuron = 0, start: int = 0, stop: Optional[int] = None
) -> Stimulus:
    """Every neuron fires each ``isi`` steps (per neuron or for all) from ``start`` (+ ``phase``) to ``stop``."""
    body = {"isi": _per_neuron(isi), "phase": _per_neuron(phase), "start": int(start), "stop": stop}
    return Stimulus(population, [{"periodic": body}])


def schedule(population: str, segments: Iterable[Sequence[Any]]) -> Stimulus:
    """Periodic firing in segments ``(from, to, isi[, phase])``."""
    body = []
    for segment in segments:
        start, end, isi, *rest = segment
        body.append(
            {"from": int(start), "to": int(end), "isi": _per_neuron(isi), "phase": _per_neuron(rest[0] if rest else 0)}
        )
    return Stimulus(population, [{"schedule": body}])


def poisson(population: str, p: PerNeuron, seed: int, start: int = 0, stop: Optional[int] = None) -> Stimulus:
    """Each neuron fires with probability ``p`` per step, from a seeded generator (bit-exact on
    every engine)."""
    body = {"p": _per_neuron(p), "seed": int(seed), "start": int(start), "stop": stop}
    return Stimulus(population, [{"poisson": body}])


def poisson_refractory(
    population: str, p: PerNeuron, seed: int, refractory: PerNeuron, start: int = 0, stop: Optional[int] = None
) -> Stimulus:
    """As :func:`poisson`, but each neuron is silent for ``refractory`` steps after each spike
    the generator makes: ``p / (1 + p·refractory)`` spikes per step."""
    body = {
        "p": _per_neuron(p),
        "seed": int(seed),
        "refractory": _per_neuron(refractory),
        "start": int(start),
        "stop": stop,
    }
    return Stimulus(population, [{"poisson_refractory": body}])


@dataclass
class Current:
    """A current injected into ``neurons`` of ``population`` (all if None), added to their bias
    step by step (proto/MODEL.md §6b): made by :func:`current_steps`, :func:`sine_current` or
    :func:`noise_current`."""

    population: str
    neurons: Optional[List[int]]
    source: dict

    def to_dict(self) -> dict:
        """The injection's JSON object."""
        return {"population": self.population, "neurons": self.neurons, "source": self.source}


def _neurons(neurons: Optional[Iterable[int]]) -> Optional[List[int]]:
    return None if neurons is None else [int(n) for n in neurons]


def current_steps(
    population: str, changes: Iterable[Sequence[Any]], neurons: Optional[Iterable[int]] = None
) -> Current:
    """A piecewise-constant current: from each ``(step, amplitude)`` on, that amplitude (0 before
    the first; the steps increasing)."""
    body = [{"step": int(step), "amplitude": float(amplitude)} for step, amplitude in changes]
    return Current(population, _neurons(neurons), {"steps": body})


def sine_current(
    population: str,
    amplitude: float,
    period_steps: float,
    offset: float = 0.0,
    phase_turns: float = 0.0,
    start: int = 0,
    stop: Optional[int] = None,
    neurons: Optional[Iterable[int]] = None,
) -> Current:
    """``offset + amplitude·sin(2π(phase_turns + (t − start)/period_steps))`` from ``start`` to
    ``stop``, its frequency and phase held in 2^-32 of a turn."""
    turn = 2.0**32
    body = {
        "amplitude": float(amplitude),
        "offset": float(offset),
        "frequency": int(round(turn / float(period_steps))) % 2**32,
        "phase": int(round(float(phase_turns) * turn)) % 2**32,
        "start": int(start),
        "stop": stop,
    }
    return Current(population, _neurons(neurons), {"sine": body})


def noise_current(
    population: str,
    mean: float,
    stdev: float,
    seed: int,
    interval: int = 1,
    start: int = 0,
    stop: Optional[int] = None,
    neurons: Optional[Iterable[int]] = None,
) -> Current:
    """``mean + stdev·z`` from ``start`` to ``stop``, z a new counter-based normal draw of each
    neuron every ``interval`` steps (bit-exact on every engine)."""
    body = {"mean": float(mean), "stdev": float(stdev), "seed": int(seed), "interval": int(interval)}
    body.update({"start": int(start), "stop": stop})
    return Current(population, _neurons(neurons), {"noise": body})


@dataclass
class JobSpec:
    """A whole job: a network, its stimulus, and how long to run (``steps``; spikes come in
    batches of ``batch_steps``); ``placement`` caps the neurons per PE of populations on a board,
    ``{population: max_neurons_per_pe}`` (placement only: the same bits wherever neurons run);
    ``currents`` are injected currents (:func:`current_steps` and the others)."""

    network: Network
    steps: int
    stimulus: List[Stimulus] = field(default_factory=list)
    batch_steps: int = 100
    name: str = ""
    placement: Dict[str, int] = field(default_factory=dict)
    currents: List[Current] = field(default_factory=list)

    def to_dict(self) -> dict:
        """The job's JSON object."""
        merged: Dict[str, List[dict]] = {}
        for stimulus in self.stimulus:
            merged.setdefault(stimulus.population, []).extend(stimulus.generators)
        return {
            "format": FORMAT,
            "name": self.name,
            "network": self.network.to_dict(),
            "stimulus": [{"population": p, "generators": g} for p, g in merged.items()],
            "run": {"steps": int(self.steps), "batch_steps": int(self.batch_steps)},
            "placement": [{"population": p, "max_neurons_per_pe": int(n)} for p, n in self.placement.items()],
            "currents": [c.to_dict() for c in self.currents],
        }

    def to_json(self) -> str:
        """The job's JSON text."""
        return json.dumps(self.to_dict())


JobLike = Union[JobSpec, dict, str, "os.PathLike[str]"]


def job_dict(job: JobLike) -> dict:
    """``job`` as a JSON object (a dict)."""
    return json.loads(job_json(job))


def job_json(job: JobLike) -> str:
    """``job`` as JSON text: a :class:`JobSpec`, a dict, JSON text, or a JSON file's path."""
    if isinstance(job, JobSpec):
        return job.to_json()
    if isinstance(job, dict):
        return json.dumps(job, default=_numpy_default)
    if isinstance(job, os.PathLike) or (isinstance(job, str) and not job.lstrip().startswith("{")):
        with open(job, encoding="utf-8") as file:
            return file.read()
    if isinstance(job, str):
        return job
    raise TypeError(f"a job is a JobSpec, a dict, JSON text or a file path, not {type(job).__name__}")


def _numpy_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")
