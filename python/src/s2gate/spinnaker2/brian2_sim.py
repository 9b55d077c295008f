"""py-spinnaker2's CPU fallback, ``brian2_sim.Brian2Backend``, here s2gate's twin in this process:
bit for bit the board's results, where py-spinnaker2's Brian2 backend differs from the chip
(docs/SPINNAKER2.md)."""

from __future__ import annotations

from .. import run as run_on_twin
from .models import Unsupported
from .snn import Network, run_job


class Brian2Backend:
    """Runs a network on s2gate's CPU twin, in this process."""

    def run(self, net: Network, time_steps: int, quantize_weights: bool = True, **chip_options) -> None:
        """Run ``net`` for ``time_steps`` steps and fill its populations. The chip's options
        (``sys_tick_in_s``, ``mapping_only``, …) are accepted and have no effect, as in
        py-spinnaker2's backend; ``quantize_weights=False`` is refused: the chip, and so the
        twin, adds integer weights."""
        if not quantize_weights:
            raise Unsupported(
                "quantize_weights=False: s2gate runs the chip's integer weights", field="quantize_weights"
            )
        run_job(net, time_steps, run_on_twin)
