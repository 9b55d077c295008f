"""PyNN's current sources on s2gate: each one a job's injected current (proto/MODEL.md §6b),
its value added to the bias of the cells it reaches at every step, on the twin and the board
alike (docs/PYNN.md has the mapping of each).

A source's parameters may change between runs (``source.amplitude = …``): the change holds from
the time of the change, as an era of the source; ``reset()`` ends the eras, the last parameters
then holding from t = 0, as for the spike sources' ``set()``.
"""

from __future__ import annotations

import json
from typing import Any, Dict, List, Tuple

import numpy as np
from pyNN.parameters import ParameterSpace, Sequence
from pyNN.standardmodels import build_translations, electrodes

from .. import _native
from .simulator import Unsupported, state, unchanged_since_run

#: Steps a run may reach (the job format's 32-bit steps): a stop at or past it never happens.
_NEVER = 2**32 - 1


def _identity(*names):
    return build_translations(*[(n, n) for n in names])


def _step_of(time_ms: float) -> int:
    """The step in which a current switched at ``time_ms`` acts: the one that starts then
    (its effect is in the next voltage sample, as on NEST's grid)."""
    return min(int(round(float(time_ms) / state.dt)), _NEVER)


def _scaled(value, factor: float) -> float:
    """A parameter in nA times the cells' bias per nA, as the job's binary32 holds it."""
    return float(np.float32(float(value) * factor))


def _turns(fraction: float) -> int:
    """A fraction of a turn as the job's 32-bit turns (2^-32 of a turn, wrapping)."""
    return int(round(fraction * 2.0**32)) % 2**32


class _CurrentSource:
    """What every s2gate current source does: its parameters' eras, the cells it reaches, its
    job entry and its recording."""

    def __init__(self, **parameters):
        # Set before PyNN's own: its __getattr__ reads the parameters for any missing name.
        self._native_parameters: Dict[str, Any] = {}
        self._cells: List[Any] = []
        self._eras: List[Tuple[int, Dict[str, Any]]] = []
        self._recording = False
        super().__init__(**parameters)
        space = ParameterSpace(self.default_parameters, self.get_schema(), shape=(1,))
        space.update(**parameters)
        self.set_native_parameters(self.translate(space))
        state.current_sources.append(self)

    # -- PyNN's parameter protocol ----------------------------------------------------------

    def get_native_parameters(self):
        return ParameterSpace(dict(self._native_parameters))

    def set_native_parameters(self, parameters):
        parameters.evaluate(simplify=True)
        values = dict(self._native_parameters)
        for name, value in parameters.items():
            values[name] = value.value if isinstance(value, Sequence) else value
        self._check(values)
        self._native_parameters = values
        # After a run a change holds from now on: a new era; before one it replaces the first.
        now = state.steps(state.t) if state.running else 0
        self._eras = [era for era in self._eras if era[0] < now] + [(now, dict(values))]

    def _check(self, values: Dict[str, Any]) -> None:
        """Refuse parameters the source cannot have (ValueError, as PyNN's backends raise)."""

    def _reset(self) -> None:
        """Back at t = 0 the parameters last set hold from the start."""
        self._eras = [(0, dict(self._native_parameters))]

    # -- injection ----------------------------------------------------------------------------

    def inject_into(self, cells):
        """Inject this current into ``cells``: a Population, PopulationView, Assembly or a list
        of IDs."""
        unchanged_since_run("injecting a current source")
        cells = list(cells)
        for cell in cells:
            if not cell.celltype.injectable:
                raise TypeError("Can't inject current into a spike source.")
        self._cells.extend(cells)

    def _targets(self) -> Dict[int, Tuple[Any, List[int]]]:
        """The cells reached, by population: ``{id(population): (population, indices)}``."""
        out: Dict[int, Tuple[Any, List[int]]] = {}
        for cell in self._cells:
            entry = out.setdefault(id(cell.parent), (cell.parent, []))
            index = int(cell.parent.id_to_index(cell))
            if index not in entry[1]:
                entry[1].append(index)
        return out

    # -- the job ------------------------------------------------------------------------------

    def sources(self, factor: float, seed: int) -> List[dict]:
        """The job's sources of this current, its values times ``factor`` (the cells' bias per
        nA), one per era, each cut to its era; a noise's draws from ``seed``."""
        bounds = [era[0] for era in self._eras[1:]] + [_NEVER]
        out: List[dict] = []
        changes: List[Tuple[int, float]] = []
        for (start, values), end in zip(self._eras, bounds):
            if self._piecewise:
                in_force = self._changes(values)
                before = [a for s, a in in_force if s <= start]
                if changes or before:
                    changes.append((start, before[-1] if before else 0.0))
                changes.extend((s, a) for s, a in in_force if start < s < end)
            else:
                # The source's own range, cut to its era.
                first, last = max(_step_of(values["start"]), start), min(_step_of(values["stop"]), end)
                if first < last:
                    kind, body = self._procedural(values, factor, seed, first)
                    body["start"] = first
                    if last < _NEVER:
                        body["stop"] = last
                    out.append({kind: body})
        if self._piecewise and changes:
            kept: List[Tuple[int, float]] = []
            for s, a in changes:
                if kept and kept[-1][0] == s:
                    kept[-1] = (s, a)
                elif not kept or kept[-1][1] != a:
                    kept.append((s, a))
            out.append({"steps": [{"step": s, "amplitude": _scaled(a, factor)} for s, a in kept]})
        return out

    # -- recording ------------------------------------------------------------------------------

    def record(self):
        self._recording = True

    def _get_data(self):
        """The current in nA at each sample, 0 to the time run (one more sample than steps, as
        the voltages), as the first cell reached takes it."""
        steps = state.steps(state.t) + 1
        population, indices = next(iter(self._targets().values()), (None, [0]))
        k = state.populations.index(population) if population is not None else 0
        seed = self._seed(state.current_sources.index(self), k)
        values = np.zeros(steps)
        for source in self.sources(1.0, seed):
            values += np.asarray(_native.current_values(json.dumps(source), indices[0], steps), dtype=float)
        return np.arange(steps) * state.dt, values

    @staticmethod
    def _seed(index: int, population: int) -> int:
        """The seed of a source's noise into one population: from the simulation's seed."""
        return (int(state.seed) * 1_000_003 + 65_537 * index + population) % 2**64


