"""The chip's other models: Izhikevich neurons, lif_prob with a seed, Poisson sources with a
refractory period (Tref), and QUBO neurons solving a Max-Cut, as py-spinnaker2 writes them."""

import numpy as np
from common import backend, report
from spinnaker2 import helpers, snn

T = 300
net = snn.Network("models")
kick = snn.Population(1, "spike_list", {0: [100]}, "kick")
cortex = snn.Population(
    2,
    "izhikevich",
    {
        "recovery_decay": 0.02,
        "recovery_sensitivity": 0.2,
        "v_reset": [-65.0, -50.0],
        "reset_recovery_increment": [8.0, 2.0],
        "i_offset": 10.0,
        "v_init": -65.0,
    },
    "cortex",
    record=["spikes", "v"],
)
stochastic = snn.Population(
    4,
    "lif_prob",
    {"threshold": 1.0, "alpha_decay": 0.5, "i_offset": 0.6, "firing_prob": [1.0, 0.5, 0.25, 0.1], "seed": 2026},
    "stochastic",
    record=["spikes"],
)
poisson = snn.Population(50, "poisson_process", {"p": 0.2, "Tref": 3, "seed": 7}, "poisson")
relay = snn.Population(50, "lif_no_delay", {"threshold": 1.0, "alpha_decay": 0.0}, "relay", record=["spikes"])
# py-spinnaker2's Max-Cut graph: Q is +1 between neighbours, -degree on the diagonal.
edges = [(i, (i + 1) % 8) for i in range(8)] + [(0, 2), (1, 5), (3, 6), (4, 7), (2, 5)]
Q = np.zeros((8, 8), dtype=int)
for i, j in edges:
    Q[i, j] = Q[j, i] = 1
np.fill_diagonal(Q, -Q.sum(axis=1))
qubo = snn.Population(
    8,
    "qubo_neuron",
    {"threshold": 0.15, "alpha_decay": 0.5, "reset": "reset_to_v_reset", "v_reset": 0.0, "seed": 7},
    "qubo",
    record=["spikes"],
)
indices = np.nonzero(Q)
net.add(
    kick,
    cortex,
    stochastic,
    poisson,
    relay,
    qubo,
    snn.Projection(kick, cortex, [[0, 0, 15, 0], [0, 1, 15, 0]]),
    snn.Projection(poisson, relay, [[i, i, 2, 0] for i in range(50)]),
    snn.Projection(qubo, qubo, np.column_stack((indices[0], indices[1], Q[indices], np.zeros_like(Q[indices])))),
)
backend().run(net, T)
states = helpers.spike_times_to_matrix(qubo.get_spikes(), T, n_neurons=8)
cuts = [sum(states[i, t] != states[j, t] for i, j in edges) for t in range(T)]
print("best cut", max(cuts), "of", len(edges), "edges")
report([cortex, stochastic, relay, qubo])
