"""The scoring worker: claim a job, score it, store the scores; repeat.

Claiming is a compare-and-set on the job row, so it is atomic on every database: on
PostgreSQL the candidate is first picked with ``SELECT ... FOR UPDATE SKIP LOCKED`` (many
workers on many machines never wait for each other), on SQLite the single-writer lock
serialises the update. A claimed job carries a lease: the worker renews a heartbeat
while it scores; a job whose heartbeat is older than ``lease_s`` (its worker crashed or
was killed) is claimed again by the next worker. Each claim has a random token, and
results are written only under the token that claimed the job, so a worker that lost its
lease cannot overwrite a newer attempt.
"""

from __future__ import annotations

import json
import logging
import os
import random
import secrets
import socket
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import Engine, or_, select, update

from u6d_bench.errors import U6DError
from u6d_bench.leaderboard import ranking, scoring
from u6d_bench.leaderboard.config import Settings
from u6d_bench.leaderboard.faults import classify
from u6d_bench.leaderboard.storage.blobs import BlobStore
from u6d_bench.leaderboard.storage.models import Job, Split, Submission

log = logging.getLogger("u6d_bench.leaderboard.worker")

#: (results_path, bundle) -> scores dict, or (scores dict, curves dict)
Scorer = Callable[[Path, object], "dict | tuple[dict, dict | None]"]


@dataclass(frozen=True)
class Claim:
    job_id: int
    submission_id: int
    claim_token: str
    attempts: int
    sha256: str
    bundle_sha256: str
    split: str
    filename: str = "results.csv"
    rank_by: str = "iadd"


def worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _claimable(now: float, lease_s: float):
    return or_(
        Job.status == "queued",
        (Job.status == "scoring") & (Job.heartbeat_at < now - lease_s),
    )


def claim_job(engine: Engine, *, worker: str, lease_s: float, max_attempts: int) -> Claim | None:
    """Atomically take the oldest claimable job, or None if there is none."""
    for _ in range(20):  # lost races: try the next candidate
        now = time.time()
        with engine.begin() as conn:
            row = conn.execute(
                select(Job.id, Job.attempts, Job.status)
                .where(_claimable(now, lease_s))
                .order_by(Job.id)
                .limit(1)
                .with_for_update(skip_locked=True)  # PostgreSQL; SQLite ignores it
            ).first()
            if row is None:
                return None
            job_id, attempts, status = row
            token = secrets.token_hex(16)
            res = conn.execute(
                update(Job)
                .where(Job.id == job_id, _claimable(now, lease_s))
                .values(
                    status="scoring", attempts=Job.attempts + 1, claim_token=token,
                    worker=worker[:200], claimed_at=now, heartbeat_at=now,
                )
            )
            if res.rowcount != 1:
                # another worker got it between our SELECT and UPDATE (SQLite: the SELECT
                # runs outside the write transaction, which begins, waiting for the lock,
                # at the UPDATE; the WHERE clause re-checks the job is still claimable)
                continue
            sub = conn.execute(
                select(Submission.id, Submission.sha256, Split.bundle_sha256, Split.name,
                       Submission.filename, Split.rank_by)
                .join(Split, Split.id == Submission.split_id)
                .join(Job, Job.submission_id == Submission.id)
                .where(Job.id == job_id)
            ).first()
            if sub is None:  # its submission was deleted under us
                conn.execute(update(Job).where(Job.id == job_id).values(status="failed"))
                continue
            if attempts >= max_attempts:
                msg = (f"scoring was interrupted {attempts} times (worker crash or out of "
                       "memory); not retried again")
                _finish(conn, job_id, sub.id, token, "failed", error=msg)
                log.warning("job %s: %s", job_id, msg)
                continue
            conn.execute(
                update(Submission).where(Submission.id == sub.id).values(status="scoring")
            )
            return Claim(job_id, sub.id, token, attempts + 1, sub.sha256, sub.bundle_sha256,
                         sub.name, sub.filename, sub.rank_by or "iadd")
    return None


def heartbeat(engine: Engine, claim: Claim) -> bool:
    """Renew the lease; False if the job is no longer ours."""
    with engine.begin() as conn:
        res = conn.execute(
            update(Job)
            .where(Job.id == claim.job_id, Job.claim_token == claim.claim_token,
                   Job.status == "scoring")
            .values(heartbeat_at=time.time())
        )
        return res.rowcount == 1


