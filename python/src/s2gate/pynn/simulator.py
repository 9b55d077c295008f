"""The backend's state: the network PyNN builds, made into one s2gate job at each run, and the
result of the last run (``docs/PYNN.md`` has every mapping and its formula)."""

from __future__ import annotations

from typing import Any, Dict, List

import numpy as np
from pyNN import common

from ..errors import S2Error

name = "s2gate"


class Unsupported(S2Error):
    """A PyNN feature that s2gate cannot run; the message names it."""

    code = "unsupported"


class ID(int, common.IDMixin):
    """A neuron of a population, by its global id."""

    def __init__(self, n):
        int.__init__(n)
        common.IDMixin.__init__(self)


#: Delays a synapse can have, in steps: our delays 1..7 (NEST's grid: a spike of step k, stamped
#: k + 1, arrives D steps after its stamp) and past 7 through relay chains of 8 steps a link
#: (docs/PYNN.md), of at most 32 links.
MIN_DELAY_STEPS, MAX_DELAY_STEPS = 1, 256
#: Steps one link of a relay chain delays a spike: the longest delay of one synapse.
RELAY_STEPS = 8


class State(common.control.BaseState):
    """The network, where it runs, and the last result."""

    def __init__(self):
        common.control.BaseState.__init__(self)
        self.mpi_rank = 0
        self.num_processes = 1
        self.dt = 0.1
        self.target = None  # None: the in-process twin; else "sim", "board" or "any" on self.lab
        self.lab = None
        self.engine = "fast"
        self.seed = 0
        # What makes a job of this state (``network.build_job``), given by ``setup()``: the state
        # is the bottom of the backend and knows no job of its own.
        self.build_job = None
        self.clear()

    def clear(self):
        self.populations: List[Any] = []
        self.projections: List[Any] = []
        self.recorders = set()
        self.id_counter = 0
        self.segment_counter = -1
        self.write_on_end: List[Any] = []
        self.reset()

    def reset(self):
        """Back to t = 0; the next run starts again from the initial state."""
        self.running = False
        # Back at t = 0 the parameters last set hold from the start.
        for population in getattr(self, "populations", []):
            population._eras = []
        self.t = 0.0
        self.t_start = 0.0
        self.segment_counter += 1
        self.result = None
        self.job = None
        self.scales: Dict[int, float] = {}
        self.quantisation: Dict[str, dict] = {}

    def steps(self, time_ms: float) -> int:
        """Whole steps of ``time_ms``."""
        return int(round(time_ms / self.dt))

    def run_until(self, tstop: float) -> None:
        """Run the network from t = 0 to ``tstop`` ms (see the module's docstring)."""
        # The model is deterministic and its stimulus known in advance: a longer run is the same
        # job run again from step 0 for the whole time, which repeats the earlier steps exactly.
        if self.build_job is None:
            raise Unsupported("run before setup()")
        job, scales, quantisation = self.build_job(self, self.steps(tstop))
        if self.target is None:
            import s2gate

            result = s2gate.run(job, engine=self.engine)
        else:
            result = self.lab.submit(job, target=self.target).wait().result()
        # Only a run that happened moves the clock.
        self.job, self.scales, self.quantisation, self.result = job, scales, quantisation, result
        self.t = tstop
        self.running = True

    def run(self, simtime: float) -> None:
        """Run ``simtime`` ms more."""
        self.run_until(self.t + simtime)


state = State()


def population_name(population) -> str:
    """The job's name of a population: its label when that is unique and key-safe, else
    ``population<k>`` (made unique against every label)."""
    index = state.populations.index(population)
    label = population.label or ""
    taken = [p.label for p in state.populations]
    if label and all(c.isalnum() or c in "._-" for c in label) and taken.count(label) == 1:
        return label
    name = f"population{index}"
    while name in taken:
        name += "_"
    return name


def spike_times(train) -> np.ndarray:
    """One neuron's ``spike_times`` in ms, from PyNN's ``Sequence`` or a plain list."""
    return np.asarray(train.value if hasattr(train, "value") else train, dtype=float).ravel()


def unchanged_since_run(what: str) -> None:
    """Each run reruns the network from t = 0: a change after a run would rewrite the past
    the earlier run recorded, so it needs ``reset()`` first."""
    if state.running:
        raise Unsupported(
            f"{what} after a run: on s2gate each run repeats the network from t = 0, so call reset() first"
        )


def delay_steps(delay_ms: np.ndarray, label: str = "") -> np.ndarray:
    """Delays in steps (1..256), refused outside or off the step grid, naming the projection."""
    where = f"{label}: " if label else ""
    steps = np.asarray(delay_ms, dtype=float) / state.dt
    whole = np.rint(steps)
    if np.any(np.abs(steps - whole) > 1e-6):
        raise Unsupported(
            f"{where}delays must be whole steps of {state.dt} ms "
            f"(got {sorted(set(np.asarray(delay_ms).ravel().tolist()))[:5]})"
        )
    if np.any(whole < MIN_DELAY_STEPS) or np.any(whole > MAX_DELAY_STEPS):
        raise Unsupported(
            f"{where}delays must be {MIN_DELAY_STEPS}..{MAX_DELAY_STEPS} steps "
            f"({state.dt}..{MAX_DELAY_STEPS * state.dt} ms); "
            f"got {whole.min():.0f}..{whole.max():.0f}"
        )
    return whole.astype(int)
