"""Live jobs over zenoh, in JSON (``pip install s2gate[live]``): submit, hold the lease, steer,
and hear spike batches and polar states as they come.

::

    lab = s2gate.Lab(url, token, zenoh=["tcp/127.0.0.1:7448"], prefix="s2/sim")
    with lab.live(design.job, target="sim", seqgen=design.spec, tick_us=1000) as live:
        live.seq_gen(direction="descending", step=1500)
        for event in live.events():
            ...  # Batch, PolarState or a status dict

The context holds the job's lease while it runs (a thread sends a ``keep_alive`` four times a
lease, with the lab's token attached: the owner's messages are what hold it); leaving it early
cancels the job. Everything travels as JSON (``services/core/ZENOH_API.md``).
"""

from __future__ import annotations

import json
import queue
import threading
import time
import warnings
from dataclasses import dataclass
from typing import Any, Iterator, List, Optional, Sequence, Union

from . import errors
from .result import Batch, Result
from .spec import Stimulus, _per_neuron, job_dict

#: Events kept for a reader that falls behind; past this the oldest stay and new ones are
#: counted in ``LiveJob.dropped`` (the service's store still has every batch).
BACKLOG = 65536

_TERMINAL = ("completed", "failed", "cancelled")

#: Seconds without an event after which :meth:`LiveJob.events` asks for the job's status.
IDLE_CHECK = 5.0


@dataclass(frozen=True)
class PolarState:
    """A live sequence generator's decoded state after batch ``seq``: its active ``node``,
    angle ``phi`` and radius ``r`` at ``step``."""

    seq: int
    step: int
    node: int
    phi: float
    r: float


def _zenoh():
    try:
        import zenoh
    except ImportError as error:  # pragma: no cover - only without the extra
        raise ImportError("live jobs need zenoh: pip install 's2gate[live]'") from error
    return zenoh


