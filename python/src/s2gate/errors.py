"""Exceptions of s2gate: one class per error code of the services, the same for local runs.

Every exception carries ``code`` (the service's error code, e.g. ``"invalid_job"``), ``message``
and ``field`` (the path of the offending field, e.g. ``"network.populations[2].size"``, or the
quota for ``quota_exceeded``; ``None`` where no field is concerned).
"""

from __future__ import annotations

from typing import Optional, Sequence, Tuple


class S2Error(Exception):
    """Base class of every s2gate error."""

    code = "error"

    def __init__(self, message: str, field: Optional[str] = None, problems: Sequence[Tuple[str, str]] = ()):
        super().__init__(message)
        self.message = message
        self.field = field
        #: Every ``(field, message)`` found, for an invalid job (the service lists the first).
        self.problems = list(problems) or ([(field, message)] if field else [])

    def __str__(self) -> str:
        if self.field and self.field not in self.message:
            return f"{self.field}: {self.message}"
        return self.message


class InvalidJob(S2Error):
    """The job spec is not valid; ``field`` names the first bad field, ``problems`` all of them."""

    code = "invalid_job"


class WrongTarget(S2Error):
    """The service does not run jobs on that target (e.g. ``board`` on the simulation service)."""

    code = "wrong_target"


class BadRequest(S2Error):
    """The request does not decode; ``field`` names where, when known."""

    code = "bad_request"


class Unauthorized(S2Error):
    """No token, or an unknown one."""

    code = "unauthorized"


class Forbidden(S2Error):
    """The token may not do this (admin actions)."""

    code = "forbidden"


class NotFound(S2Error):
    """No such job (another user's job is not found either)."""

    code = "not_found"


class MethodNotAllowed(S2Error):
    """The path does not take that method."""

    code = "method_not_allowed"


class AlreadyEnded(S2Error):
    """The job has already ended (cancelling it)."""

    code = "already_ended"


class NotCompleted(S2Error):
    """The job has no result: it has not completed."""

    code = "not_completed"


class NotLive(S2Error):
    """The job is not a live job (sending it inputs)."""

    code = "not_live"


class IdempotencyConflict(S2Error):
    """The submission's idempotency key was used before with another job."""

    code = "idempotency_conflict"


class QuotaExceeded(S2Error):
    """A quota of the owner would be passed; ``field`` names the quota."""

    code = "quota_exceeded"


class TooLarge(S2Error):
    """The request or the job's output is over a limit of the service."""

    code = "too_large"


class Draining(S2Error):
    """The service is draining: it takes no new jobs."""

    code = "draining"


class Timeout(S2Error):
    """The service, or a wait of this client, ran out of time."""

    code = "timeout"


class DoesNotFit(S2Error, MemoryError):
    """The job does not fit the board it was mapped onto; ``field`` names the population that
    does not (``job.network.populations[2]``), where one does not. A ``MemoryError`` too, as
    the SpiNNaker2 chip's own stack raises."""

    code = "does_not_fit"


class Internal(S2Error):
    """The service failed; its log says more."""

    code = "internal"


class SeqGenError(S2Error):
    """A sequence-generator parameter is out of range; ``field`` names it (``t_isi``, ``dwell``, …)."""

    code = "seqgen"


class ConnectionLost(S2Error):
    """The service could not be reached, or stopped answering."""

    code = "connection"


class JobFailed(S2Error):
    """The job ended without a result (``failed`` or ``cancelled``); ``status`` says why."""

    code = "job_failed"

    def __init__(self, message: str, status: Optional[dict] = None):
        super().__init__(message)
        self.status = status or {}


#: The classes of the services' error codes (the others are this client's own).
_BY_CODE = {
    cls.code: cls
    for cls in (
        InvalidJob,
        WrongTarget,
        BadRequest,
        Unauthorized,
        Forbidden,
        NotFound,
        MethodNotAllowed,
        AlreadyEnded,
        NotCompleted,
        NotLive,
        IdempotencyConflict,
        QuotaExceeded,
        TooLarge,
        Draining,
        Timeout,
        DoesNotFit,
        Internal,
    )
}


class SubmitWarning(UserWarning):
    """A service accepted a job but warns of it (its answer's ``warnings``): ``tick_overrun``, one
    PE's own work per tick predicted to take more than half the board's tick."""


def from_api(error: dict) -> S2Error:
    """The exception for an ``ApiError`` answer of a service (``{"code", "message", "field"}``)."""
    cls = _BY_CODE.get(error.get("code", ""), S2Error)
    exception = cls(error.get("message", ""), error.get("field"))
    if cls is S2Error:
        exception.code = error.get("code", "error")
    return exception
