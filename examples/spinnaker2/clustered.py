"""A clustered excitatory/inhibitory network in the manner of py-spinnaker2's clustered SNN
example: lif_curr_exp neurons driven by Poisson input, excitation strong within each cluster,
inhibition from one shared inhibitory population, so that clusters take turns."""

import numpy as np
from common import backend, report
from spinnaker2 import snn

T, clusters, per_cluster, n_inh = 400, 4, 20, 20
rng = np.random.default_rng(11)
n_exc = clusters * per_cluster
cell = {
    "threshold": 10.0,
    "alpha_decay": 0.9,
    "exc_decay": 0.8,
    "inh_decay": 0.8,
    "t_refract": 2,
    "reset": "reset_to_v_reset",
}
noise = snn.Population(n_exc + n_inh, "poisson_process", {"p": 0.05, "seed": 3}, "noise")
exc = snn.Population(n_exc, "lif_curr_exp", cell, "exc", record=["spikes"])
inh = snn.Population(n_inh, "lif_curr_exp", cell, "inh", record=["spikes"])


def sparse(n_pre, n_post, p, weight, same=None):
    rows = []
    for i in range(n_pre):
        for j in range(n_post):
            q = p[0] if same is not None and same(i, j) else p[1] if same is not None else p
            if rng.random() < q:
                rows.append([i, j, weight, int(rng.integers(0, 4))])
    return rows


same_cluster = lambda i, j: i // per_cluster == j // per_cluster  # noqa: E731
net = snn.Network("clustered")
net.add(
    noise,
    exc,
    inh,
    snn.Projection(noise, exc, [[i, i, 4, 0] for i in range(n_exc)]),
    snn.Projection(noise, inh, [[n_exc + i, i, 4, 0] for i in range(n_inh)]),
    snn.Projection(exc, exc, sparse(n_exc, n_exc, (0.5, 0.02), 3, same_cluster)),
    snn.Projection(exc, inh, sparse(n_exc, n_inh, 0.3, 3)),
    snn.Projection(inh, exc, sparse(n_inh, n_exc, 0.5, -6)),
)
backend().run(net, T)
counts = [
    sum(len(exc.get_spikes().get(i, [])) for i in range(k * per_cluster, (k + 1) * per_cluster))
    for k in range(clusters)
]
print("spikes per cluster", counts, "inhibitory", sum(len(v) for v in inh.get_spikes().values()))
report([exc, inh])
