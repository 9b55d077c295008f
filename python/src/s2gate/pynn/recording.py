"""Recording: what the last run gave, in PyNN's units (ms, mV), for neo."""

from __future__ import annotations

import numpy as np
from pyNN import recording

from . import simulator
from .simulator import Unsupported


class Recorder(recording.Recorder):
    """What a population recorded, read from the last run's result for PyNN's neo output."""

    _simulator = simulator

    def _record(self, variable, new_ids, sampling_interval=None):
        # What is recorded is read when the next run builds its job; a signal's sampling
        # interval is a whole number of steps, taken from every step's values.
        if variable.name in ("gsyn_exc", "gsyn_inh"):
            raise Unsupported(
                f"recording {variable.name}: s2gate records spikes and membrane voltages, not synaptic conductances"
            )
        if sampling_interval is not None and variable.name != "spikes":
            self._sampling_steps(sampling_interval)
            self.sampling_interval = sampling_interval

    @staticmethod
    def _sampling_steps(interval: float) -> int:
        steps = interval / simulator.state.dt
        if steps < 1 or abs(steps - round(steps)) > 1e-9:
            raise Unsupported(
                f"sampling_interval={interval} ms: s2gate samples every step, so a whole number of "
                f"timesteps of {simulator.state.dt} ms"
            )
        return int(round(steps))

    def _result_spikes(self):
        result = simulator.state.result
        if result is None:
            return None
        return result.spikes[simulator.population_name(self.population)]

    def _first_step(self) -> int:
        """The step from which this recorder gives data: 0, or where ``get_data(clear=True)`` last
        cleared it (PyNN's recording start)."""
        return simulator.state.steps(float(self._recording_start_time.rescale("ms").magnitude))

    def _get_spiketimes(self, ids, clear=False):
        """Every spike of the recorded ``ids`` since the recording start, as PyNN's (ids, times)
        pair: neo makes all the spike trains from it at once."""
        spikes = self._result_spikes()
        if spikes is None:
            return np.array([], dtype=int), np.array([])
        kept = spikes.times >= self._first_step()
        indices = np.asarray(self.population.id_to_index([int(i) for i in ids]) if len(ids) else [], dtype=np.int64)
        recorded = np.zeros(self.population.size, dtype=bool)
        recorded[indices.reshape(-1)] = True
        kept &= recorded[spikes.ids]
        global_ids = np.asarray(self.population.all_cells, dtype=np.int64)[spikes.ids[kept]]
        # A spike of step k is stamped at the step's end, (k + 1)·dt, as NEST's grid has it.
        return global_ids, (spikes.times[kept].astype(float) + 1.0) * simulator.state.dt

    def _get_all_signals(self, variable, ids, clear=False):
        result = simulator.state.result
        name = simulator.population_name(self.population)
        scale, v_rest = simulator.state.scales.get(id(self.population), (1.0, None))
        columns = []
        first, every = self._first_step(), self._sampling_steps(self.sampling_interval)
        initial = _initial_values(name, self.population.size) if result is not None else None
        for i in ids:
            index = self.population.id_to_index(int(i))
            # PyNN's samples: the initial membrane at t = 0, then step k's (after its inputs, and
            # its reset if it fired) at (k + 1)·dt, the end of the step.
            if initial is None:
                values = np.array([])
            else:
                values = np.concatenate([[initial[index]], result.voltages[name][index]]).astype(float)
            if v_rest is not None:
                # The membrane in the model's units is c·(V − v_rest): back to mV.
                values = values / scale + np.broadcast_to(v_rest, (self.population.size,))[index]
            columns.append(values[first::every])
        if not columns:
            return np.zeros((0, 0)), None
        return np.vstack(columns).T, None

    def _local_count(self, variable, filter_ids=None):
        spikes = self._result_spikes()
        per_neuron = np.zeros(self.population.size, dtype=np.int64)
        if spikes is not None:
            kept = spikes.times >= self._first_step()
            per_neuron = np.bincount(spikes.ids[kept], minlength=self.population.size)
        ids = [int(i) for i in self.filter_recorded(variable, filter_ids)]
        return {i: int(per_neuron[self.population.id_to_index(i)]) for i in ids}

    def _clear_simulator(self):
        pass

    def _reset(self):
        pass


def _initial_values(population: str, size: int) -> np.ndarray:
    """Each neuron's initial membrane in the model's units (binary32), as the last run's job
    gives it."""
    for spec in simulator.state.job["network"]["populations"]:
        if spec["name"] == population:
            v_init = spec.get("params", {}).get("v_init", 0.0)
            return np.broadcast_to(np.asarray(v_init, dtype=np.float32), (size,))
    raise KeyError(population)
