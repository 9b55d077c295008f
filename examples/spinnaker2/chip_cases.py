"""Small networks whose chip results are documented (py-spinnaker2 v0.8.2 on a 48-node board,
against its Brian2 backend): inputs on the threshold, a constant i_offset without leak in
binary32, delays, excitation and inhibition on one neuron, lif_curr_exp layers and refractory
periods, alif, a lif chain, and a delay line."""

from common import backend, report
from spinnaker2 import snn

T = 60
net = snn.Network("cases")
recorded = []


def stim(name, spikes):
    p = snn.Population(size=len(spikes), neuron_model="spike_list", params=dict(enumerate(spikes)), name=name)
    net.add(p)
    return p


def pop(name, model, params, size=1):
    p = snn.Population(size=size, neuron_model=model, params=params, name=name, record=["spikes", "v"])
    net.add(p)
    recorded.append(p)
    return p


def proj(pre, post, conns):
    net.add(snn.Projection(pre=pre, post=post, connections=conns))


s = stim("sA", [[1, 5, 10]])
A = pop("A_lif_basic", "lif", {"threshold": 1.0, "alpha_decay": 0.9})
proj(s, A, [[0, 0, 2, 0]])
s = stim("sB", [[3]])
proj(s, pop("B_lif_equal_thr", "lif", {"threshold": 1.0, "alpha_decay": 0.5}), [[0, 0, 1, 0]])
s = stim("sC", [[2]])
proj(s, pop("C_lif_delay3", "lif", {"threshold": 4.0, "alpha_decay": 0.8}), [[0, 0, 5, 3]])
pop("D_lif_ioffset", "lif", {"threshold": 1.0, "alpha_decay": 1.0, "i_offset": 0.3})
s = stim("sE", [[2, 3, 4, 5, 6], [3, 4]])
proj(s, pop("E_lif_exc_inh", "lif", {"threshold": 5.0, "alpha_decay": 0.9}), [[0, 0, 3, 0], [1, 0, -2, 0]])
s = stim("sF", [[2]])
cexp = {"threshold": 5.0, "alpha_decay": 0.8, "exc_decay": 0.5, "inh_decay": 0.5, "t_refract": 0}
F1 = pop("F1_cexp_layer1", "lif_curr_exp", cexp)
F2 = pop("F2_cexp_layer2", "lif_curr_exp", cexp)
proj(s, F1, [[0, 0, 10, 0]])
proj(F1, F2, [[0, 0, 10, 0]])
pop(
    "G_cexp_refract",
    "lif_curr_exp",
    {"threshold": 1.0, "alpha_decay": 0.9, "i_offset": 0.6, "t_refract": 3, "reset": "reset_to_v_reset"},
)
pop(
    "H_alif",
    "alif",
    {
        "threshold": 2.0,
        "alpha_decay": 0.9,
        "i_offset": 1.5,
        "threshold_adp_inc": 0.4,
        "threshold_adp_decay": 0.97,
        "t_refract": 0,
        "reset": "reset_to_v_reset",
    },
)
proj(A, pop("I_lif_layer2", "lif", {"threshold": 1.0, "alpha_decay": 0.5}), [[0, 0, 2, 0]])
# A delay line: one input at step 5 through delays 0..7.
s = stim("sJ", [[5]])
proj(s, pop("J_delay_line", "lif", {"threshold": 1.0, "alpha_decay": 0.9}, size=8), [[0, i, 2, i] for i in range(8)])
backend().run(net, T)
report(recorded)
