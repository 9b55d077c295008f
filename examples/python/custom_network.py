"""A network of one's own, built with the builders: a ring of 8 LIF neurons that pass a spike
along (each excites the next), with global inhibition and a Poisson source that starts it;
run on the CPU twin, checked against the slow reference engine, and drawn as a raster.

    python examples/python/custom_network.py --out figures/
"""

import argparse
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import s2gate  # noqa: E402
from s2gate import JobSpec, Network, Population  # noqa: E402

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--out", default=".", help="folder for ring.png")
args = parser.parse_args()
out = pathlib.Path(args.out)
out.mkdir(parents=True, exist_ok=True)

net = Network()
source = net.add(Population.spike_source("source", 1, record_spikes=True))
ring = net.add(Population.lif("ring", 8, theta=1.0, beta=0.5, alpha_exc=0.5, alpha_inh=0.3, refractory=3))
ring.record_voltages = [0, 1]
net.connect(source, ring, s2gate.synapses(pre=[0], post=[0], weight=[4]))
net.connect(ring, ring, s2gate.ring_shift(offset=1, weight=3, delay=1))
net.connect(ring, ring, s2gate.all_to_all(weight=1), receptor="inh")
job = JobSpec(
    net,
    steps=500,
    batch_steps=50,
    name="8-node relay ring",
    stimulus=[s2gate.poisson("source", p=0.05, seed=7, stop=60)],
)

s2gate.validate(job)
result = s2gate.run(job)
reference = s2gate.run(job, engine="reference")
same = np.array_equal(result.all_spikes, reference.all_spikes)
ring_spikes = result.spikes["ring"]
print(
    f"{len(ring_spikes.times)} ring spikes; neurons in firing order: {ring_spikes.ids[:12].tolist()}; "
    f"reference engine {'identical' if same else 'DIFFERENT'}"
)

fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
result.plot_raster(ax=top)
result.plot_voltages(ax=bottom)
fig.savefig(out / "ring.png", dpi=120, bbox_inches="tight")
print(f"wrote {out / 'ring.png'}")
raise SystemExit(0 if same and len(ring_spikes.times) > 8 else 1)
