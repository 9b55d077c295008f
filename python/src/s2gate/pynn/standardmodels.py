"""The cell and synapse types s2gate runs, and those it refuses at the call that asks."""

from __future__ import annotations

from pyNN.standardmodels import (
    StandardCellType,
    build_translations,
    cells,
    ion_channels,
    receptors,
    synapses,
)

from .simulator import Unsupported, state


def _identity(*names):
    return build_translations(*[(n, n) for n in names])


class IF_curr_exp(cells.IF_curr_exp):
    __doc__ = (
        cells.IF_curr_exp.__doc__
        + "\n    On s2gate: our `lif`, integrated exactly on the timestep grid as NEST does (docs/PYNN.md).\n"
    )
    translations = _identity(*cells.IF_curr_exp.default_parameters)


class IF_curr_alpha(cells.IF_curr_alpha):
    __doc__ = cells.IF_curr_alpha.__doc__ + (
        "\n    On s2gate: our `lif_alpha`, its alpha-shaped currents and membrane exact on the timestep grid"
        "\n    as NEST's iaf_psc_alpha integrates them (docs/PYNN.md).\n"
    )
    translations = _identity(*cells.IF_curr_alpha.default_parameters)


class IF_cond_exp(cells.IF_cond_exp):
    __doc__ = cells.IF_cond_exp.__doc__ + (
        "\n    On s2gate: our `lif_cond`, the membrane and the conductances' decay exact on the timestep"
        "\n    grid as for IF_curr_exp, each step's driving force taken at the step's start; int8 weights,"
        "\n    one conductance unit per receptor of a population; gsyn_exc and gsyn_inh are not recorded"
        "\n    (docs/PYNN.md).\n"
    )
    translations = _identity(*cells.IF_cond_exp.default_parameters)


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


class SpikeSourcePoissonRefractory(cells.SpikeSourcePoissonRefractory):
    __doc__ = cells.SpikeSourcePoissonRefractory.__doc__ + (
        "\n    On s2gate: our `poisson_refractory` source, silent for tau_refrac after each spike, at the"
        "\n    per-step chance dt/(1000/rate − tau_refrac) that keeps the mean rate (docs/PYNN.md).\n"
    )
    translations = _identity("rate", "tau_refrac", "start", "duration")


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
        # PyNN's default delay: the simulation's min_delay.
        return state.min_delay


def _refused(base: type, why: str, name: str = "") -> type:
    """PyNN's ``base`` (a cell, synapse, current source or their parts), refused when made:
    passed as a class or as an instance, it raises :class:`Unsupported` saying ``why``."""
    name = name or base.__name__

    def __init__(self, *args, **kwargs):
        raise Unsupported(f"{name}: {why}")

    return type(name, (base,), {"__init__": __init__, "__doc__": f"Refused on s2gate: {why}.", "__module__": __name__})


_CONDUCTANCE_ALPHA = (
    "alpha-shaped synaptic conductances are not supported by s2gate: its conductances decay exponentially (IF_cond_exp)"
)
_CONDUCTANCE_ADAPTATION = (
    "adaptation and relative-refractory conductances are not supported by s2gate: its conductance-based "
    "cell is IF_cond_exp"
)
_ADAPTIVE = (
    "adaptive exponential integrate-and-fire cells are not supported by s2gate: its membranes have no "
    "exponential spike term and no adaptation current"
)
_STDP = "spike-timing-dependent plasticity is not supported by s2gate: its synapses are static"
_COMPOSED = "composed cells (PointNeuron and its parts) are not supported by s2gate: use IF_curr_exp or IF_curr_delta"
_COMPARTMENTS = "multi-compartment cells and ion channels are not supported by s2gate: its cells are point neurons"
_GAMMA = "gamma-process spike sources are not supported by s2gate: its random sources are Poisson"
_SHORT_TERM = "short-term plasticity (Tsodyks-Markram) is not supported by s2gate: its synapses are static"
_STOCHASTIC = "stochastic synapses are not supported by s2gate: its synapses are deterministic"