class DCSource(_CurrentSource, electrodes.DCSource):
    __doc__ = electrodes.DCSource.__doc__ + "\n    On s2gate: a `steps` current, on from start to stop.\n"
    translations = _identity(*electrodes.DCSource.default_parameters)
    _piecewise = True

    def _changes(self, values) -> List[Tuple[int, float]]:
        start, stop = _step_of(values["start"]), _step_of(values["stop"])
        return [(start, float(values["amplitude"])), (stop, 0.0)] if stop > start else []


class StepCurrentSource(_CurrentSource, electrodes.StepCurrentSource):
    __doc__ = electrodes.StepCurrentSource.__doc__ + (
        "\n    On s2gate: a `steps` current; times go to the nearest step, the last amplitude of a step kept.\n"
    )
    translations = _identity(*electrodes.StepCurrentSource.default_parameters)
    _piecewise = True

    def _check(self, values):
        times = np.asarray(values.get("times", []), dtype=float)
        amplitudes = np.asarray(values.get("amplitudes", []), dtype=float)
        if times.shape != amplitudes.shape:
            raise ValueError("Step current: times and amplitudes must have the same length.")
        if not (times >= 0.0).all():
            raise ValueError("Step current cannot accept negative timestamps.")
        if not (np.diff(times) > 0.0).all():
            raise ValueError("Step current timestamps should be monotonically increasing.")
        # On the grid, the last amplitude given for a step kept (as PyNN's backends do).
        grid = np.rint(times / state.dt) * state.dt
        last = np.append(np.diff(grid) > 1e-9 * state.dt, True) if grid.size else np.array([], dtype=bool)
        values["times"], values["amplitudes"] = grid[last], amplitudes[last]

    def _changes(self, values) -> List[Tuple[int, float]]:
        return [(_step_of(t), float(a)) for t, a in zip(values["times"], values["amplitudes"])]


class ACSource(_CurrentSource, electrodes.ACSource):
    __doc__ = electrodes.ACSource.__doc__ + (
        "\n    On s2gate: a `sine` current, its phase at start; frequency and phase on 2^-32 of a turn.\n"
    )
    translations = _identity(*electrodes.ACSource.default_parameters)
    _piecewise = False

    def _procedural(self, values, factor, seed, start):
        frequency = _turns(float(values["frequency"]) * state.dt / 1000.0)
        # The phase at the source's own start, carried to where its era starts.
        phase = (_turns(float(values["phase"]) / 360.0) + frequency * (start - _step_of(values["start"]))) % 2**32
        amplitude, offset = _scaled(values["amplitude"], factor), _scaled(values["offset"], factor)
        return "sine", {"amplitude": amplitude, "offset": offset, "frequency": frequency, "phase": phase}


class NoisyCurrentSource(_CurrentSource, electrodes.NoisyCurrentSource):
    __doc__ = electrodes.NoisyCurrentSource.__doc__ + (
        "\n    On s2gate: a `noise` current, each cell its own counter-based draws from the simulation's"
        "\n    seed (reproducible on every engine and the board); dt a whole number of steps.\n"
    )
    translations = _identity(*electrodes.NoisyCurrentSource.default_parameters)
    _piecewise = False

    def __init__(self, rng=None, **parameters):
        if rng is not None:
            raise Unsupported(
                "NoisyCurrentSource(rng=...): s2gate draws a noisy current by its counter-based draws "
                "from the simulation's seed (setup(rng_seed=...)), the same on the twin and the board"
            )
        super().__init__(**parameters)

    def _check(self, values):
        interval = float(values["dt"]) / state.dt
        if interval < 0.5 or abs(interval - round(interval)) > 1e-6:
            raise ValueError(
                f"NoisyCurrentSource: dt {values['dt']} ms is not a multiple of the timestep {state.dt} ms"
            )

    def _procedural(self, values, factor, seed, start):
        interval = int(round(float(values["dt"]) / state.dt))
        mean, stdev = _scaled(values["mean"], factor), _scaled(values["stdev"], factor)
        return "noise", {"mean": mean, "stdev": stdev, "seed": seed, "interval": interval}
