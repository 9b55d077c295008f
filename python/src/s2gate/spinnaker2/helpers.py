"""py-spinnaker2's ``helpers`` that scripts use to read results."""

from __future__ import annotations

from typing import Dict, Iterable, Optional, Tuple

import numpy as np


def spike_times_dict_to_arrays(spike_times: Dict[int, Iterable[int]]) -> Tuple[np.ndarray, np.ndarray]:
    """``(indices, times)``: one entry per spike, for ``plot(times, indices, "|")``."""
    indices, times = [], []
    for neuron, steps in spike_times.items():
        steps = list(steps)
        indices.extend([neuron] * len(steps))
        times.extend(steps)
    return np.asarray(indices, dtype=int), np.asarray(times, dtype=int)


def spike_times_to_matrix(
    spike_times: Dict[int, Iterable[int]], n_timesteps: int, n_neurons: Optional[int] = None
) -> np.ndarray:
    """0/1 matrix of neurons × steps (``matrix[:, t]`` is step t's spikes); neurons up to the
    largest index given, or ``n_neurons``."""
    size = n_neurons if n_neurons is not None else max((int(n) + 1 for n in spike_times), default=0)
    matrix = np.zeros((size, int(n_timesteps)), dtype=int)
    for neuron, steps in spike_times.items():
        for t in steps:
            if 0 <= t < n_timesteps:
                matrix[int(neuron), int(t)] = 1
    return matrix
