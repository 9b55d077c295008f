"""s2gate.pynn against NEST itself: one PyNN script with no random input, run by both (NEST 3.10
and PyNN 0.13 from the package index into ``target/nest-venv``, as python/pynn_nest_benchmark.py
installs them), gives the same spikes in every cell."""

from __future__ import annotations

import json
import subprocess
import sys

from conftest import ROOT

sys.path.insert(0, str(ROOT / "python"))
from pynn_nest_benchmark import nest_python  # noqa: E402

# Conductance and current cells, delays under and past 7 steps (a relay chain), inhibition,
# current sources (DC, steps, AC, two into one cell, into current and conductance cells),
# alpha-shaped currents: every spike time in steps of 0.1 ms, per population and cell.
SCRIPT = r"""
import json, sys
if sys.argv[1] == "nest":
    import pyNN.nest as sim
else:
    import s2gate.pynn as sim
sim.setup(timestep=0.1, min_delay=0.1, max_delay=5.0, spike_precision="on_grid")
start = sim.Population(20, sim.SpikeSourceArray(spike_times=[1.0, 30.0]), label="start")
cond = [
    sim.Population(20, sim.IF_cond_exp(tau_m=10.0, tau_syn_E=1.0, tau_refrac=2.0, v_thresh=-55.0), label=f"cond{k}")
    for k in range(4)
]
curr = sim.Population(10, sim.IF_curr_exp(tau_m=12.0, tau_syn_E=2.0, tau_syn_I=4.0, v_thresh=-58.0), label="curr")
near, far = sim.StaticSynapse(weight=0.02, delay=0.5), sim.StaticSynapse(weight=0.02, delay=1.3)
sim.Projection(start, cond[0], sim.AllToAllConnector(), near)
sim.Projection(cond[0], cond[1], sim.AllToAllConnector(), far)
sim.Projection(cond[1], cond[2], sim.AllToAllConnector(), near)
sim.Projection(cond[2], cond[3], sim.AllToAllConnector(), far)
sim.Projection(cond[0], cond[3], sim.OneToOneConnector(), sim.StaticSynapse(weight=0.02, delay=2.2),
               receptor_type="inhibitory")
sim.Projection(cond[3], curr, sim.AllToAllConnector(), sim.StaticSynapse(weight=0.4, delay=0.8))
driven = sim.Population(4, sim.IF_curr_exp(tau_m=15.0, tau_refrac=2.0, v_thresh=-58.0), label="driven")
sim.DCSource(amplitude=1.2, start=5.0, stop=35.0).inject_into(driven[0:1])
sim.StepCurrentSource(times=[3.0, 20.0, 41.0], amplitudes=[0.9, 1.8, 0.0]).inject_into(driven[1:2])
sim.ACSource(start=2.0, stop=50.0, amplitude=0.8, offset=1.0, frequency=50.0, phase=20.0).inject_into(driven[2:3])
sim.DCSource(amplitude=0.8, start=10.0, stop=45.0).inject_into(driven[2:4])
pushed = sim.Population(3, sim.IF_cond_exp(tau_m=10.0, tau_refrac=2.0, v_thresh=-55.0), label="pushed")
sim.StepCurrentSource(times=[4.0, 30.0], amplitudes=[1.5, 0.5]).inject_into(pushed)
alpha = sim.Population(6, sim.IF_curr_alpha(tau_m=12.0, tau_syn_E=1.5, tau_syn_I=3.0, v_thresh=-60.0), label="alpha")
sim.Projection(cond[1], alpha, sim.AllToAllConnector(), sim.StaticSynapse(weight=0.3, delay=0.6))
sim.Projection(cond[2], alpha, sim.FromListConnector([(3 * j % 20, j) for j in range(6)]),
               sim.StaticSynapse(weight=-0.5, delay=1.1), receptor_type="inhibitory")
sim.DCSource(amplitude=0.4, start=12.0, stop=48.0).inject_into(alpha[0:3])
groups = cond + [curr, driven, pushed, alpha]
for g in groups:
    g.record("spikes")
sim.run(60.0)
out = {
    g.label: [[int(round(float(t) / 0.1)) for t in train.magnitude] for train in g.get_data().segments[0].spiketrains]
    for g in groups
}
sim.end()
print(json.dumps(out))
"""


def spikes_on(python, backend):
    done = subprocess.run([str(python), "-c", SCRIPT, backend], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_a_deterministic_network_gives_nests_spikes_in_every_cell():
    ours, nests = spikes_on(sys.executable, "s2gate"), spikes_on(nest_python(), "nest")
    assert all(any(train) for train in nests.values()), "every population fires on NEST"
    assert sum(len(t) for trains in nests.values() for t in trains) > 150
    assert ours == nests
