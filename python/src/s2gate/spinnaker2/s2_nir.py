"""py-spinnaker2's ``s2_nir``: a NIR graph as an ``snn.Network`` with py-spinnaker2's conversion
(``ConversionConfig``: reset by subtraction or to zero, forward- or exponential-Euler time
constants, weight scaling, weights converted as the chip converts them), returning
``(net, input_populations, output_populations)`` (docs/SPINNAKER2.md)."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Dict, List, Optional, Tuple

import numpy as np

from .ann2snn_helpers import connection_list_from_dense_weights
from .models import Unsupported
from .snn import Network, Population, Projection


class HardwareConstraintError(Exception):
    """A graph the chip cannot hold as it is (two weight layers in a row)."""


class IntegratorMethod(str, Enum):
    FORWARD = "Forward-Euler"
    EXPONENTIAL = "Exponential-Euler"


class ResetMethod(str, Enum):
    SUBTRACT = "subtract"
    ZERO = "zero"


def get_s2_reset_method(reset: ResetMethod) -> str:
    """The neuron models' ``reset`` value of a :class:`ResetMethod`."""
    return {ResetMethod.SUBTRACT: "reset_by_subtraction", ResetMethod.ZERO: "reset_to_v_reset"}[ResetMethod(reset)]


@dataclass
class ConversionConfig:
    """How a graph becomes a network: ``dt`` seconds per step, what output populations record,
    the projections' delay, whether weights are scaled to ±127 (by the largest, or by the
    ``weight_scale_percentile``-th percentile of their magnitudes), the integrator of the time
    constants, and the reset."""

    dt: float = 1.0
    output_record: List[str] = field(default_factory=lambda: ["spikes"])
    conn_delay: int = 1
    scale_weights: bool = False
    integrator: IntegratorMethod = IntegratorMethod.EXPONENTIAL
    reset: ResetMethod = ResetMethod.SUBTRACT
    weight_scale_percentile: float = 100


def _nir():
    try:
        import nir
    except ImportError as error:
        raise ImportError('s2_nir needs the nir package: pip install "s2gate[nir]"') from error
    return nir


def add_output_to_node(node_name: str, nir_model, output_name: str) -> None:
    """An ``Output`` node after ``node_name``, so that its population is recorded."""
    nir = _nir()
    if node_name not in nir_model.nodes or output_name in nir_model.nodes:
        raise ValueError(f"add_output_to_node: {node_name!r} must be a node and {output_name!r} a new name")
    nir_model.nodes[output_name] = nir.Output(output_type=nir_model.nodes[node_name].output_type)
    nir_model.edges.append((node_name, output_name))


def _incoming(name: str, nir_model) -> List[Tuple[str, object]]:
    return [(s, nir_model.nodes[s]) for s, t in nir_model.edges if t == name]


def _outgoing(name: str, nir_model) -> List[Tuple[str, object]]:
    return [(t, nir_model.nodes[t]) for s, t in nir_model.edges if s == name]


def _factors(tau, dt: float, integrator: IntegratorMethod) -> Tuple[np.ndarray, np.ndarray]:
    """(the input factor, the decay) of a time constant: ``dt/τ`` and ``1 − dt/τ`` forward,
    ``1 − e^(−dt/τ)`` and ``e^(−dt/τ)`` exponential."""
    tau = np.asarray(tau, dtype=float).ravel()
    if IntegratorMethod(integrator) == IntegratorMethod.FORWARD:
        return dt / tau, 1 - dt / tau
    return 1 - np.exp(-dt / tau), np.exp(-dt / tau)


