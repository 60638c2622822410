"""Queries and updates, one function per thing the app or the CLI does.

Visibility rule, applied here once: a submission is visible to a viewer if it is public
or the viewer's team owns it. Anything else behaves exactly as if it did not exist.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

from sqlalchemy import delete, func, or_, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, joinedload

from u6d_bench.errors import U6DError
from u6d_bench.leaderboard.security import (
    hash_token,
    new_token,
    skeleton,
    strip_bidi,
    strip_invisible,
    tokens_equal,
)
from u6d_bench.leaderboard.storage.models import (
    ApiToken,
    Blob,
    Job,
    QuotaLog,
    Split,
    Submission,
    Team,
    WebSession,
)


def _clean_name(name: str, what: str) -> str:
    name = " ".join(strip_invisible(strip_bidi(name or "")).split())
    if not name or len(name) > 100 or any(ord(c) < 32 for c in name):
        raise U6DError(f"invalid {what} name {name[:100]!r}", hint="use 1-100 printable characters")
    return name


# ------------------------------------------------------------------ teams, tokens
def create_team(session: Session, name: str) -> tuple[Team, str]:
    """A new team and its first API token (returned once, stored hashed)."""
    name = _clean_name(name, "team")
    if session.scalar(select(Team).where(Team.name == name)) is not None:
        raise U6DError(
            f"team {name!r} already exists",
            hint="use `add-team NAME --new-token` for another token",
        )
    look = skeleton(name)
    for other in session.scalars(select(Team.name)):
        if skeleton(other) == look:
            raise U6DError(
                f"team name {name!r} looks like the existing team {other!r}",
                hint="choose a name that cannot be mistaken for another team's",
            )
    team = Team(name=name, created_at=time.time())
    session.add(team)
    session.flush()
    return team, issue_token(session, team)


def issue_token(session: Session, team: Team) -> str:
    token = new_token()
    session.add(
        ApiToken(
            team_id=team.id,
            token_hash=hash_token(token),
            prefix=token[:10],
            created_at=time.time(),
            revoked=False,
        )
    )
    session.flush()
    return token


def get_team(session: Session, name: str) -> Team | None:
    return session.scalar(select(Team).where(Team.name == name))


def authenticate(session: Session, token: str | None) -> ApiToken | None:
    """The (unrevoked) token record for a presented token, or None."""
    if not token or len(token) > 200:
        return None
    h = hash_token(token)
    rec = session.scalar(
        select(ApiToken).options(joinedload(ApiToken.team)).where(ApiToken.token_hash == h)
    )
    # the index lookup is on a hash, so timing reveals nothing about the token; compare the
    # digests in constant time anyway
    if rec is None or rec.revoked or not tokens_equal(rec.token_hash, h):
        return None
    return rec


def revoke_tokens(session: Session, team: Team, prefix: str | None = None,
                  keep_id: int | None = None) -> int:
    """Revoke a team's tokens (those starting with ``prefix``, or all but ``keep_id``);
    their web sessions end with them. Returns how many were revoked."""
    q = select(ApiToken).where(ApiToken.team_id == team.id, ApiToken.revoked.is_(False))
    n = 0
    for rec in session.scalars(q):
        if rec.id == keep_id or (prefix and not rec.prefix.startswith(prefix[:10])):
            continue
        rec.revoked = True
        session.execute(delete(WebSession).where(WebSession.token_id == rec.id))
        n += 1
    session.flush()
    return n


def create_web_session(session: Session, token_id: int) -> str:
    import secrets

    sid = secrets.token_urlsafe(32)
    session.add(WebSession(id=sid, token_id=token_id, created_at=time.time()))
    session.flush()
    return sid


def end_web_session(session: Session, sid: str) -> None:
    session.execute(delete(WebSession).where(WebSession.id == sid))


def token_of_web_session(session: Session, sid: str | None, max_age_s: float
                         ) -> ApiToken | None:
    if not sid or len(sid) > 64:
        return None
    ws = session.get(WebSession, sid)
    if ws is None or time.time() - ws.created_at > max_age_s:
        return None
    return token_by_id(session, ws.token_id)


def token_by_id(session: Session, token_id: int) -> ApiToken | None:
    rec = session.scalar(
        select(ApiToken).options(joinedload(ApiToken.team)).where(ApiToken.id == token_id)
    )
    return None if rec is None or rec.revoked else rec


# ------------------------------------------------------------------------- splits
def public_split_info(bundle) -> dict:
    """What may be shown about a bundle: names and counts, never poses."""
    counts = bundle.summary()
    return {
        "split": bundle.split,
        "source": bundle.source,
        "camera": bundle.camera,
        "format_version": bundle.manifest.get("format_version"),
        "package_version": bundle.manifest.get("package_version"),
        "objects": {str(i): o.name for i, o in sorted(bundle.objects.items())},
        "n_objects": counts["objects"],
        "n_images": counts["images"],
        "n_scenes": counts["scenes"],
        "n_gt_instances": counts["gt_instances"],
    }


def add_split(
    session: Session, bundle_dir: Path, bundle_path: Path, *, name: str | None = None,
    replace: bool = False,
) -> Split:
    """Copy a bundle into the server's store and register it under its split name."""
    from u6d_bench.leaderboard.scoring import load_bundle

    bundle = load_bundle(Path(bundle_path))  # verifies the checksums
    name = _clean_name(name or bundle.split, "split")
    bundle_dir.mkdir(parents=True, exist_ok=True)
    dst = bundle_dir / f"{bundle.sha256}.u6d"
    if not dst.exists():
        tmp = dst.with_suffix(".part")
        shutil.copyfile(bundle_path, tmp)
        os.chmod(tmp, 0o600)  # it holds the GT
        tmp.replace(dst)
    info = json.dumps(public_split_info(bundle), sort_keys=True)
    split = session.scalar(select(Split).where(Split.name == name))
    if split is not None:
        if split.bundle_sha256 == bundle.sha256:
            return split
        if not replace:
            raise U6DError(
                f"split {name!r} is already registered with another bundle "
                f"({split.bundle_sha256[:12]})",
                hint="pass --replace to score new submissions against the new bundle",
            )
        split.bundle_sha256, split.info_json = bundle.sha256, info
        split.ranked_at = None  # its stored ranking is redone at the next view
    else:
        split = Split(
            name=name, bundle_sha256=bundle.sha256, info_json=info, created_at=time.time()
        )
        session.add(split)
    session.flush()
    return split