def _finish(conn, job_id, sub_id, token, status, *, error="", scores=None, curves=None,
            bundle_sha="", replicates=None):
    now = time.time()
    res = conn.execute(
        update(Job)
        .where(Job.id == job_id, Job.claim_token == token)
        .values(status=status, finished_at=now)
    )
    if res.rowcount != 1:
        return False
    values = {"status": status, "error": error[:5000], "scored_at": now}
    if scores is not None:
        head = scoring.headline(scores)
        values.update(
            scores_json=json.dumps(scores, allow_nan=False),
            curves_json=None if curves is None else json.dumps(curves, allow_nan=False),
            replicates_json=None if replicates is None else json.dumps(replicates),
            bundle_sha256=bundle_sha,
            iadd_auc=head["iadd"], add_auc=head["add"], adds_auc=head["adds"],
            acpd_auc=head["acpd"], **{ranking.COLUMN[k]: v
                                      for k, v in ranking.bop_headline(scores).items()},
        )
    conn.execute(update(Submission).where(Submission.id == sub_id).values(**values))
    if scores is not None:  # its split's stored ranking, in the same transaction
        from u6d_bench.leaderboard import board

        split_id = conn.execute(select(Submission.split_id)
                                .where(Submission.id == sub_id)).scalar()
        if split_id is not None:
            board.recompute(conn, split_id)
    return True


def _plain(o):
    """Strict JSON data (evaluation.report's encoding); paths reduced to their names."""
    from u6d_bench.evaluation.report import plain_json

    return plain_json(o, path=lambda p: p.name)


def finish_job(engine: Engine, claim: Claim, *, scores: dict | None = None,
               curves: dict | None = None, error: str = "", bundle_sha: str = "") -> bool:
    """Record the outcome; False if the claim was lost (another worker owns the job now)."""
    status = "scored" if scores is not None else "failed"
    replicates = None
    if scores is not None:
        scores = dict(scores)
        replicates = scores.pop(ranking.REPLICATES_KEY, None)
        scores = _plain(scores)
    if curves is not None:
        curves = _plain(curves)
    with engine.begin() as conn:
        return _finish(conn, claim.job_id, claim.submission_id, claim.claim_token, status,
                       error=error, scores=scores, curves=curves, bundle_sha=bundle_sha,
                       replicates=replicates if isinstance(replicates, dict) else None)


class _Backoff:
    """Waits between retries of an operation that met an infrastructure fault: 0.25 s,
    doubling up to ``cap_s``, with jitter; says in the log what it is waiting for."""

    def __init__(self, stop: threading.Event, cap_s: float = 30.0) -> None:
        self.stop, self.cap_s, self.n = stop, cap_s, 0

    def wait(self, doing: str, exc: BaseException, fault) -> bool:
        """Log and sleep; False if the worker was told to stop meanwhile."""
        delay = min(self.cap_s, 0.25 * 2 ** self.n) * (0.75 + 0.5 * random.random())
        self.n += 1
        first = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
        log.warning("%s: waiting for %s (%s: %s); retry %d in %.1f s", doing, fault.what,
                    type(exc).__name__, first, self.n, delay)
        return not self.stop.wait(delay)

    def reset(self) -> None:
        if self.n:
            log.warning("back to work after %d retr%s", self.n, "y" if self.n == 1 else "ies")
        self.n = 0


def _retrying(stop: threading.Event, doing: str, fn, *args, **kwargs):
    """``fn(*args, **kwargs)``, retried with backoff while it raises an infrastructure
    fault (:func:`u6d_bench.leaderboard.faults.classify`); ``_STOPPED`` if the worker was
    stopped while waiting. Any other exception propagates."""
    backoff = _Backoff(stop)
    while True:
        try:
            out = fn(*args, **kwargs)
        except Exception as e:
            fault = classify(e)
            if fault is None:
                raise
            if not backoff.wait(doing, e, fault):
                return _STOPPED
            continue
        backoff.reset()
        return out


_STOPPED = object()


