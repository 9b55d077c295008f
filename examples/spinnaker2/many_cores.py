"""A chain of 160 small lif populations: py-spinnaker2 gives every population a PE of its own,
so the chain needs more PEs than one chip's 148 and runs on a board of several chips
(``python -m s2gate.spinnaker2 many_cores.py chip48`` for a 48-node board of the lab)."""

import sys

from common import backend, report
from spinnaker2 import hardware, snn

T, links = 400, 160
net = snn.Network("chain")
kick = snn.Population(4, "spike_list", {0: [1]}, "kick")
chain = [
    snn.Population(4, "lif", {"threshold": 1.0, "alpha_decay": 0.5}, f"link{k}", record=["spikes"])
    for k in range(links)
]
net.add(kick, *chain, snn.Projection(kick, chain[0], [[0, 0, 2, 0]]))
for pre, post in zip(chain, chain[1:]):
    net.add(snn.Projection(pre, post, [[0, 0, 2, 1]]))
hw = hardware.SpiNNcloud48NodeBoard() if sys.argv[1:2] == ["chip48"] else backend()
hw.run(net, T)
report([chain[0], chain[-1]])
