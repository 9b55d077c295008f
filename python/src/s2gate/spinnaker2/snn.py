"""py-spinnaker2's ``snn``: ``Population``, ``Projection`` and ``Network``, kept as py-spinnaker2
keeps them, compiled into one s2gate job per run (docs/SPINNAKER2.md)."""

from __future__ import annotations

import itertools
import re
from typing import Any, Dict, List, Mapping, Optional, Sequence

import numpy as np

from ..errors import InvalidJob
from ..spec import FORMAT
from . import models
from .models import SOURCES, Unsupported, population_params, source_stimulus

#: What a population may record: py-spinnaker2's recordables that s2gate has.
RECORDABLES = ("spikes", "v")
_names = itertools.count()


class Population:
    """``size`` neurons of ``neuron_model`` (``lif``, ``lif_curr_exp``, ``alif``, ``izhikevich``,
    ``lif_prob``, ``qubo_neuron``, their ``_no_delay`` / ``_no_delay_1024`` / ``_32bit`` variants,
    ``spike_list``, ``poisson_process``) with ``params``; ``record`` a list of ``"spikes"`` and
    ``"v"``. After a run, :meth:`get_spikes` and :meth:`get_voltages` give the results."""

    def __init__(
        self,
        size: int,
        neuron_model: str,
        params: Optional[Mapping] = None,
        name: Optional[str] = None,
        record: Sequence[str] = (),
        record_on_dram: bool = False,
        profile: bool = False,
    ):
        if neuron_model not in SOURCES:
            models.neuron_model(neuron_model)  # refused here, naming it, if unknown
        if profile:
            raise Unsupported("profile=True: s2gate's board has no per-PE profiling", field="profile")
        self.size = int(size)
        self.neuron_model = neuron_model
        self.params = {} if params is None else params
        self.name = name
        self.record = list(record)
        self.record_on_dram = record_on_dram
        self.max_atoms_per_core: Optional[int] = None
        self._spikes: Dict[int, List[int]] = {}
        self._voltages: Dict[int, np.ndarray] = {}

    def set_max_atoms_per_core(self, max_atoms: int) -> None:
        """At most ``max_atoms`` neurons of this population on one PE (1 to 256), as the board's
        mapper places them (placement only: the results are the same bits wherever a neuron
        runs)."""
        self.max_atoms_per_core = int(max_atoms)

    def get_spikes(self) -> Dict[int, List[int]]:
        """``{neuron: [time steps of its spikes]}``; a neuron without spikes is missing."""
        return self._spikes

    def get_voltages(self) -> Dict[int, np.ndarray]:
        """``{neuron: v after each time step}`` (after the reset, as the chip records it)."""
        return self._voltages

    def __repr__(self) -> str:
        return f"Population({self.size}, {self.neuron_model!r}, name={self.name!r})"


class Projection:
    """Synapses ``[[pre, post, weight, delay], ...]`` from ``pre`` to ``post`` (a list, or an
    array of shape (n, 4)). Weights are rounded toward zero and clipped to the post model's
    synapse format, as the chip does; a negative weight is inhibitory; a delay ``d`` arrives
    ``d + 1`` steps later."""

    def __init__(self, pre: Population, post: Population, connections: Any, name: Optional[str] = None):
        self.pre, self.post, self.name = pre, post, name
        self.connections = connections


class Conv2DProjection:
    """Refused: s2gate has no convolution yet (the chip's ``lif_conv2d``)."""

    def __init__(self, *args, **kwargs):
        raise Unsupported("Conv2DProjection: s2gate has no convolutional projections yet", field="Conv2DProjection")


