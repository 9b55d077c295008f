"""py-spinnaker2's ``hardware``: ``SpiNNaker2Chip`` and ``SpiNNcloud48NodeBoard`` submit to the
lab's boards through s2gate's service (URL and token from ``$S2_URL`` and ``$S2_TOKEN``, as the
rest of the package), and fill the populations with the results (docs/SPINNAKER2.md)."""

from __future__ import annotations

import warnings
import weakref
from typing import List, Optional

from .. import errors
from ..lab import Lab, Session
from .models import Unsupported
from .snn import Network, run_job

#: Lab members in these states take no new jobs.
_UNAVAILABLE = ("silent", "draining", "quarantined")

#: A board's session closes after this long without a run (``hw.run`` in a loop keeps it).
SESSION_IDLE_S = 60.0


def _close_quietly(session: Session) -> None:
    try:
        session.close()
    except errors.S2Error:
        pass  # Closed already (idle), or the service is gone: nothing is held either way.


class _Board:
    """A lab board of ``CHIPS`` chips: ``machine_name`` picks the lab's gateway of that name;
    without it the lab chooses. ``eth_ip``, ``stm_ip`` and ``experiment_backend_type`` address
    a board directly, which a shared lab does not: they are accepted and unused. ``lab``
    (s2gate's) is the lab to submit to; by default ``Lab()`` from the environment.

    After ``run(..., mapping_only=True)``, ``mapping`` holds where the network sat (s2gate's
    mapping report: PEs, chips and memory per population).

    ``run`` holds the board in a session of the lab's (opened at the first run, kept while runs
    follow within ``SESSION_IDLE_S``, closed by ``close()`` or when the object goes): runs in a
    loop then start at once, without queueing behind other users' jobs, and the network stays on
    the board between them. Where the lab grants no session (``max_sessions_per_user``), runs go
    through the queue, with a warning."""

    #: The board kind the class stands for, as s2gate names it (``"1"``, ``"48"``).
    BOARD = "1"

    def __init__(
        self,
        eth_ip: Optional[str] = None,
        machine_name: Optional[str] = None,
        experiment_backend_type=None,
        stm_ip: Optional[str] = None,
        lab: Optional[Lab] = None,
    ):
        self.machine_name = machine_name
        self.mapping: Optional[dict] = None
        self._lab = lab
        self._session: Optional[Session] = None

    def _held(self, lab: Lab, target: str) -> Optional[Session]:
        """The board's session, opened (or opened again, once it closed) for ``target``; none
        where the lab grants none."""
        if self._session is not None and self._session.status()["state"] != "closed":
            return self._session
        try:
            session = lab.session(target=target, idle_s=SESSION_IDLE_S)
        except errors.QuotaExceeded as refused:
            warnings.warn(f"no session for this board ({refused}): each run waits in the queue", stacklevel=3)
            return None
        self._session = session
        weakref.finalize(self, _close_quietly, session)
        return session

    def close(self) -> None:
        """Close the board's session, if one is held."""
        if self._session is not None:
            _close_quietly(self._session)
            self._session = None

    def _target(self, lab: Lab) -> str:
        """Where jobs go: the gateway named, else any board of the lab."""
        return f"board:{self.machine_name}" if self.machine_name else "board"

    def run(
        self,
        net: Network,
        time_steps: int,
        sys_tick_in_s: float = 1e-3,
        debug: bool = False,
        mapping_only: bool = False,
        iterative_mapping: bool = False,
        record_power: bool = False,
        live_power: bool = False,
        memory_report: bool = False,
        make_clean: bool = False,
        reset_board: bool = True,
        timeout: Optional[float] = None,
    ) -> None:
        """Run ``net`` for ``time_steps`` steps on a board of the lab and fill its populations.
        ``mapping_only=True`` maps the network onto this kind of board without running it
        (``mapping`` then says where it sits). A network that does not fit raises
        :class:`~s2gate.errors.DoesNotFit`, a ``MemoryError`` naming the population, as the
        chip's stack raises ``MemoryError``. ``sys_tick_in_s`` does not change the dynamics (the
        results are the same bits at any tick); ``debug``, ``make_clean`` and ``reset_board``
        concern the chip's own tools and have no effect. What s2gate's boards do not give is
        refused by name."""
        for option, asked in (
            ("iterative_mapping", iterative_mapping),
            ("record_power", record_power),
            ("live_power", live_power),
            ("memory_report", memory_report),
        ):
            if asked:
                raise Unsupported(f"{option}=True: not offered by s2gate's boards", field=option)
        if not sys_tick_in_s > 0:
            raise ValueError(f"sys_tick_in_s must be positive, not {sys_tick_in_s}")
        lab = self._lab or Lab()
        if mapping_only:
            self.mapping = lab.map(net.job(time_steps), board=self.BOARD)
            return
        target = self._target(lab)

        session = self._held(lab, target)

        def execute(job):
            try:
                held = session.id if session is not None else None
                return lab.submit(job, target=target, session=held).wait(timeout=timeout).result()
            except errors.JobFailed as failed:
                if failed.status.get("reason") == "does_not_fit":
                    raise errors.DoesNotFit(failed.status.get("message") or failed.message) from None
                raise

        run_job(net, time_steps, execute)


class SpiNNaker2Chip(_Board):
    """A SpiNNaker2 chip of the lab: ``mapping_only`` maps onto one chip of 148 PEs for users; a
    run goes to any board of the lab (every board holds a chip, and the results are the same
    bits on each)."""


class SpiNNcloud48NodeBoard(_Board):
    """A 48-node board of the lab: its runs go to a gateway whose board has 48 chips (the least
    busy, unless ``machine_name`` names one); ``mapping_only`` maps onto 48 chips. ``board_id``
    (a board within a frame) is accepted and unused: the lab chooses."""

    BOARD = "48"

    def __init__(
        self,
        eth_ip: Optional[str] = None,
        machine_name: Optional[str] = None,
        board_id: Optional[int] = None,
        experiment_backend_type=None,
        stm_ip: Optional[str] = None,
        lab: Optional[Lab] = None,
    ):
        super().__init__(eth_ip, machine_name, experiment_backend_type, stm_ip, lab)

    def _target(self, lab: Lab) -> str:
        if self.machine_name:
            return f"board:{self.machine_name}"
        members: List[dict] = lab.members()
        boards = [m for m in members if m.get("chips") == 48 and m["state"] not in _UNAVAILABLE]
        if not boards:
            present = ", ".join(f"{m['name']} ({m['chips']} chips, {m['state']})" for m in members if m.get("chips"))
            raise errors.WrongTarget(
                f"the lab has no 48-node board taking jobs; its boards: {present or 'none'}", field="target"
            )
        return "board:" + min(boards, key=lambda m: (m["running"], m["name"]))["name"]
