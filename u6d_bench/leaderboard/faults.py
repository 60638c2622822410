"""Infrastructure faults: which exceptions mean "the database or the disk is unwell, try
again later" rather than a bug, for the web layer (HTTP 503/507 with ``Retry-After``) and
the workers (retry with backoff, never give up a claimed job).

One classification, :func:`classify`, shared by both, so that the server and the workers
agree on what is transient.
"""

from __future__ import annotations

import errno
from dataclasses import dataclass

#: errno values of a full disk or an exhausted quota: HTTP 507 Insufficient Storage
_DISK_FULL = {errno.ENOSPC, errno.EDQUOT}
#: errno values of a host out of some resource for a moment: HTTP 503
_BUSY = {errno.EMFILE, errno.ENFILE, errno.EAGAIN, errno.ENOMEM, errno.EIO}


@dataclass(frozen=True)
class Fault:
    """A transient infrastructure failure.

    Attributes
    ----------
    status : int
        The HTTP status that answers it: 503 (overload, database down or locked) or
        507 (disk full).
    retry_after_s : int
        Seconds a client should wait before trying again.
    what : str
        What the service waits for, in words ("the database", "disk space").
    detail : str
        One line for the client and the log (no path of the server's).
    """

    status: int
    retry_after_s: int
    what: str
    detail: str


def classify(exc: BaseException) -> Fault | None:
    """The :class:`Fault` that ``exc`` is, or None for anything else (a bug, bad input).

    Parameters
    ----------
    exc : BaseException
        An exception raised while serving a request or running a job.

    Returns
    -------
    Fault or None
        SQLAlchemy's pool timeout (every connection in use), operational and interface
        errors (server down or restarting, connection lost, SQLite locked or its disk
        full) and ``OSError`` with a full-disk or out-of-resource errno; None otherwise.
    """
    try:
        from sqlalchemy import exc as sa_exc
    except ImportError:  # the workers and the app need it; anything else has no DB faults
        sa_exc = None
    if sa_exc is not None:
        if isinstance(exc, sa_exc.TimeoutError):
            return Fault(503, 5, "a database connection",
                         "the server is busy (every database connection is in use); "
                         "try again in a few seconds")
        if isinstance(exc, sa_exc.OperationalError | sa_exc.InterfaceError
                      | sa_exc.DisconnectionError):
            text = str(getattr(exc, "orig", exc) or exc).lower()
            if "full" in text and ("disk" in text or "database" in text):
                return Fault(507, 60, "disk space",
                             "the server's disk is full; try again later")
            if "locked" in text or "busy" in text:
                return Fault(503, 5, "the database",
                             "the database is busy (locked by another writer); "
                             "try again in a few seconds")
            return Fault(503, 15, "the database",
                         "the database is not reachable at the moment; try again shortly")
    if isinstance(exc, OSError) and exc.errno is not None:
        if exc.errno in _DISK_FULL:
            return Fault(507, 60, "disk space", "the server's disk is full; try again later")
        if exc.errno in _BUSY:
            name = errno.errorcode.get(exc.errno, str(exc.errno))
            return Fault(503, 10, "the file system",
                         f"the server is short of a resource ({name}); try again shortly")
    return None
