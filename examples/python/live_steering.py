"""A live steering loop: a robot-side controller that runs the sequence generator as a live job
over zenoh, listens to its decoded polar state, and reverses the rotation each time the activity
has gone once round, slowing down on the way back; then draws what it heard.

    S2_TOKEN=... S2_ZENOH=tcp/127.0.0.1:7448 python examples/python/live_steering.py --out figures/
"""

import argparse
import os
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import s2gate  # noqa: E402
from s2gate import seqgen  # noqa: E402
from s2gate.live import PolarState  # noqa: E402

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--out", default=".", help="folder for steering.png")
parser.add_argument("--steps", type=int, default=6000)
args = parser.parse_args()
out = pathlib.Path(args.out)
out.mkdir(parents=True, exist_ok=True)

nodes = 16
design = seqgen.design(nodes=nodes, steps=args.steps)
lab = s2gate.Lab(zenoh=[os.environ.get("S2_ZENOH", "tcp/127.0.0.1:7448")], prefix=os.environ.get("S2_PREFIX", "s2/sim"))
heard = []
reversals = []
with lab.live(design.job, target="sim", seqgen=design.spec, tick_us=200) as live:
    direction, travelled, last = "ascending", 0, None
    for event in live.events(timeout=30):
        if not isinstance(event, PolarState):
            continue
        heard.append(event)
        if last is not None:
            travelled += abs((event.node - last + nodes // 2) % nodes - nodes // 2)
        last = event.node
        if travelled >= nodes:  # once round: turn back, at half speed on the way back
            direction = "descending" if direction == "ascending" else "ascending"
            speed = 60 if direction == "descending" else 30
            live.seq_gen(direction=direction, speed=speed)
            reversals.append(event.step)
            travelled = 0
    status = live.status()
print(
    f"heard {len(heard)} polar states; reversed at steps {reversals}; "
    f"{status['live']['inputs_applied']} inputs applied, {status['live']['late_ticks']} late ticks"
)

steps = np.array([p.step for p in heard])
fig, ax = plt.subplots(figsize=(9, 3.5))
ax.plot(steps, [p.node for p in heard], ".", markersize=3)
for step in reversals:
    ax.axvline(step, color="0.7", linestyle="--")
ax.set_xlabel("step")
ax.set_ylabel("active node")
ax.set_title("live steering: reversed after each turn (dashed)")
fig.savefig(out / "steering.png", dpi=120, bbox_inches="tight")
print(f"wrote {out / 'steering.png'}")
raise SystemExit(0 if len(reversals) >= 2 else 1)
