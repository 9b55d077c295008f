"""The paper's sequence generator, as ``s2 seqgen`` has it: design, tune, fit, decode.

Every function takes the CLI's free parameters and control as keyword arguments, with its
defaults: ``nodes=16, t_isi=10, theta=1.0, eps=0.01, steps=2000, kick=0, kicks=[(step, node)],
direction="ascending", switches=[(step, direction)], speed_isi=20 (or one per node), dwell=None
(wanted steps per node instead of speed_isi), radius_isi=10 (or one per node),
record_voltages=False, handover_inhibition=True``. A bad value raises
:class:`~s2gate.errors.SeqGenError` naming it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, List, Optional, Sequence, Union

import numpy as np

from . import _native
from .result import Result, Trajectory
from .spec import _per_neuron


def _request(params: dict) -> str:
    out = {}
    for key, value in params.items():
        if value is None:
            continue
        if key in ("kicks", "switches"):
            value = [list(pair) for pair in value]
        else:
            value = _per_neuron(value)
        out[key] = value
    return json.dumps(out)


@dataclass(frozen=True)
class Design:
    """A designed sequence generator: ``job`` (its JSON object, ready to run or submit),
    ``spec`` (what a live job's ``seqgen`` takes), ``tuning`` (every value the rules derived)
    and ``speed_isi`` (the rotation drive, from ``dwell`` where one was wanted)."""

    job: dict
    spec: dict
    tuning: dict
    speed_isi: Any

    @classmethod
    def _of(cls, data: dict) -> "Design":
        return cls(data["job"], data["spec"], data["tuning"], data["speed_isi"])


def design(**params: Any) -> Design:
    """Build the sequence generator by the paper's tuning rules (``s2 seqgen design``)."""
    return Design._of(json.loads(_native.seqgen_design(_request(params))))


@dataclass(frozen=True)
class Tuning:
    """Tuning curves (``s2 seqgen tune``): per modulatory ISI, the dwell and readout rate;
    ``shape`` is the offset-exponential fit of the dwell curve (or ``None``)."""

    curve: List[dict]
    shape: Optional[dict]

    @property
    def isi(self) -> np.ndarray:
        """The ISIs of the curve."""
        return np.array([p["isi"] for p in self.curve])

    @property
    def dwell(self) -> np.ndarray:
        """Mean dwell per ISI (NaN where none was complete)."""
        return np.array([np.nan if p["dwell"] is None else p["dwell"] for p in self.curve], dtype=float)

    @property
    def readout_rate(self) -> np.ndarray:
        """Readout spikes per step per ISI (NaN where none)."""
        return np.array([np.nan if p["readout_rate"] is None else p["readout_rate"] for p in self.curve], dtype=float)

    @property
    def clean(self) -> np.ndarray:
        """Whether the rotation was clean at each ISI."""
        return np.array([p["clean_rotation"] for p in self.curve], dtype=bool)


def tune(**params: Any) -> Tuning:
    """The design's tuning curves, from one batch run of 45 copies."""
    data = json.loads(_native.seqgen_tune(_request(params)))
    return Tuning(data["curve"], data["shape"])


def plot_tuning(tuning: Tuning, ax=None):
    """Both tuning curves (``s2 seqgen tune --plot``); returns the axes."""
    from .plots import tuning as draw

    return draw(tuning, ax=ax)


@dataclass(frozen=True)
class Fit:
    """A fit of per-node readout ISIs to a target shape (``s2 seqgen fit``): ``isis`` per node,
    ``targets`` and ``achieved`` radii, their ``mse``, and ``design``, the sequence generator with
    the fitted ISIs; ``fit_ms`` is the time the batched grid search took."""

    targets: np.ndarray
    isis: List[int]
    achieved: np.ndarray
    mse: float
    max_rate: float
    fit_ms: float
    design: Design

    def plot(self, ax=None, title: Optional[str] = None):
        """Target (dashed) and achieved radii per node, as ``s2 seqgen fit --plot``."""
        from .plots import polar

        nodes = len(self.targets)
        phi = 2 * np.pi * np.arange(nodes) / nodes
        title = title or f"fit — N={nodes}, MSE {self.mse:.4f}"
        return polar(phi, self.achieved, title=title, target=(phi, self.targets), ax=ax)


def fit(shape: Union[str, Sequence[float], np.ndarray], **params: Any) -> Fit:
    """Fit the readout to ``shape``: ``"circle"``, ``"rose:P"``, ``"harmonic:K,A"``, or one
    radius per node."""
    if isinstance(shape, str):
        raw = _native.seqgen_fit(_request(params), shape=shape)
    else:
        raw = _native.seqgen_fit(_request(params), radii=[float(r) for r in np.asarray(shape, dtype=float).ravel()])
    data = json.loads(raw)
    f = data["fit"]
    return Fit(
        np.array(f["targets"]),
        f["isis"],
        np.array(f["achieved"]),
        f["mse"],
        f["max_rate"],
        data["fit_ms"],
        Design._of(data["design"]),
    )


def decode(result: Result, nodes: Optional[int] = None) -> Trajectory:
    """The polar trajectory of a sequence-generator run (``s2 seqgen decode``)."""
    return result.decode(nodes)