class _Heartbeat(threading.Thread):
    def __init__(self, engine: Engine, claim: Claim, every_s: float) -> None:
        super().__init__(daemon=True, name=f"heartbeat-{claim.job_id}")
        self.engine, self.claim, self.every_s = engine, claim, every_s
        self.stop = threading.Event()
        self.lost = False

    def run(self) -> None:
        while not self.stop.wait(self.every_s):
            try:
                if not heartbeat(self.engine, self.claim):
                    self.lost = True
                    return
            except Exception as e:  # noqa: BLE001 - a DB hiccup: try again next beat
                if classify(e) is None:
                    log.exception("heartbeat failed")
                else:
                    log.warning("job %s: heartbeat not sent, waiting for the database "
                                "(%s)", self.claim.job_id, type(e).__name__)


def process_one(engine: Engine, settings: Settings, claim: Claim, scorer: Scorer,
                stop: threading.Event | None = None) -> str:
    """Score one claimed job; returns the final status ("scored", "failed", "lost", or
    "left" when the worker was stopped while waiting for its infrastructure: the job's
    lease then runs out and another worker claims it again).

    The stored file is checked against its SHA-256 first
    (:meth:`~u6d_bench.leaderboard.storage.blobs.BlobStore.verify`): damaged bytes are
    quarantined and fail the job with that message, never scored. Infrastructure faults
    (database down or locked, disk full) while scoring or recording the outcome are
    retried with backoff, for as long as the claim is this worker's.
    """
    stop = stop or threading.Event()
    blobs = BlobStore(settings.blob_dir)
    beat = _Heartbeat(engine, claim, max(settings.lease_s / 4, 0.05))
    beat.start()
    try:
        backoff = _Backoff(stop)
        while True:
            try:
                bundle_path = settings.bundle_dir / f"{claim.bundle_sha256}.u6d"
                bundle = scoring.load_bundle(bundle_path)
                results = blobs.verify(claim.sha256)
                opts = ranking.evaluator_options(claim.rank_by)
                out = scorer(results, bundle, **opts)
                scores, curves = out if isinstance(out, tuple) else (out, None)
                if not isinstance(scores, dict):
                    raise U6DError(f"the scorer returned {type(scores).__name__}, not a dict")
                scores = scoring.redact(scores, claim.filename)
            except U6DError as e:
                msg = str(e).replace(str(settings.data_dir), "<data>")
                return _record(stop, engine, claim, "failed", error=msg)
            except Exception as e:  # noqa: BLE001 - record it; never kill the worker
                fault = classify(e)
                if fault is not None and not beat.lost:
                    if backoff.wait(f"job {claim.job_id}: scoring", e, fault):
                        continue
                    return "left"
                log.error("job %s failed:\n%s", claim.job_id, traceback.format_exc())
                return _record(stop, engine, claim, "failed", error=f"internal error while "
                               f"scoring: {type(e).__name__}: {e}"[:2000])
            break
        return _record(stop, engine, claim, "scored", scores=scores, curves=curves,
                       bundle_sha=claim.bundle_sha256)
    finally:
        beat.stop.set()
        beat.join()


def _record(stop, engine, claim, status, **kw) -> str:
    """finish_job, retried while the database is unreachable; the status it ends in."""
    ok = _retrying(stop, f"job {claim.job_id}: recording the outcome", finish_job, engine,
                   claim, **kw)
    if ok is _STOPPED:
        return "left"
    return status if ok else "lost"


def run_worker(
    settings: Settings, engine: Engine, *, scorer: Scorer | None = None, once: bool = False,
    max_jobs: int | None = None, poll_s: float = 1.0, stop: threading.Event | None = None,
    name: str | None = None, on_status: Callable[[Claim, str], None] | None = None,
) -> int:
    """Process jobs until stopped; returns how many it processed.

    ``once``: return as soon as the queue is empty. ``max_jobs``: return after that many.
    """
    scorer = scorer or scoring.default_scorer
    name = name or worker_name()
    stop = stop or threading.Event()
    done = 0
    while not stop.is_set():
        claim = _retrying(stop, "claiming a job", claim_job, engine, worker=name,
                          lease_s=settings.lease_s, max_attempts=settings.max_attempts)
        if claim is _STOPPED:
            break
        if claim is None:
            if once:
                break
            stop.wait(poll_s)
            continue
        log.info("job %s (submission %s, split %s, attempt %s) claimed", claim.job_id,
                 claim.submission_id, claim.split, claim.attempts)
        status = process_one(engine, settings, claim, scorer, stop)
        log.info("job %s: %s", claim.job_id, status)
        if on_status is not None:
            on_status(claim, status)
        done += 1
        if max_jobs is not None and done >= max_jobs:
            break
    return done
