"""The paper's one-shot trajectory fit, end to end: design a 32-node sequence generator, fit its
readout to a five-petal rose, run it on the CPU twin here and on the lab's board, check that both
gave the same spikes, and draw the rose.

    S2_URL=http://127.0.0.1:8080 S2_TOKEN=... python examples/python/rose_fit.py --out figures/
"""

import argparse
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import s2gate  # noqa: E402
from s2gate import seqgen  # noqa: E402

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--out", default=".", help="folder for rose.png")
parser.add_argument("--target", default="board", help="where the lab runs it: board, sim or any")
args = parser.parse_args()
out = pathlib.Path(args.out)
out.mkdir(parents=True, exist_ok=True)

fit = seqgen.fit("rose:5", nodes=32, steps=3400)
print(f"fit rose:5 at N=32: MSE {fit.mse:.5f} in {fit.fit_ms:.0f} ms; readout ISIs {fit.isis}")

here = s2gate.run(fit.design.job)
lab = s2gate.Lab()  # $S2_URL and $S2_TOKEN
job = lab.submit(fit.design.job, target=args.target)
there = job.wait(timeout=120).result()
same = np.array_equal(here.all_spikes, there.all_spikes)
print(
    f"{len(here.all_spikes)} spikes here, {len(there.all_spikes)} on {job.status()['runs_on']}: "
    f"{'identical' if same else 'DIFFERENT'}"
)

fig, (left, right) = plt.subplots(1, 2, figsize=(11, 5), subplot_kw={"projection": "polar"})
fit.plot(ax=left, title=f"fit rose:5 — MSE {fit.mse:.4f}")
there.plot_polar(ax=right)
right.set_title(f"run on {job.status()['runs_on']}")
fig.savefig(out / "rose.png", dpi=120, bbox_inches="tight")
print(f"wrote {out / 'rose.png'}")
raise SystemExit(0 if same else 1)