IF_cond_alpha = _refused(cells.IF_cond_alpha, _CONDUCTANCE_ALPHA)
IF_cond_exp_gsfa_grr = _refused(cells.IF_cond_exp_gsfa_grr, _CONDUCTANCE_ADAPTATION)
GIF_cond_exp = _refused(cells.GIF_cond_exp, _CONDUCTANCE_ADAPTATION)
IF_facets_hardware1 = _refused(
    cells.IF_facets_hardware1,
    "the FACETS hardware's cell is not supported by s2gate: its conductance-based cell is IF_cond_exp",
)
HH_cond_exp = _refused(
    cells.HH_cond_exp, "Hodgkin-Huxley cells are not supported by s2gate: its cells are integrate-and-fire"
)
EIF_cond_exp_isfa_ista = _refused(cells.EIF_cond_exp_isfa_ista, _ADAPTIVE)
EIF_cond_alpha_isfa_ista = _refused(cells.EIF_cond_alpha_isfa_ista, _ADAPTIVE)
SpikeSourceGamma = _refused(cells.SpikeSourceGamma, _GAMMA)
SpikeSourceInhGamma = _refused(cells.SpikeSourceInhGamma, _GAMMA)
PointNeuron = _refused(cells.PointNeuron, _COMPOSED)
LIF = _refused(cells.LIF, _COMPOSED)
AdExp = _refused(cells.AdExp, _COMPOSED)
CurrExpPostSynapticResponse = _refused(receptors.CurrExpPostSynapticResponse, _COMPOSED)
CondExpPostSynapticResponse = _refused(receptors.CondExpPostSynapticResponse, _COMPOSED)
CondAlphaPostSynapticResponse = _refused(receptors.CondAlphaPostSynapticResponse, _COMPOSED)
CondBetaPostSynapticResponse = _refused(receptors.CondBetaPostSynapticResponse, _COMPOSED)
AlphaPSR = _refused(receptors.CondAlphaPostSynapticResponse, _COMPOSED, "AlphaPSR")
MultiCompartmentNeuron = _refused(cells.MultiCompartmentNeuron, _COMPARTMENTS)
NaChannel = _refused(ion_channels.NaChannel, _COMPARTMENTS)
KdrChannel = _refused(ion_channels.KdrChannel, _COMPARTMENTS)
PassiveLeak = _refused(ion_channels.PassiveLeak, _COMPARTMENTS)
TsodyksMarkramSynapse = _refused(synapses.TsodyksMarkramSynapse, _SHORT_TERM)
StochasticTsodyksMarkramSynapse = _refused(synapses.StochasticTsodyksMarkramSynapse, _SHORT_TERM)
STDPMechanism = _refused(synapses.STDPMechanism, _STDP + " (STDPMechanism)")
SpikePairRule = _refused(synapses.SpikePairRule, _STDP)
Vogels2011Rule = _refused(synapses.Vogels2011Rule, _STDP)
AdditiveWeightDependence = _refused(synapses.AdditiveWeightDependence, _STDP)
MultiplicativeWeightDependence = _refused(synapses.MultiplicativeWeightDependence, _STDP)
AdditivePotentiationMultiplicativeDepression = _refused(synapses.AdditivePotentiationMultiplicativeDepression, _STDP)
GutigWeightDependence = _refused(synapses.GutigWeightDependence, _STDP)
SimpleStochasticSynapse = _refused(synapses.SimpleStochasticSynapse, _STOCHASTIC)
MultiQuantalSynapse = _refused(synapses.MultiQuantalSynapse, _STOCHASTIC)
ElectricalSynapse = _refused(
    synapses.ElectricalSynapse, "gap junctions are not supported by s2gate: its neurons meet through spikes alone"
)

#: The cell types this backend runs.
SUPPORTED = (
    IF_curr_exp,
    IF_curr_alpha,
    IF_cond_exp,
    IF_curr_delta,
    IF_curr_delta_subtract,
    Izhikevich,
    SpikeSourceArray,
    SpikeSourcePoisson,
    SpikeSourcePoissonRefractory,
    LifGain,
    LifGated,
)
