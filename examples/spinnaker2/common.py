"""What the example scripts share: the backend from the command line, and the results as JSON.

Each script runs as py-spinnaker2 would run it: ``python -m s2gate.spinnaker2 SCRIPT [chip|twin]
[OUT.json]``; ``chip`` is a board of the lab ($S2_URL, $S2_TOKEN), ``twin`` (the default) the CPU
fallback in this process.
"""

import json
import sys

from spinnaker2 import brian2_sim, hardware


def backend():
    """The backend the command line asks for."""
    which = sys.argv[1] if len(sys.argv) > 1 else "twin"
    return hardware.SpiNNaker2Chip() if which == "chip" else brian2_sim.Brian2Backend()


def report(populations):
    """Print each population's spikes; write spikes and voltages to the JSON file given."""
    out = {}
    for p in populations:
        spikes = p.get_spikes() if "spikes" in p.record else {}
        voltages = p.get_voltages() if "v" in p.record else {}
        out[p.name] = {
            "spikes": {str(k): v for k, v in sorted(spikes.items())},
            "v": {str(k): [float(x) for x in v] for k, v in sorted(voltages.items())},
        }
        print(p.name, {k: v for k, v in sorted(spikes.items())})
    if len(sys.argv) > 2:
        with open(sys.argv[2], "w") as f:
            json.dump(out, f)