def _neuron(node, bias: np.ndarray, config: ConversionConfig, w_scale: float) -> Tuple[str, Dict, np.ndarray]:
    """py-spinnaker2's conversion of a LIF, IF or CubaLIF node: its model, params and v scale."""
    nir = _nir()
    reset = get_s2_reset_method(config.reset)
    flat = lambda x: np.asarray(x, dtype=float).ravel()  # noqa: E731
    if isinstance(node, nir.CubaLIF):
        r_factor, alpha = _factors(node.tau_mem, config.dt, config.integrator)
        w_in_factor, syn_decay = _factors(node.tau_syn, config.dt, config.integrator)
        r_factor, w_in_factor = r_factor * flat(node.r), w_in_factor * flat(node.w_in)
        scale = (1 / r_factor) * (1 / w_in_factor) * w_scale
        leak = (
            1 - alpha
            if IntegratorMethod(config.integrator) == IntegratorMethod.EXPONENTIAL
            else config.dt / flat(node.tau_mem)
        )
        params = {
            "threshold": flat(node.v_threshold) * scale,
            "alpha_decay": alpha,
            "exc_decay": syn_decay,
            "inh_decay": syn_decay,
            "i_offset": leak * flat(node.v_leak) * scale + bias * flat(node.w_in) * (1 / w_in_factor) * w_scale,
            "reset": reset,
            "t_refract": 0,
            "v_reset": 0.0,
        }
        return "lif_curr_exp_no_delay", params, scale
    if isinstance(node, nir.LIF):
        leak, alpha = _factors(node.tau, config.dt, config.integrator)
        scale = w_scale / (leak * flat(node.r))
        params = {
            "threshold": flat(node.v_threshold) * scale,
            "alpha_decay": alpha,
            "i_offset": leak * flat(node.v_leak) * scale + bias * w_scale,
            "reset": reset,
        }
        return "lif_no_delay", params, scale
    scale = w_scale / flat(node.r)
    params = {
        "threshold": flat(node.v_threshold) * scale,
        "alpha_decay": 1.0,
        "i_offset": bias * w_scale,
        "reset": reset,
    }
    return "lif_no_delay", params, scale


def from_nir(nir_model, config: Optional[ConversionConfig] = None):
    """The graph as a network: ``(net, input_populations, output_populations)``. ``Input``
    nodes become ``spike_list`` populations (set their ``params`` to the spikes), ``LIF`` and
    ``IF`` nodes ``lif_no_delay``, ``CubaLIF`` ``lif_curr_exp_no_delay``, each ``Affine`` or
    ``Linear`` a projection; populations before an ``Output`` record ``config.output_record``.
    Other nodes are refused naming them."""
    nir = _nir()
    config = config or ConversionConfig()
    if not isinstance(nir_model, nir.NIRGraph):
        raise TypeError("from_nir takes a nir.NIRGraph")
    neurons, weights = (nir.LIF, nir.IF, nir.CubaLIF), (nir.Affine, nir.Linear)
    populations: Dict[str, Population] = {}
    inputs, outputs = [], []
    for name, node in nir_model.nodes.items():
        if isinstance(node, nir.Input):
            size = int(np.prod(node.input_type["input"]))
            populations[name] = Population(size, "spike_list", {}, name)
            inputs.append(populations[name])
        elif isinstance(node, neurons):
            incoming = _incoming(name, nir_model)
            bias = sum(
                (np.asarray(n.bias, dtype=float).ravel() for _, n in incoming if isinstance(n, nir.Affine)),
                np.zeros(int(np.prod(node.input_type["input"]))),
            )
            w_scale = 1.0
            if config.scale_weights:
                magnitudes = np.concatenate(
                    [np.abs(np.asarray(n.weight)).ravel() for _, n in incoming if isinstance(n, weights)]
                    or [np.zeros(1)]
                )
                largest = np.percentile(magnitudes, config.weight_scale_percentile)
                w_scale = 127.0 / largest if largest > 0 else 1.0
            model, params, v_scale = _neuron(node, bias, config, w_scale)
            output = any(isinstance(n, nir.Output) for _, n in _outgoing(name, nir_model))
            pop = Population(
                int(np.prod(node.input_type["input"])),
                model,
                params,
                name,
                record=list(config.output_record) if output else [],
            )
            pop.nir_v_scale, pop.nir_w_scale = v_scale, w_scale
            populations[name] = pop
            if output:
                outputs.append(pop)
        elif isinstance(node, weights):
            for other, target in _incoming(name, nir_model) + _outgoing(name, nir_model):
                if isinstance(target, weights):
                    raise HardwareConstraintError(f"two weight layers in a row ({name!r}, {other!r}) are not supported")
        elif not isinstance(node, nir.Output):
            raise Unsupported(
                f"node {name!r} is a {type(node).__name__}, which s2_nir on s2gate does not convert", field=name
            )
    projections = []
    for source, target in nir_model.edges:
        if source not in populations:
            continue
        node = nir_model.nodes[target]
        if isinstance(node, neurons):
            raise Unsupported(
                f"an edge from {source!r} straight to the neuron node {target!r}, with no weights", field=target
            )
        if isinstance(node, weights):
            for final, _ in _outgoing(target, nir_model):
                post = populations[final]
                conns = connection_list_from_dense_weights(
                    np.asarray(node.weight).T * post.nir_w_scale, config.conn_delay
                )
                projections.append(Projection(populations[source], post, conns, name=f"{source}->{final}"))
    net = Network()
    net.add(*populations.values(), *projections)
    net.validate()
    return net, inputs, outputs
