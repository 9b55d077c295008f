"""The cell and synapse types s2gate runs, and those it refuses at the call that asks."""

from __future__ import annotations

from pyNN.standardmodels import StandardCellType, build_translations, cells, synapses

from .simulator import Unsupported, state


def _identity(*names):
    return build_translations(*[(n, n) for n in names])


class IF_curr_exp(cells.IF_curr_exp):
    __doc__ = (
        cells.IF_curr_exp.__doc__ + "\n    On s2gate: our `lif`, exponential-Euler at the timestep (docs/PYNN.md).\n"
    )
    translations = _identity(*cells.IF_curr_exp.default_parameters)


class IF_curr_delta(cells.IF_curr_delta):
    __doc__ = cells.IF_curr_delta.__doc__ + "\n    On s2gate: our `lif` without synaptic traces (docs/PYNN.md).\n"
    translations = _identity(*cells.IF_curr_delta.default_parameters)


class IF_curr_delta_subtract(IF_curr_delta):
    """IF_curr_delta whose spike subtracts the threshold, ``v ← v − (v_thresh − v_rest)``, instead
    of setting ``v_reset``: the charge above the threshold is kept, as converted and trained
    networks need. Not one of PyNN's standard cells: s2gate's own, as our `lif` with
    ``reset: subtract`` (docs/PYNN.md)."""

    default_parameters = {k: v for k, v in cells.IF_curr_delta.default_parameters.items() if k != "v_reset"}
    translations = _identity(*default_parameters)
    reset = "subtract"


class Izhikevich(cells.Izhikevich):
    __doc__ = cells.Izhikevich.__doc__ + (
        "\n    On s2gate: our `izhikevich`, integrated as SpiNNaker2 does (1 ms steps, v in two half steps of"
        "\n    0.5 ms): timestep 1 ms only; a weight of w mV (whole, -128..127) is an input current of w mV/ms"
        "\n    over the step; i_offset (nA) a constant current of 1000·i_offset, as NEST's pA; u starts at b·v;"
        "\n    u is not recorded (docs/PYNN.md).\n"
    )
    translations = _identity(*cells.Izhikevich.default_parameters)
    recordable = ["spikes", "v"]

    def __init__(self, **parameters):
        if state.dt != 1.0:
            raise Unsupported(
                "Izhikevich cells: s2gate integrates them as the chip does, in steps of 1 ms; "
                f"this simulation's timestep is {state.dt} ms"
            )
        super().__init__(**parameters)


class SpikeSourceArray(cells.SpikeSourceArray):
    __doc__ = (
        cells.SpikeSourceArray.__doc__ + "\n    On s2gate: a `spike_source` firing at the steps nearest the times.\n"
    )
    translations = _identity("spike_times")


class SpikeSourcePoisson(cells.SpikeSourcePoisson):
    __doc__ = cells.SpikeSourcePoisson.__doc__ + (
        "\n    On s2gate: our counter-based Poisson source, p = rate·dt per step, seeded from setup(seed=…):"
        "\n    statistically equivalent to PyNN's, not the same spikes as another simulator's.\n"
    )
    translations = _identity("rate", "start", "duration")


class _Native(StandardCellType):
    """Our own neurons, in the model's own units (proto/MODEL.md): theta, beta, bias,
    refractory (steps), the traces' decays, v_reset; the initial value ``v``."""

    recordable = ["spikes", "v"]
    conductance_based = False
    default_initial_values = {"v": 0.0}
    units = {"v": "dimensionless"}


class LifGain(_Native):
    """s2gate's `lif_gain`: the excitatory input multiplied by a gain trace (the paper's
    multiplicative synapses); receptors `excitatory` and `gain`."""

    default_parameters = {
        "theta": 1.0,
        "beta": 0.0,
        "bias": 0.0,
        "refractory": 0,
        "alpha_exc": 0.0,
        "alpha_gain": 0.0,
        "v_reset": 0.0,
    }
    receptor_types = ("excitatory", "gain")
    translations = _identity(*default_parameters)
    model = "lif_gain"


class LifGated(_Native):
    """s2gate's `lif_gated`: gain-gated excitation minus inhibition; receptors `excitatory`,
    `inhibitory` and `gain`."""

    default_parameters = {
        "theta": 1.0,
        "beta": 0.0,
        "bias": 0.0,
        "refractory": 0,
        "alpha_exc": 0.0,
        "alpha_inh": 0.0,
        "alpha_gain": 0.0,
        "v_reset": 0.0,
    }
    receptor_types = ("excitatory", "inhibitory", "gain")
    translations = _identity(*default_parameters)
    model = "lif_gated"


class StaticSynapse(synapses.StaticSynapse):
    __doc__ = (
        synapses.StaticSynapse.__doc__
        + "\n    On s2gate: int8 weights, one scale per post population (docs/PYNN.md).\n"
    )
    translations = _identity("weight", "delay")

    def _get_minimum_delay(self):
        return state.dt


def _refused(pynn_name: str, why: str):
    def __init__(self, *args, **kwargs):
        raise Unsupported(
            f"{pynn_name}: {why} are not supported by s2gate (its neurons are current-based LIF, its synapses static)"
        )

    return type(pynn_name, (), {"__init__": __init__, "__doc__": f"Refused: {why} are not supported by s2gate."})


IF_cond_exp = _refused("IF_cond_exp", "conductance-based cells")
IF_cond_alpha = _refused("IF_cond_alpha", "conductance-based cells")
HH_cond_exp = _refused("HH_cond_exp", "conductance-based cells")
EIF_cond_exp_isfa_ista = _refused("EIF_cond_exp_isfa_ista", "conductance-based cells")
EIF_cond_alpha_isfa_ista = _refused("EIF_cond_alpha_isfa_ista", "conductance-based cells")
IF_curr_alpha = _refused("IF_curr_alpha", "alpha-shaped synaptic currents")
TsodyksMarkramSynapse = _refused("TsodyksMarkramSynapse", "short-term plasticity synapses")
STDPMechanism = _refused("STDPMechanism", "plastic (STDP) synapses")
DCSource = _refused("DCSource", "current sources (use i_offset)")
StepCurrentSource = _refused("StepCurrentSource", "current sources")
ACSource = _refused("ACSource", "current sources")
NoisyCurrentSource = _refused("NoisyCurrentSource", "current sources")
GIF_cond_exp = _refused("GIF_cond_exp", "conductance-based cells")
IF_cond_exp_gsfa_grr = _refused("IF_cond_exp_gsfa_grr", "conductance-based cells")
IF_facets_hardware1 = _refused("IF_facets_hardware1", "conductance-based cells")
SpikeSourceGamma = _refused("SpikeSourceGamma", "gamma-process spike sources")
SpikeSourceInhGamma = _refused("SpikeSourceInhGamma", "gamma-process spike sources")
SpikeSourcePoissonRefractory = _refused("SpikeSourcePoissonRefractory", "refractory Poisson sources")
MultiCompartmentNeuron = _refused("MultiCompartmentNeuron", "multi-compartment cells")

#: The cell types this backend runs.
SUPPORTED = (
    IF_curr_exp,
    IF_curr_delta,
    IF_curr_delta_subtract,
    Izhikevich,
    SpikeSourceArray,
    SpikeSourcePoisson,
    LifGain,
    LifGated,
)