class ZenohLink:
    """A zenoh session to one service, speaking JSON: what :class:`LiveJob` and
    ``Job.spikes(via="zenoh")`` talk through. Close it (or use ``with``)."""

    def __init__(self, lab, prefix: str, timeout: float = 10.0):
        self.lab, self.prefix, self.timeout = lab, prefix, timeout
        self.endpoints = lab.zenoh_endpoints()
        self.session = _zenoh().open(self._config())
        try:
            self._wait_alive()
        except BaseException:
            self.session.close()
            raise

    def _config(self):
        zenoh = _zenoh()
        if self.lab.zenoh_config:
            config = zenoh.Config.from_file(self.lab.zenoh_config)
        else:
            config = zenoh.Config()
        # A client of the service (or the lab's router), never a scouting peer.
        config.insert_json5("mode", '"client"')
        config.insert_json5("scouting/multicast/enabled", "false")
        config.insert_json5("connect/endpoints", json.dumps(self.endpoints))
        return config

    def _wait_alive(self) -> None:
        deadline = time.monotonic() + self.timeout
        while time.monotonic() < deadline:
            if any(r.ok is not None for r in self.session.liveliness().get(f"{self.prefix}/alive", timeout=1.0)):
                return
            time.sleep(0.05)
        raise errors.ConnectionLost(f"no service alive at {self.prefix}/alive via {self.endpoints}")

    def replies(self, key: str, payload: Any = None, may_be_empty: bool = False) -> Iterator[bytes]:
        """A JSON query of the service: each reply's JSON text as it comes; an error reply
        raises, and so does a query that no one answered within the timeout (unless
        ``may_be_empty``: a ``batches`` query of a job with none stored has no reply)."""
        zenoh = _zenoh()
        replies = self.session.get(
            f"{self.prefix}/{key}",
            payload=json.dumps(payload).encode(),
            encoding=zenoh.Encoding.APPLICATION_JSON,
            attachment=self.lab.token.encode(),
            timeout=self.timeout,
            # A `batches` query has one reply per batch, all on the same key: keep every one.
            consolidation=zenoh.ConsolidationMode.NONE,
        )
        answered = False
        for reply in replies:
            if reply.ok is not None:
                answered = True
                yield reply.ok.payload.to_bytes()
            else:
                text = reply.err.payload.to_bytes()
                try:
                    answer = json.loads(text)
                except ValueError:
                    raise errors.Timeout(f"{self.prefix}/{key}: {text.decode('utf-8', 'replace')}") from None
                raise errors.from_api(answer.get("error", {}))
        if not answered and not may_be_empty:
            raise errors.Timeout(f"{self.prefix}/{key}: no answer within {self.timeout} s")

    def ask(self, key: str, payload: Any = None) -> List[Any]:
        """A JSON query of the service: every reply's JSON value."""
        return [json.loads(text) for text in self.replies(key, payload)]

    def one(self, key: str, payload: Any = None) -> dict:
        """A query with one answer; a refusal raises."""
        answer = self.ask(key, payload)[0]
        if "error" in answer:
            raise errors.from_api(answer["error"])
        return answer

    def batches(self, job_id: str, from_seq: int = 0) -> Iterator[Batch]:
        """A job's stored batches from ``from_seq``."""
        for text in self.replies(f"jobs/{job_id}/batches", from_seq, may_be_empty=True):
            if text.startswith(b'{"error"'):
                # A refusal before any batch (the token, the payload's size) is one answer.
                raise errors.from_api(json.loads(text)["error"])
            yield Batch.from_json(text)

    def close(self) -> None:
        """Close the session (its callbacks' threads end with it)."""
        self.session.close()

    def __enter__(self) -> "ZenohLink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class LiveJob:
    """A live job of ``lab`` on ``target``; ``seqgen`` is a sequence generator's ``spec``
    (:attr:`s2gate.seqgen.Design.spec`) for :meth:`seq_gen`, ``tick_us`` the pace (µs per step;
    ``None``: free-running), ``lease_ms`` how long the service waits for a lost owner (``None``:
    the service's default, 3 s). The service is the lab's (its zenoh prefix and endpoints)."""

    def __init__(
        self,
        lab,
        job,
        target: str = "sim",
        seqgen: Optional[dict] = None,
        tick_us: Optional[int] = 1000,
        lease_ms: Optional[int] = None,
        timeout: float = 10.0,
    ):
        self.lab = lab
        self.prefix = lab.zenoh_prefix()
        self.timeout = timeout
        live: dict = {}
        if lease_ms is not None:
            live["lease_ms"] = int(lease_ms)
        if tick_us is not None:
            live["tick_us"] = int(tick_us)
        if seqgen is not None:
            live["seqgen"] = seqgen
        self._submission = {"target": target, "job": job_dict(job), "live": live}
        #: Seconds between keep-alives: a quarter of the lease (the service's default is 3 s).
        self._keep_alive_every = (lease_ms if lease_ms is not None else 3000) / 4000
        self.id: Optional[str] = None
        self.owner: Optional[str] = None
        self.next_seq = 0
        #: The sequence number of the next spike batch :meth:`events` yields.
        self.next_batch = 0
        #: Events that did not fit the backlog.
        self.dropped = 0
        self.last_status: Optional[dict] = None
        self._events: "queue.Queue[Any]" = queue.Queue(BACKLOG)
        self._link: Optional[ZenohLink] = None
        self._keeper: Optional[threading.Thread] = None
        self._stop_keeping = threading.Event()
        self._subscriber = None
        self._lock = threading.Lock()
        self._ended = False
        #: The latest status that found the backlog full.
        self._overflow_status: Optional[dict] = None

    def start(self) -> "LiveJob":
        """Open the session, submit the job, subscribe, and take the lease: the job starts."""
        self._link = ZenohLink(self.lab, self.prefix, self.timeout)
        self._stop_keeping.clear()
        try:
            status = self._link.one("submit", self._submission)["job"]
            self.id, self.owner, self.last_status = status["id"], status["owner"], status
            session = self._link.session
            # One subscriber for all three publications: one callback thread keeps their order.
            self._subscriber = session.declare_subscriber(
                f"{self.prefix}/owners/{self.owner}/jobs/{self.id}/*", self._on_sample
            )
            # The first keep-alive once the subscriber is there: the service starts the job when it
            # hears its owner.
            self.keep_alive()
            self._keeper = threading.Thread(target=self._keep, name=f"s2gate-lease-{self.id}", daemon=True)
            self._keeper.start()
        except BaseException:
            self._link.close()
            self._link = None
            raise
        return self

    def _keep(self) -> None:
        while not self._stop_keeping.wait(self._keep_alive_every):
            try:
                self.keep_alive()
            except Exception as error:  # a passing failure: the next keep-alive may pass
                if self._link is None:
                    return
                warnings.warn(f"live job {self.id}: a keep-alive failed: {error}", stacklevel=2)

    def _on_sample(self, sample) -> None:
        leaf = str(sample.key_expr).rsplit("/", 1)[-1]
        payload = sample.payload.to_bytes()
        if leaf == "spikes":
            event: Any = Batch.from_json(payload)
        elif leaf == "polar":
            event = PolarState(**json.loads(payload))
        elif leaf == "events":
            event = json.loads(payload)
        else:
            return
        try:
            self._events.put_nowait(event)
        except queue.Full:
            if isinstance(event, dict):
                # A status is never dropped: the end of the job is in one.
                self._overflow_status = event
            else:
                self.dropped += 1

    def close(self) -> None:
        """Cancel the job if it still runs (and wait for it to stop), give the lease back and
        close the session."""
        if self._link is None:
            return
        try:
            if not self._ended and self.id is not None:
                try:
                    self.cancel()
                    # A running job stops at its next batch: wait, so that it has ended on return.
                    deadline = time.monotonic() + self.timeout
                    while self.status()["state"] not in _TERMINAL and time.monotonic() < deadline:
                        time.sleep(0.02)
                except errors.S2Error:
                    pass  # it ended meanwhile
        finally:
            self._stop_keeping.set()
            if self._keeper is not None:
                self._keeper.join()
            self._link.close()
            self._link = None

    def __enter__(self) -> "LiveJob":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # Steering ----------------------------------------------------------------------------

    def send(self, input: Union[str, dict], step: Optional[int] = None) -> int:
        """Send one live input (a ``LiveInput`` as JSON: ``{"inject": {...}}``, ``"keep_alive"``, …)
        for ``step`` (``None``: as soon as it arrives); returns its sequence number."""
        zenoh = _zenoh()
        # Numbered and put under one lock (the keep-alive thread sends too): messages leave in
        # their order, so the service counts no gap that is not one.
        with self._lock:
            seq = self.next_seq
            message: dict = {"seq": seq, "input": input}
            if step is not None:
                message["step"] = int(step)
            self._link.session.put(
                f"{self.prefix}/jobs/{self.id}/input",
                json.dumps(message).encode(),
                encoding=zenoh.Encoding.APPLICATION_JSON,
                attachment=self.lab.token.encode(),
            )
            self.next_seq += 1
        return seq

    def inject(self, population: str, neurons: Sequence[int], step: Optional[int] = None) -> int:
        """These neurons of a spike-source population fire at ``step``."""
        return self.send({"inject": {"population": population, "neurons": [int(n) for n in neurons]}}, step)

    def set_generators(
        self, population: str, generators: Sequence[Union[Stimulus, dict]], step: Optional[int] = None
    ) -> int:
        """From ``step`` on, a spike-source population's generators are these (builders of
        :mod:`s2gate.spec` or their dicts); an empty list stops it."""
        body: List[dict] = []
        for generator in generators:
            body.extend(generator.generators if isinstance(generator, Stimulus) else [generator])
        return self.send({"set_generators": {"population": population, "generators": body}}, step)

    def seq_gen(
        self,
        direction: Optional[str] = None,
        speed: Optional[float] = None,
        radius: Any = None,
        *,
        speed_isi: Optional[int] = None,
        radius_isi: Any = None,
        step: Optional[int] = None,
    ) -> int:
        """Steer a sequence generator: ``direction`` (``ascending``, ``descending``, ``hold``),
        ``speed`` as the wanted dwell per node in steps (or ``speed_isi``, the rotation drive's
        ISI), ``radius`` relative in [0, 1], one or one per node (or ``radius_isi``). What is
        left out stays as it is."""
        control: dict = {}
        if direction is not None:
            control["direction"] = direction
        if speed is not None and speed_isi is not None:
            raise ValueError("give speed or speed_isi, not both")
        if speed is not None:
            control["speed"] = {"dwell_steps": float(speed)}
        if speed_isi is not None:
            control["speed"] = {"isi": int(speed_isi)}
        if radius is not None and radius_isi is not None:
            raise ValueError("give radius or radius_isi, not both")
        if radius is not None:
            control["radius"] = {"relative": _per_neuron(radius)}
        if radius_isi is not None:
            control["radius"] = {"isi": _per_neuron(radius_isi)}
        return self.send({"seq_gen": control}, step)

    def keep_alive(self) -> int:
        """Only say the owner is here (the context's thread does it four times a lease)."""
        return self.send("keep_alive")

    # Hearing -----------------------------------------------------------------------------

    def events(self, timeout: Optional[float] = None) -> Iterator[Any]:
        """Batches (:class:`~s2gate.Batch`), polar states (:class:`PolarState`) and status changes
        (dicts) as they arrive, until the job ends; ``timeout`` bounds the wait for each (raises
        :class:`~s2gate.errors.Timeout`). A batch the subscription missed is fetched from the
        service, so batches come whole and in order."""
        waited = 0.0
        while not self._ended:
            wait = IDLE_CHECK if timeout is None else min(IDLE_CHECK, timeout - waited)
            try:
                event = self._events.get(timeout=wait)
                waited = 0.0
            except queue.Empty:
                waited += wait
                if timeout is not None and waited >= timeout:
                    raise errors.Timeout(f"live job {self.id}: nothing heard for {timeout} s") from None
                # Quiet: a status that found the backlog full, or one asked for, says whether it ended.
                event, self._overflow_status = self._overflow_status or self.status(), None
                if event["state"] not in _TERMINAL:
                    continue
            if isinstance(event, Batch):
                if event.seq < self.next_batch:
                    continue
                if event.seq > self.next_batch:
                    yield from self._missed(event.seq)
                self.next_batch = event.seq + 1
                yield event
            elif isinstance(event, dict):
                self.last_status = event
                if event["state"] in _TERMINAL:
                    self._ended = True
                    yield from self._missed(event["batches"])
                yield event
            else:
                yield event

    def _missed(self, before: int) -> Iterator[Batch]:
        """Stored batches from the next wanted one up to ``before`` (exclusive). A live job's
        batches reach the store from a writer thread just after they are published: ask again
        until they are all there, or raise."""
        deadline = time.monotonic() + self.timeout
        while self.next_batch < before:
            for batch in self._link.batches(self.id, self.next_batch):
                if batch.seq != self.next_batch or batch.seq >= before:
                    break
                self.next_batch = batch.seq + 1
                yield batch
            if self.next_batch < before:
                if time.monotonic() > deadline:
                    raise errors.ConnectionLost(
                        f"live job {self.id}: batches {self.next_batch} to {before - 1} never reached the store"
                    )
                time.sleep(0.02)

    def batches(self, timeout: Optional[float] = None) -> Iterator[Batch]:
        """The spike batches alone, in order, until the job ends."""
        return (e for e in self.events(timeout) if isinstance(e, Batch))

    def status(self) -> dict:
        """The job's status now (a JSON query), with the live counters."""
        self.last_status = self._link.one(f"jobs/{self.id}/status")["job"]
        return self.last_status

    def wait(self, timeout: Optional[float] = None) -> dict:
        """Wait for the job to end (reading its events); its last status."""
        for _ in self.events(timeout):
            pass
        return self.last_status

    def cancel(self) -> dict:
        """Stop the job now."""
        self.last_status = self._link.one(f"jobs/{self.id}/cancel")["job"]
        return self.last_status

    def result(self) -> Result:
        """The ended job's result, over the lab's HTTP API."""
        return self.lab.job(self.id).result()