def check_gt_visibility(session: Session, split: Split) -> list[str]:
    """Refuse one bundle registered as a hidden-GT split and as a public-GT one (the
    public split's unrounded scores, curves and overlays would give away exactly what the
    hidden one withholds; a warning would come after the leak). Returns the warnings: the
    other hidden splits of the same bundle (each gives every team its own quota)."""
    others = list(session.scalars(select(Split).where(
        Split.bundle_sha256 == split.bundle_sha256, Split.id != split.id)))
    clash = [o for o in others if bool(o.gt_hidden) != bool(split.gt_hidden)]
    if clash:
        o = clash[0]
        raise U6DError(
            f"bundle {split.bundle_sha256[:12]} is already split {o.name!r} with its GT "
            f"{'hidden' if o.gt_hidden else 'public'}: registering it as split "
            f"{split.name!r} with its GT {'hidden' if split.gt_hidden else 'public'} would "
            "publish the hidden split's GT through the public one's scores, curves and "
            "overlays",
            hint=("register it the same way as the other split (drop or add --public-gt), "
                  "or remove the other split first"))
    return [f"bundle {split.bundle_sha256[:12]} is also split {o.name!r} (GT hidden): "
            "each split gives every team its own quota, so the same GT gets more probes"
            for o in others if split.gt_hidden]


def get_split(session: Session, name: str) -> Split | None:
    if not name or len(name) > 100:
        return None
    return session.scalar(select(Split).where(Split.name == name))


def list_splits(session: Session) -> list[tuple[Split, int]]:
    """Every split with its number of public scored submissions."""
    n = (
        select(Submission.split_id, func.count().label("n"))
        .where(Submission.public, Submission.status == "scored")
        .group_by(Submission.split_id)
        .subquery()
    )
    rows = session.execute(
        select(Split, func.coalesce(n.c.n, 0)).outerjoin(n, n.c.split_id == Split.id)
        .order_by(Split.name)
    ).all()
    return [(s, int(c)) for s, c in rows]


# -------------------------------------------------------------------- submissions
def _visible(viewer_team_id: int | None):
    if viewer_team_id is None:
        return Submission.public
    return or_(Submission.public, Submission.team_id == viewer_team_id)


def visible_submission(
    session: Session, sub_id: int, viewer_team_id: int | None
) -> Submission | None:
    return session.scalar(
        select(Submission)
        .options(joinedload(Submission.team), joinedload(Submission.split))
        .where(Submission.id == sub_id, _visible(viewer_team_id))
    )


def find_duplicate(session: Session, team_id: int, split_id: int, sha256: str,
                   rows_sha256: str = "") -> Submission | None:
    """The team's submission to the split with these bytes (or these parsed rows)."""
    same = Submission.sha256 == sha256
    if rows_sha256:
        same = or_(same, Submission.rows_sha256 == rows_sha256)
    return session.scalar(
        select(Submission).options(joinedload(Submission.team), joinedload(Submission.split))
        .where(Submission.team_id == team_id, Submission.split_id == split_id, same)
        .order_by(Submission.created_at, Submission.id).limit(1)
    )


