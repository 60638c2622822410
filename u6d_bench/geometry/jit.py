"""Optional compiled kernels: whether to use them, and a lock to run them under.

The metric kernels (ADD-S's Delaunay walk, ADD/ACPD, IADD's exact axis search) have a
numba implementation, installed by the ``fast`` extra, and a pure-numpy one that is
always there. Both compute the same exact values (to floating-point rounding); the
compiled one is ~5-20x faster on the test-set sizes of the benchmark.

``U6D_KERNELS`` chooses: ``auto`` (default: numba when it imports and the call, or the
job it is part of, is large enough, see :data:`AUTO_MIN_WORK` and :func:`kernel_job`),
``numba`` (always; an error when it is missing) or
``numpy`` (never compile; e.g. to cross-check).

The compiled code is cached on disk (numba's ``cache=True``: beside the package, or in
the user's cache folder when that is read-only), so only an installation's first large
evaluation pays the compilation (~20 s for all kernels; ~1 s to load them afterwards).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from u6d_bench.errors import U6DError

#: Environment variable that picks the kernel implementation.
ENV_VAR = "U6D_KERNELS"
#: Parallel numba kernels are launched one at a time: numba's default threading layer
#: does not allow concurrent launches from several Python threads.
KERNEL_LOCK = threading.Lock()

#: In ``auto`` mode, calls with less work than this many (pose, point) pairs stay on
#: numpy: a small job would spend longer loading (or first compiling) the kernels.
AUTO_MIN_WORK = 1_000_000

_numba_ok: bool | None = None
#: The work (pose, point pairs) of the job now running, declared by :func:`kernel_job`.
_job_work: int = 0


@contextmanager
def kernel_job(work: int) -> Iterator[None]:
    """Declare the size of a job of many kernel calls (an evaluation), in (pose, point)
    pairs, for ``auto``'s choice.

    Loading numba and its cached kernels is paid once per process (~1 s), so what
    decides is the job's size, not one call's: an evaluation of 1,700 estimates makes
    dozens of calls, each below :data:`AUTO_MIN_WORK`, whose numpy paths together cost
    more than the start-up. Inside the block a call is judged by the larger of its own
    work and the job's. Only the speed changes: both implementations are exact.
    """
    global _job_work
    before = _job_work
    _job_work = max(before, int(work))
    try:
        yield
    finally:
        _job_work = before


def _numba_importable(*, load: bool = True) -> bool:
    """Whether numba imports. ``load=False``: only whether it is installed, without the
    import (~0.5 s of start-up), for the hint; a kernel about to run imports it anyway."""
    global _numba_ok
    if _numba_ok is None and not load:
        import importlib.util

        try:
            return importlib.util.find_spec("numba") is not None
        except (ImportError, ValueError):
            return False
    if _numba_ok is None:
        try:
            import numba  # noqa: F401
        except ImportError:  # also a numba built for another numpy
            _numba_ok = False
        else:
            _numba_ok = True
    return _numba_ok


def _mode() -> str:
    """The ``U6D_KERNELS`` choice, checked."""
    mode = os.environ.get(ENV_VAR, "auto").strip().lower()
    if mode not in ("auto", "numba", "numpy"):
        raise U6DError(
            f"{ENV_VAR}={mode!r} is not a kernel choice",
            hint=f"set {ENV_VAR} to auto, numba or numpy (or unset it).",
        )
    return mode


def use_numba(work: int | None = None) -> bool:
    """True when the compiled kernels should run (see the module docstring).

    Parameters
    ----------
    work : int, optional
        The call's size in (pose, point) pairs; in ``auto`` mode a call below
        :data:`AUTO_MIN_WORK` runs on numpy, unless it is part of a larger job
        (:func:`kernel_job`). None: size not considered.
    """
    mode = _mode()
    if mode == "numpy":
        return False
    if mode == "auto" and work is not None and max(work, _job_work) < AUTO_MIN_WORK:
        return False  # decided before looking for numba: a small job never imports it
    ok = _numba_importable()
    if mode == "numba" and not ok:
        raise U6DError(
            f"{ENV_VAR}=numba but numba is not installed",
            hint='pip install "u6d-bench[fast]" (or unset U6D_KERNELS to use numpy).',
        )
    return ok


def missing_numba_hint() -> str | None:
    """A one-line note for large jobs when numba would help but is not installed."""
    if _mode() == "auto" and not _numba_importable(load=False):
        return ('scoring with the numpy kernels; `pip install "u6d-bench[fast]"` (numba) '
                "scores large result files 5-20x faster, with the same values.")
    return None


def njit_cached(**options):
    """``numba.njit(cache=True, **options)``, or without the disk cache where none can be
    written (read-only install and home): numba refuses ``cache=True`` there at import.

    Only the kernel modules call this (they are imported when numba is installed).
    """
    import numba

    def decorate(fn):
        try:
            return numba.njit(cache=True, **options)(fn)
        except RuntimeError:  # "cannot cache function ...: no locator available"
            return numba.njit(cache=False, **options)(fn)

    return decorate