class Network:
    """A network of populations and projections, run by a backend's ``run(net, time_steps)``."""

    def __init__(self, name: Optional[str] = None):
        self.name = name
        self.populations: List[Population] = []
        self.projections: List[Projection] = []

    def add(self, *objects) -> None:
        """Add populations and projections, each once, in any order; unnamed ones get a name."""
        for obj in objects:
            if isinstance(obj, Population):
                if any(p is obj for p in self.populations):
                    raise ValueError(f"{obj!r} is already in the network")
                if obj.name is None:
                    obj.name = f"Population_{next(_names)}"
                if any(p.name == obj.name for p in self.populations):
                    raise ValueError(f"a population named {obj.name!r} is already in the network")
                self.populations.append(obj)
            elif isinstance(obj, Projection):
                if obj.name is None:
                    obj.name = f"Projection_{next(_names)}"
                self.projections.append(obj)
            else:
                raise TypeError(f"a network holds populations and projections, not {type(obj).__name__}")

    def reset(self) -> None:
        """Clear every population's results."""
        for p in self.populations:
            p._spikes, p._voltages = {}, {}

    def validate(self) -> None:
        """Every projection joins populations of this network."""
        for proj in self.projections:
            for end in (proj.pre, proj.post):
                if not any(p is end for p in self.populations):
                    raise ValueError(f"projection {proj.name!r}: population {end.name!r} is not in the network")

    def job(self, time_steps: int) -> dict:
        """The s2gate job this network runs for ``time_steps`` steps."""
        if not isinstance(time_steps, (int, np.integer)) or time_steps < 1:
            raise ValueError("time_steps must be provided: a whole number of steps ≥ 1")
        self.validate()
        inputs = {id(p): [False, False] for p in self.populations}
        synapses = [(proj, _synapses(proj)) for proj in self.projections]
        for proj, (exc, inh, _) in synapses:
            inputs[id(proj.post)][0] |= bool(exc)
            inputs[id(proj.post)][1] |= bool(inh)
        populations, stimulus = [], []
        for p in self.populations:
            unknown = [r for r in p.record if r not in RECORDABLES]
            if unknown:
                raise Unsupported(
                    f"population {p.name!r}: recording {unknown[0]!r} (s2gate records {' and '.join(RECORDABLES)})",
                    field="record",
                )
            record: Dict[str, Any] = {"spikes": "spikes" in p.record}
            if p.neuron_model in SOURCES:
                if "v" in p.record:
                    raise Unsupported(f"population {p.name!r}: a {p.neuron_model} has no v", field="record")
                populations.append({"name": p.name, "size": p.size, "model": "spike_source", "record": record})
                entry = source_stimulus(p.name, p.neuron_model, p.size, p.params)
                if entry:
                    stimulus.append(entry)
                continue
            if "v" in p.record:
                record["voltages"] = "all"
            model, _ = models.neuron_model(p.neuron_model)
            params = population_params(p.name, p.neuron_model, p.size, p.params, tuple(inputs[id(p)]))
            populations.append(
                {"name": p.name, "size": p.size, "model": model.model, "params": params, "record": record}
            )
        projections = []
        for proj, (exc, inh, weights) in synapses:
            if proj.post.neuron_model in SOURCES:
                raise Unsupported(f"projection {proj.name!r}: a {proj.post.neuron_model} takes no input", field="post")
            for receptor, rows in (("exc", exc), ("inh", inh)):
                if rows:
                    projections.append(
                        {
                            "pre": proj.pre.name,
                            "post": proj.post.name,
                            "receptor": receptor,
                            "weights": weights,
                            "connector": {"list": rows},
                        }
                    )
        placement = [
            {"population": p.name, "max_neurons_per_pe": p.max_atoms_per_core}
            for p in self.populations
            if p.max_atoms_per_core is not None
        ]
        return {
            "format": FORMAT,
            "name": self.name or "spinnaker2",
            "network": {"populations": populations, "projections": projections},
            "stimulus": stimulus,
            "run": {"steps": int(time_steps), "batch_steps": min(int(time_steps), 1000)},
            "placement": placement,
        }

    def fill(self, result) -> None:
        """Put a run's result into the populations, as py-spinnaker2's backends do."""
        for p in self.populations:
            p._spikes, p._voltages = {}, {}
            if "spikes" in p.record and p.name in result.spikes:
                s = result.spikes[p.name]
                for t, n in zip(s.times.tolist(), s.ids.tolist()):
                    p._spikes.setdefault(int(n), []).append(int(t))
            if "v" in p.record:
                p._voltages = {n: np.asarray(v) for n, v in sorted(result.voltages.get(p.name, {}).items())}


def _synapses(proj: Projection):
    """The projection's synapses in the post model's format: excitatory and inhibitory rows of
    the job's list connector, and the weight format."""
    conns = np.asarray(proj.connections, dtype=float).reshape(-1, 4) if len(proj.connections) else np.zeros((0, 4))
    if proj.post.neuron_model in SOURCES:
        return [], [], "int8"
    _, synapse = models.neuron_model(proj.post.neuron_model)
    pre, post = conns[:, 0], conns[:, 1]
    for what, index, size in (("pre", pre, proj.pre.size), ("post", post, proj.post.size)):
        if np.any(index != np.floor(index)) or np.any(index < 0) or np.any(index >= size):
            raise Unsupported(f"projection {proj.name!r}: a {what} index outside 0..{size - 1}", field="connections")
    # The chip's conversion: toward zero, then clipped; delays floored and clipped.
    weight = np.clip(np.trunc(conns[:, 2]), -synapse.max_weight, synapse.max_weight).astype(int)
    delay = np.clip(np.floor(conns[:, 3]), 0, synapse.max_delay).astype(int)
    rows = {"exc": [], "inh": []}
    for i, j, w, d in zip(pre.astype(int), post.astype(int), weight, delay):
        if w:
            rows["exc" if w > 0 else "inh"].append(
                {"pre": int(i), "post": int(j), "weight": int(abs(w)), "delay": int(d)}
            )
    return rows["exc"], rows["inh"], synapse.weights


def run_job(net: Network, time_steps: int, execute) -> None:
    """Build ``net``'s job, run it with ``execute(job) -> Result`` and fill the populations;
    a job the validator refuses is reported by the population and parameter it came from."""
    job = net.job(time_steps)
    try:
        result = execute(job)
    except InvalidJob as error:
        raise _in_script_terms(error, net) from None
    net.fill(result)


def _in_script_terms(error: InvalidJob, net: Network) -> InvalidJob:
    """The validator's field ``network.populations[k].params.theta`` as the script wrote it."""
    found = re.match(r"network\.populations\[(\d+)\]\.params\.(\w+)", error.field or "")
    if not found:
        return error
    p = net.populations[int(found.group(1))]
    key = models.neuron_model(p.neuron_model)[0].script_key(found.group(2))
    return InvalidJob(
        f"population {p.name!r} ({p.neuron_model}): {key}: {error.message}", field=key, problems=error.problems
    )
