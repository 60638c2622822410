"""Accepting, storing and deleting submissions: the steps that must happen in one order,
under locks.

An acknowledged submission always has its file: an upload puts the file and inserts its
row while it holds the lock of the file's row in ``blobs``; a delete that leaves no
submission with those bytes removes the file while it holds the same lock
(:func:`~u6d_bench.leaderboard.storage.repository.lock_blob`). Each step runs in a
fresh session whose first statement is that write, so that on SQLite no transaction
starts from a stale read snapshot.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from u6d_bench.errors import U6DError
from u6d_bench.leaderboard import overlays, scoring
from u6d_bench.leaderboard.storage import repository as repo
from u6d_bench.leaderboard.storage.models import Split, Submission
from u6d_bench.leaderboard.web.text import (
    Rejected,
    clean_filename,
    clean_link,
    clean_meta,
    clean_text,
)

DAY_S = 24 * 3600.0


class QuotaExceeded(U6DError):
    """The team used the split's submissions for the last 24 h."""

    def __init__(self, message: str, retry_after_s: float) -> None:
        super().__init__(message, hint="wait, or evaluate locally on a split whose GT you "
                                       "have (u6d-eval)")
        self.retry_after_s = retry_after_s


def quota_limit(split: Split, default: int) -> int | None:
    """Submissions per team per 24 h on ``split`` (None: unlimited, the GT is public)."""
    if not split.gt_hidden:
        return None
    return default if split.quota_per_day is None else int(split.quota_per_day)


def quota_status(session, split: Split, team_id: int, default: int) -> dict | None:
    """``{"limit", "used", "left", "retry_after_s"}`` of a team on a split, or None."""
    limit = quota_limit(split, default)
    if limit is None:
        return None
    now = time.time()
    used = repo.quota_used(session, team_id, split.id, now - DAY_S)
    retry = 0.0
    if used >= limit:
        first = repo.oldest_quota_entry(session, team_id, split.id, now - DAY_S)
        retry = max(1.0, (first or now) + DAY_S - now)
    return {"limit": limit, "used": used, "left": max(0, limit - used),
            "retry_after_s": retry}


def check_quota(session, split: Split, team_id: int, default: int) -> None:
    q = quota_status(session, split, team_id, default)
    if q is not None and q["left"] <= 0:
        raise QuotaExceeded(
            f"quota: {q['limit']} submissions per 24 h on split {split.name!r} (private ones "
            f"included); the next one is possible in {q['retry_after_s'] / 3600:.1f} h",
            q["retry_after_s"])


def store_submission(sessionmaker, blobs, *, spooled: Path, sha256: str, team_id: int,
                     split_id: int, default_quota: int, **fields) -> tuple[int, bool]:
    """Put the spooled CSV in the blob store and insert its submission and job.

    Returns ``(submission id, created)``; ``created`` False: the team already submitted
    these bytes to this split (that submission's id). Raises :class:`QuotaExceeded`.
    """
    with sessionmaker() as s:
        repo.lock_blob(s, sha256)  # the first statement: a write (see the module doc)
        repo.lock_team(s, team_id)
        dup = repo.find_duplicate(s, team_id, split_id, sha256, fields.get("rows_sha256", ""))
        if dup is not None:
            return dup.id, False
        split = s.get(Split, split_id)
        check_quota(s, split, team_id, default_quota)
        blobs.put_file(spooled, sha256)  # on disk (fsynced) before the row is committed
        sub, created = repo.create_submission(s, team_id=team_id, split_id=split_id,
                                              sha256=sha256, **fields)
        if created:
            repo.log_quota(s, team_id, split_id)
        s.commit()
        return sub.id, created


def delete_submission(sessionmaker, blobs, sub_id: int, sha256: str,
                      overlay_dir: Path | None = None) -> None:
    """Delete a submission; its file too if nothing else refers to it (under the lock),
    and its cached overlays (in ``overlay_dir``) once the delete is committed."""
    from u6d_bench.leaderboard import board

    with sessionmaker() as s:
        split_ids: list[int] = []
        if repo.delete_submission(s, sub_id, sha256, split_ids):
            blobs.delete(sha256)
            repo.forget_blob(s, sha256)
        for split_id in split_ids:  # its rows leave the stored ranking in the same commit
            board.recompute_session(s, split_id)
        s.commit()
    if overlay_dir is not None:
        overlays.forget(overlay_dir, sub_id)


def accept(session, sessionmaker, blobs, settings, team_id: int, split: Split, stream,
           filename: str | None, *, method: str, description: str, link: str, public: bool,
           meta: dict | None = None) -> tuple[Submission, bool]:
    """Spool, hash, validate, store (fsync) and queue one upload to ``split``.

    Returns ``(submission, created)`` (``created`` False: the team's earlier submission
    of the same results). Raises :class:`~u6d_bench.leaderboard.web.text.Rejected` (an
    invalid file or form, with the validation report), :class:`QuotaExceeded` and
    :class:`~u6d_bench.leaderboard.scoring.UploadTooLarge`; the web layer turns the last
    two into HTTP 429 and 413.
    """
    raw_method, method = method, clean_text(method, 200)
    if not method:
        raise Rejected(None, "a method name is required" if not (raw_method or "").strip()
                       else "the method name is made only of invisible characters "
                       "(zero-width, joiners, fillers): write a visible name")
    description = clean_text(description, 5000, one_line=False)
    link = clean_link(link)
    meta_json = json.dumps(clean_meta(meta), sort_keys=True)
    check_quota(session, split, team_id, settings.quota_per_day)
    # no connection is held while the body is spooled, hashed and inflated (it can take
    # minutes): the read transaction ends here; the next query takes one again, briefly
    session.commit()
    try:
        up = scoring.spool_upload(stream, settings.tmp_dir,
                                  max_bytes=settings.max_upload_bytes,
                                  max_csv_bytes=settings.max_csv_bytes,
                                  deadline=time.monotonic() + settings.upload_timeout_s)
    except scoring.UploadTooLarge:
        raise
    except U6DError as e:
        raise Rejected(None, str(e)) from None
    try:
        dup = repo.find_duplicate(session, team_id, split.id, up.sha256)
        if dup is not None:
            return dup, False
        # give the connection back while validating and storing: store_submission
        # takes its own, and a request holding two would exhaust the pool under load
        session.commit()
        bundle = scoring.load_bundle(settings.bundle_dir / f"{split.bundle_sha256}.u6d")
        try:
            v = scoring.validate_upload(up.path, bundle)
        except U6DError as e:
            raise Rejected(None, str(e).replace(str(up.path), "results.csv")) from None
        if not v.ok:
            n = len(v.errors)
            raise Rejected(v, f"the file has {n} error{'s' * (n != 1)}; nothing was stored")
        if v.n_rows == 0:
            raise Rejected(v, "the file has no estimates (empty or a header only); "
                           "nothing was stored")
        sid, created = store_submission(
            sessionmaker, blobs, spooled=up.path, sha256=up.sha256, team_id=team_id,
            split_id=split.id, default_quota=settings.quota_per_day, method=method,
            description=description, link=link, public=public, meta_json=meta_json,
            filename=clean_filename(filename), size_bytes=up.size_bytes,
            n_rows=v.n_rows, error="", warnings_json=json.dumps(v.warnings[:200]),
            bundle_sha256="", rows_sha256=v.rows_sha256,
        )
        session.commit()  # ends this session's read snapshot: the new row is visible
        return repo.visible_submission(session, sid, team_id), created
    finally:
        up.path.unlink(missing_ok=True)
