"""The CLI's figures with matplotlib (``pip install s2gate[plots]``): the same colour per
population, trajectories coloured by time, the same truncation of very large rasters."""

from __future__ import annotations

from typing import TYPE_CHECKING, Optional, Sequence

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from .result import Result, Trajectory
    from .seqgen import Tuning

#: The CLI's colours by population index, so a population keeps its colour in every plot.
PALETTE = ["#1f77b4", "#d62728", "#9467bd", "#2ca02c", "#ff7f0e", "#8c564b", "#e377c2", "#17becf"]

#: Most spikes drawn in one raster (the CLI's limit); beyond it the title says it is truncated.
MAX_DRAWN_SPIKES = 200_000

#: Most voltage traces drawn in one plot.
MAX_DRAWN_TRACES = 8


def _pyplot():
    try:
        import matplotlib.pyplot as plt
    except ImportError as error:  # pragma: no cover - exercised only without the extra
        raise ImportError("plots need matplotlib: pip install 's2gate[plots]'") from error
    return plt


def _axes(ax, polar: bool = False):
    if ax is not None:
        return ax
    plt = _pyplot()
    _, ax = plt.subplots(figsize=(8, 4.5) if not polar else (6, 6), subplot_kw={"projection": "polar"} if polar else {})
    return ax


def raster(result: "Result", ax=None, markersize: float = 2.0):
    """Spike raster: one row per neuron, populations stacked in network order."""
    ax = _axes(ax)
    offsets = np.concatenate([[0], np.cumsum(result.sizes)])
    drawn = result.all_spikes[:MAX_DRAWN_SPIKES]
    for index, name in enumerate(result.populations):
        mine = drawn[drawn[:, 1] == index]
        if len(mine) == 0:
            continue
        ax.plot(
            mine[:, 0],
            offsets[index] + mine[:, 2],
            "|",
            color=PALETTE[index % len(PALETTE)],
            markersize=markersize,
            label=name,
        )
    title = f"{result.job_name} — {len(result.all_spikes)} spikes in {result.steps} steps"
    if len(result.all_spikes) > MAX_DRAWN_SPIKES:
        title += f" (first {MAX_DRAWN_SPIKES} drawn)"
    ax.set_title(title)
    ax.set_xlabel("step")
    ax.set_ylabel("neuron (populations stacked)")
    ax.set_xlim(0, max(result.steps, 1))
    ax.set_ylim(-0.5, max(offsets[-1], 1) - 0.5)
    if len(drawn):
        ax.legend(loc="upper right", fontsize="small", markerscale=4)
    return ax


def voltages(result: "Result", ax=None):
    """The recorded membrane voltages over time, coloured by population."""
    ax = _axes(ax)
    traces = [(p, n, v) for p, by_neuron in result.voltages.items() for n, v in by_neuron.items()]
    for population, neuron, values in traces[:MAX_DRAWN_TRACES]:
        index = result.populations.index(population)
        ax.plot(
            np.arange(len(values)),
            values,
            color=PALETTE[index % len(PALETTE)],
            linewidth=1,
            label=f"{population}[{neuron}]",
        )
    title = f"{result.job_name} — membrane voltages"
    if len(traces) > MAX_DRAWN_TRACES:
        title += f" ({MAX_DRAWN_TRACES} of {len(traces)} traces drawn)"
    ax.set_title(title)
    ax.set_xlabel("step")
    ax.set_ylabel("v")
    if traces:
        ax.legend(loc="upper right", fontsize="small")
    return ax


def polar(
    phi: Sequence[float],
    r: Sequence[float],
    title: str = "",
    target: Optional[Sequence[Sequence[float]]] = None,
    steps=None,
    ax=None,
):
    """A polar trajectory, coloured by time (``steps``), with a dashed ``target`` (phi, r) if given."""
    ax = _axes(ax, polar=True)
    phi, r = np.asarray(phi, dtype=float), np.asarray(r, dtype=float)
    if target is not None:
        t_phi, t_r = (np.asarray(a, dtype=float) for a in target)
        ax.plot(np.append(t_phi, t_phi[:1]), np.append(t_r, t_r[:1]), "--", color="0.5", label="target")
    if len(phi):
        colour = np.asarray(steps if steps is not None else np.arange(len(phi)), dtype=float)
        ax.plot(phi, r, color="0.8", linewidth=0.8, zorder=1)
        points = ax.scatter(phi, r, c=colour, cmap="viridis", s=14, zorder=2, label="achieved")
        if steps is not None:
            ax.figure.colorbar(points, ax=ax, pad=0.1, label="step")
    ax.set_ylim(0, max(1.05, float(np.max(r)) * 1.05 if len(r) else 1.05))
    ax.set_title(title)
    if target is not None:
        ax.legend(loc="lower right", fontsize="small")
    return ax


def polar_trajectory(trajectory: "Trajectory", title: str = "", ax=None):
    """A decoded run's complete dwells, coloured by their start step (``s2 seqgen decode --plot``)."""
    keep = trajectory.complete
    return polar(trajectory.phi[keep], trajectory.r[keep], title=title, steps=trajectory.step_start[keep], ax=ax)


def tuning(curves: "Tuning", ax=None):
    """Both tuning curves (``s2 seqgen tune --plot``): modulatory ISI → dwell, and → readout rate."""
    ax = _axes(ax)
    isi, dwell, clean = curves.isi, curves.dwell, curves.clean
    ax.plot(isi, dwell, "-", color=PALETTE[0], label="dwell (steps)")
    ax.plot(isi[~clean], dwell[~clean], "x", color=PALETTE[1], label="rotation not clean")
    ax.set_xlabel("modulatory ISI (steps)")
    ax.set_ylabel("dwell per node (steps)", color=PALETTE[0])
    other = ax.twinx()
    other.plot(isi, curves.readout_rate, "-", color=PALETTE[3], label="readout rate")
    other.set_ylabel("readout spikes per step", color=PALETTE[3])
    ax.set_title("tuning curves")
    ax.legend(loc="upper left", fontsize="small")
    return ax
