"""The backend's state: the network PyNN builds, made into one s2gate job at each run, and the
result of the last run (``docs/PYNN.md`` has every mapping and its formula)."""

from __future__ import annotations

import functools
import json
from typing import Any, Dict, List

import numpy as np
from pyNN import common

from .. import _native
from ..errors import S2Error
from ..result import Result, Spikes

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
        self.current_sources: List[Any] = []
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
        for source in getattr(self, "current_sources", []):
            source._reset()
        self.t = 0.0
        self.t_start = 0.0
        self.segment_counter += 1
        self.result = None
        self.simulation = None
        self.job = None
        self.scales: Dict[int, float] = {}
        self.quantisation: Dict[str, dict] = {}

    def steps(self, time_ms: float) -> int:
        """Whole steps of ``time_ms``."""
        return int(round(time_ms / self.dt))

    def run_until(self, tstop: float) -> None:
        """Run the network to ``tstop`` ms: in-process, on from where the last run stopped while
        the network is the same job; on a service, as the same job from t = 0 (the model is
        deterministic and its stimulus known in advance, so a longer run repeats the earlier
        steps exactly)."""
        if self.build_job is None:
            raise Unsupported("run before setup()")
        steps = self.steps(tstop)
        if self.target is None:
            # Between runs only a source's set() and what is recorded may change (the rest is
            # refused until reset()): with neither, the job is the simulation's, not built again.
            fingerprint = self._fingerprint()
            if self.simulation is None or self.simulation.fingerprint != fingerprint:
                job, scales, quantisation = self.build_job(self, steps)
                if self.simulation is None or not self.simulation.continues(job):
                    self.simulation = _Simulation(job, self.engine)
                self.simulation.fingerprint = fingerprint
            else:
                job = dict(self.job, run=dict(self.job["run"], steps=steps))
                scales, quantisation = self.scales, self.quantisation
            result = self.simulation.run_to(steps)
        else:
            job, scales, quantisation = self.build_job(self, steps)
            result = self.lab.submit(job, target=self.target).wait().result()
        # Only a run that happened moves the clock.
        self.job, self.scales, self.quantisation, self.result = job, scales, quantisation, result
        self.t = tstop
        self.running = True

    def _fingerprint(self) -> tuple:
        """What may change between runs: each population's eras and what it records, and each
        current source's eras."""
        currents = tuple((len(s._eras), repr(s._eras[-1])) for s in self.current_sources)
        return (
            (currents,)
            + tuple(
                (
                    len(getattr(p, "_eras", ())),
                    tuple(sorted((v.name, len(ids)) for v, ids in p.recorder.recorded.items())),
                    getattr(p.recorder, "sampling_interval", None),
                )
                for p in self.populations
            )
            + (len(self.projections),)
        )

    def run(self, simtime: float) -> None:
        """Run ``simtime`` ms more."""
        self.run_until(self.t + simtime)


state = State()


def _without_run(job: dict) -> str:
    """The job but for its step count, as text: what two runs of one simulation share."""
    return json.dumps({key: value for key, value in job.items() if key != "run"}, sort_keys=True)


class _Simulation:
    """An in-process simulation that goes on: the native simulation of one job and the results
    of its runs, each from where the one before stopped."""

    def __init__(self, job: dict, engine: str):
        self.key = _without_run(job)
        self.native = _native.Simulation(json.dumps(job), engine)
        self.parts: List[Result] = []
        #: ``State._fingerprint()`` of the network the simulation's job was last built from.
        self.fingerprint: tuple = ()

    def continues(self, job: dict) -> bool:
        """Whether ``job`` is this simulation's network and stimulus, for any number of steps."""
        return _without_run(job) == self.key

    def run_to(self, steps: int) -> "_Joined":
        """Run on to ``steps`` steps in all; every run's result as one."""
        more = steps - self.native.steps_done
        if more > 0:
            self.parts.append(Result(self.native.advance(more)))
        return _Joined(list(self.parts))


class _Joined:
    """Consecutive runs' results as one result from step 0: each run's spikes moved on by the
    steps before it, the voltage samples one after another (built when first read)."""

    def __init__(self, parts: List[Result]):
        self.parts = parts

    @functools.cached_property
    def spikes(self) -> Dict[str, Spikes]:
        offsets = np.cumsum([0] + [part.steps for part in self.parts])
        return {
            name: Spikes(
                np.concatenate([part.spikes[name].times + offset for part, offset in zip(self.parts, offsets)]),
                np.concatenate([part.spikes[name].ids for part in self.parts]),
            )
            for name in self.parts[0].spikes
        }

    @functools.cached_property
    def voltages(self) -> Dict[str, Dict[int, np.ndarray]]:
        first = self.parts[0].voltages
        return {
            name: {n: np.concatenate([part.voltages[name][n] for part in self.parts]) for n in traces}
            for name, traces in first.items()
        }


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
    """Between runs only the spike and current sources' parameters change, from the time of the
    change (an era of the source); any other change would hold from t = 0 and rewrite what the
    earlier run recorded, so it needs ``reset()`` first."""
    if state.running:
        raise Unsupported(
            f"{what} after a run: on s2gate only the spike and current sources' parameters change "
            "between runs, so call reset() first"
        )


def delay_steps(delay_ms: np.ndarray, label: str = "") -> np.ndarray:
    """Delays in steps (1..256), rounded to the nearest step as NEST rounds them (halves up:
    ``floor(d/dt + 0.5)``), refused outside, naming the projection."""
    where = f"{label}: " if label else ""
    steps = np.asarray(delay_ms, dtype=float) / state.dt
    # A step's millionth either way is the float arithmetic of d/dt, not a half step.
    whole = np.floor(steps + 0.5 + 1e-6)
    if np.any(whole < MIN_DELAY_STEPS) or np.any(whole > MAX_DELAY_STEPS):
        raise Unsupported(
            f"{where}delays must be {MIN_DELAY_STEPS}..{MAX_DELAY_STEPS} steps "
            f"({state.dt}..{MAX_DELAY_STEPS * state.dt} ms); "
            f"got {whole.min():.0f}..{whole.max():.0f}"
        )
    return whole.astype(int)
