"""One lif neuron fed by two inputs, an excitatory (weight 4, delay 1) and an inhibitory one
(weight -3, delay 2), as py-spinnaker2's first script has it."""

from common import backend, report
from spinnaker2 import helpers, snn

stim = snn.Population(size=2, neuron_model="spike_list", params={0: [1, 4, 9, 11], 1: [20, 30]}, name="stim")
neuron = snn.Population(
    size=1,
    neuron_model="lif",
    params={"threshold": 10.0, "alpha_decay": 0.9, "i_offset": 0.0, "v_reset": 0.0, "reset": "reset_to_v_reset"},
    name="pop1",
    record=["spikes", "v"],
)
conns = [[0, 0, 4, 1], [1, 0, -3, 2]]
net = snn.Network("my network")
net.add(stim, neuron, snn.Projection(pre=stim, post=neuron, connections=conns))
backend().run(net, 50)
indices, times = helpers.spike_times_dict_to_arrays(neuron.get_spikes())
print("spike times", times.tolist())
report([neuron])
