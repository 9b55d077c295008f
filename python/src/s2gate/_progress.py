"""One tqdm bar in steps, for local runs and for jobs of the services."""

from __future__ import annotations

from typing import Optional


class StepBar:
    """A bar of ``total`` steps, made at the first :meth:`show`; ``close`` ends it."""

    def __init__(self) -> None:
        try:
            from tqdm.auto import tqdm
        except ImportError as error:  # pragma: no cover - only without the extra
            raise ImportError("progress=True needs tqdm: pip install 's2gate[progress]'") from error
        self._tqdm = tqdm
        self._bar = None

    def show(self, done: int, total: int, state: Optional[str] = None) -> None:
        """``done`` of ``total`` steps, and the job's state if it has one."""
        if self._bar is None:
            self._bar = self._tqdm(total=total, unit="step", unit_scale=True)
        if state is not None:
            self._bar.set_description(state)
        self._bar.update(max(min(done, total) - self._bar.n, 0))

    def __call__(self, done: int, total: int) -> None:
        self.show(done, total)

    def close(self) -> None:
        """End the bar."""
        if self._bar is not None:
            self._bar.close()