def create_submission(session: Session, **fields) -> tuple[Submission, bool]:
    """Insert a submission and its job in one transaction; (existing, False) on a duplicate.

    The unique (team, split, sha256) constraint makes this safe when the same file
    arrives twice at the same moment. The id is random (1 .. 2^31 - 1), not sequential:
    public URLs tell nothing about how many (private) submissions exist.
    """
    import secrets

    now = time.time()
    for _ in range(8):
        sub = Submission(id=1 + secrets.randbelow(2**31 - 2), status="queued", created_at=now,
                         **fields)
        try:
            with session.begin_nested():
                session.add(sub)
                session.flush()
                session.add(Job(submission_id=sub.id, status="queued", attempts=0,
                                created_at=now, claim_token="", worker=""))
                session.flush()
        except IntegrityError:
            dup = find_duplicate(session, fields["team_id"], fields["split_id"],
                                 fields["sha256"])
            if dup is not None:
                return dup, False
            if session.get(Submission, sub.id) is None:
                raise
            continue  # the random id was taken: draw another
        return sub, True
    raise U6DError("could not draw a free submission id", hint="try again")


def team_submissions(session: Session, team_id: int) -> list[Submission]:
    return list(
        session.scalars(
            select(Submission)
            .options(joinedload(Submission.split), joinedload(Submission.team))
            .where(Submission.team_id == team_id)
            .order_by(Submission.created_at.desc(), Submission.id.desc())
        )
    )


def lock_blob(session: Session, sha256: str) -> None:
    """Insert or touch the row of a stored file, taking its lock until the transaction ends.

    Uploads and deletes of the same bytes both start here, so they run one after the other:
    on PostgreSQL the upsert holds the row lock, on SQLite any write holds the database's
    write lock. A delete that finds no submission left removes the file while it holds
    the lock; an upload puts the file and inserts its submission while it holds it.
    """
    now = time.time()
    if session.get_bind().dialect.name == "postgresql":
        from sqlalchemy.dialects.postgresql import insert
    else:
        from sqlalchemy.dialects.sqlite import insert
    stmt = insert(Blob).values(sha256=sha256, touched_at=now)
    session.execute(stmt.on_conflict_do_update(index_elements=["sha256"],
                                               set_={"touched_at": now}))


def lock_team(session: Session, team_id: int) -> None:
    """Serialise one team's uploads (PostgreSQL row lock; SQLite has one writer anyway)."""
    session.execute(select(Team.id).where(Team.id == team_id).with_for_update())


def delete_submission(session: Session, sub_id: int, sha256: str,
                      split_id_out: list | None = None) -> bool:
    """Delete a submission and its job under the lock of its file (:func:`lock_blob`).

    Returns True if no submission refers to the file any more: the caller removes the file
    (and :func:`forget_blob`) *before* committing, still under the lock. The deleted
    submission's split id is appended to ``split_id_out`` (its ranking must be redone).
    """
    lock_blob(session, sha256)
    split_id = session.scalar(select(Submission.split_id).where(Submission.id == sub_id))
    if split_id is not None and split_id_out is not None:
        split_id_out.append(split_id)
    session.execute(delete(Job).where(Job.submission_id == sub_id))
    session.execute(delete(Submission).where(Submission.id == sub_id))
    session.flush()
    still = session.scalar(select(func.count()).where(Submission.sha256 == sha256))
    return not still


def forget_blob(session: Session, sha256: str) -> None:
    session.execute(delete(Blob).where(Blob.sha256 == sha256))


def quota_used(session: Session, team_id: int, split_id: int, since: float) -> int:
    """Submissions a team made to a split since ``since`` (deleted ones included)."""
    return int(session.scalar(
        select(func.count()).select_from(QuotaLog).where(
            QuotaLog.team_id == team_id, QuotaLog.split_id == split_id,
            QuotaLog.created_at >= since)) or 0)


def log_quota(session: Session, team_id: int, split_id: int) -> None:
    session.add(QuotaLog(team_id=team_id, split_id=split_id, created_at=time.time()))


def count_by_status(session: Session) -> dict[str, int]:
    """Public submissions per status (private ones are nobody else's business)."""
    rows = session.execute(select(Submission.status, func.count()).where(Submission.public)
                           .group_by(Submission.status))
    return {s: int(n) for s, n in rows}


def queued_position(session: Session, sub: Submission) -> int | None:
    """1-based place in the queue of a queued submission, counting the queued public
    submissions and the submitting team's own before it: another team's private
    submissions are nobody else's business (not even their number)."""
    if sub.status != "queued":
        return None
    job_id = select(Job.id).where(Job.submission_id == sub.id).scalar_subquery()
    n = session.scalar(
        select(func.count()).select_from(Job)
        .join(Submission, Submission.id == Job.submission_id)
        .where(Job.status == "queued", Job.id <= job_id,
               or_(Submission.public, Submission.team_id == sub.team_id))
    )
    return int(n or 0) or None



def oldest_quota_entry(session: Session, team_id: int, split_id: int, since: float):
    return session.scalar(
        select(func.min(QuotaLog.created_at)).where(
            QuotaLog.team_id == team_id, QuotaLog.split_id == split_id,
            QuotaLog.created_at >= since))
