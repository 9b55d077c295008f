"""A PyNN backend (``import s2gate.pynn as sim``; ``pip install s2gate[pynn]``): PyNN scripts
run on the CPU twin in this process, or through the lab's services on the board or the twin.

::

    sim.setup(timestep=0.1)                               # in-process twin
    sim.setup(timestep=0.1, target="board", url=URL)      # the lab's board (token: S2_TOKEN)

Every run is one s2gate job: the network so far, run from t = 0 for the whole time (a deterministic
model repeats its earlier steps exactly), so ``run(a); run(b)`` is ``run(a + b)``. The mapping of
cells, weights, delays and recordings, with its error bounds: ``docs/PYNN.md``. What PyNN allows
and s2gate cannot do — conductance-based and multi-compartment cells, plastic synapses, current
sources — is refused at the call that asks for it (:class:`Unsupported`).
"""

from __future__ import annotations

from pyNN import common, errors, random, space  # noqa: F401
from pyNN.connectors import (  # noqa: F401
    AllToAllConnector,
    ArrayConnector,
    CloneConnector,
    CSAConnector,
    DisplacementDependentProbabilityConnector,
    DistanceDependentProbabilityConnector,
    FixedNumberConnector,
    FixedNumberPostConnector,
    FixedNumberPreConnector,
    FixedProbabilityConnector,
    FixedTotalNumberConnector,
    FromFileConnector,
    FromListConnector,
    IndexBasedProbabilityConnector,
    MapConnector,
    OneToOneConnector,
    SmallWorldConnector,
)
from pyNN.network import Network  # noqa: F401
from pyNN.random import NumpyRNG, RandomDistribution  # noqa: F401
from pyNN.recording import get_io
from pyNN.space import Space  # noqa: F401

from . import network, simulator
from .electrodes import ACSource, DCSource, NoisyCurrentSource, StepCurrentSource  # noqa: F401
from .populations import Assembly, Population, PopulationView  # noqa: F401
from .projections import Projection
from .simulator import Unsupported  # noqa: F401
from .standardmodels import *  # noqa: F401,F403
from .standardmodels import SUPPORTED, StaticSynapse


class NativeRNG(random.NativeRNG, NumpyRNG):
    """PyNN's "the simulator's own RNG": s2gate's connectors and distributions are drawn by
    PyNN in this process, so its own is NumPy's, seeded as given (reproducible from the seed)."""

    def __init__(self, seed=None, parallel_safe=True):
        NumpyRNG.__init__(self, seed=seed, parallel_safe=parallel_safe)


def setup(
    timestep=0.1, min_delay="auto", max_delay=None, target=None, url=None, token=None, engine="fast", seed=0, **extra
):
    """Start a new network stepped every ``timestep`` ms. ``target`` ``None`` runs it on the
    CPU twin in this process (``engine`` ``fast`` or ``reference``); ``"sim"``, ``"board"`` or
    ``"any"`` submits each run to the lab's service at ``url`` (default ``$S2_URL``) with
    ``token`` (default ``$S2_TOKEN``). ``seed`` seeds the Poisson sources."""
    if extra.get("num_processes", 1) != 1:
        raise Unsupported("MPI (num_processes > 1)")
    if extra.get("spike_precision", "on_grid") != "on_grid":
        raise Unsupported(
            f"spike_precision={extra['spike_precision']!r}: s2gate's spikes are on the grid of the timestep"
        )
    common.setup(timestep, min_delay if min_delay != "auto" else timestep, **extra)
    state = simulator.state
    state.clear()
    state.dt = timestep
    state.min_delay = timestep if min_delay == "auto" else min_delay
    state.min_delay_auto = min_delay == "auto"
    state.max_delay = max_delay if max_delay is not None else simulator.MAX_DELAY_STEPS * timestep
    state.engine, state.seed, state.target = engine, seed, target
    state.build_job = network.build_job
    state.lab = None
    if target is not None:
        import s2gate

        state.lab = s2gate.Lab(url, token)
    return 0


def end(compatible_output=True):
    """Write what ``record(..., to_file=…)`` asked for."""
    for population, variables, filename in simulator.state.write_on_end:
        population.write_data(get_io(filename), variables)
    simulator.state.write_on_end = []


run, run_until = common.build_run(simulator)
run_for = run
reset = common.build_reset(simulator)
initialize = common.initialize
get_current_time, get_time_step, _, get_max_delay, num_processes, rank = common.build_state_queries(simulator)


def get_min_delay():
    """The simulation's minimum delay in ms: as set, or with ``min_delay="auto"`` the smallest
    delay of the network's synapses (the timestep while it has none). A synapse given no delay
    has the timestep then, the shortest there is."""
    state = simulator.state
    if not getattr(state, "min_delay_auto", False):
        return state.min_delay
    delays = [min(c.delay for c in p.connections) for p in state.projections if p.connections]
    return float(min(delays, default=state.dt))


create = common.build_create(Population)
connect = common.build_connect(Projection, FixedProbabilityConnector, StaticSynapse)
record = common.build_record(simulator)


def record_v(source, filename):
    """Record ``source``'s membrane voltages to ``filename`` at ``end()``."""
    return record(["v"], source, filename)


def quantisation() -> dict:
    """Per projection of the last run: ``weight_scale`` (int8 units per nA of weight, per mV onto
    IF_curr_delta), ``membrane_scale`` (the post membrane's units per mV) and ``worst_error``,
    the worst rounding of a weight relative to the largest onto the same population (≤ 0.5/127)."""
    return dict(simulator.state.quantisation)


def last_job() -> dict:
    """The s2gate job the last run ran."""
    return simulator.state.job


def list_standard_models():
    """The standard cell types this backend runs."""
    return [t.__name__ for t in SUPPORTED]
