"""The stored ranking of a split: computed once per change, read one page at a time.

:func:`recompute` orders every scored submission of a split (against its current bundle)
once per sort, by the figures :mod:`~u6d_bench.leaderboard.egress` lets the split show
(rounded where the GT is hidden), and stores each one's place, its rank among all public
submissions and among each (team, method)'s best, the tie marks of both views (paired
bootstrap with the ranked row above) and the sorted metric's interval and mean per object
(table ``rankings``). It runs when a submission is scored, made public or private,
renamed or deleted, and when a split is (re-)registered; a submission's scores are
JSON-decoded for it once, when it first enters the ranking.

:func:`board` reads one page in one query: one row per method is chosen *before* the
limit (the stored ``rank_method``), so no number of submissions of one team can push
another's out, and rank numbers and ties are those of the whole split whatever the page,
the team filter or the viewer.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass

from sqlalchemy import and_, delete, func, insert, or_, select, update
from sqlalchemy.orm import joinedload

from u6d_bench.leaderboard import egress, ranking, scoring, security
from u6d_bench.leaderboard.storage.models import Ranking, Split, Submission, Team

#: rows per page of a ranking page; the most an API page may ask for
PER_PAGE = 50
MAX_PER_PAGE = 1000


def sorts() -> list[str]:
    """Every sort that has stored ranks: the metrics and the means per object."""
    return [*ranking.RANK_BY, *ranking.MEAN_SORTS]


def method_key(method: str) -> str:
    """What makes two method names one method: the name without invisible characters,
    spaces collapsed (older rows may hold zero-width characters)."""
    return " ".join(security.strip_invisible(method or "").split())


def _shown(hidden: bool, v) -> float | None:
    f = scoring._num(v)
    if f is None:
        return None
    return round(f, egress.AUC_DECIMALS) if hidden else f


def _marks_of(scores: dict, hidden: bool) -> dict:
    """``{sort: (ci_low, ci_high, mean)}`` and ``"time"`` of one submission's scores."""
    out: dict = {"time": ranking.time_per_image(scores)}
    for sort in sorts():
        key = ranking.metric_of(sort)
        ci = ranking.interval(scores, key, hidden=hidden) if key in scoring.HEADLINE else None
        mean = (_shown(hidden, scoring.mean_per_object_auc(scoring.metric_entry(scores, key)))
                if key in scoring.HEADLINE else None)
        out[sort] = (None, None, mean) if ci is None else (ci[0], ci[1], mean)
    return out


def _replicates(text: str | None) -> dict | None:
    try:
        d = json.loads(text) if text else None
    except ValueError:
        return None
    return d if isinstance(d, dict) else None


def recompute(conn, split_id: int, *, full: bool = False) -> int:
    """Store the ranking of every sort of one split; returns the rows written.

    ``conn`` is a Connection (or ``session.connection()``) inside the caller's
    transaction. The first statement writes the split's row, so two recomputations of a
    split (two workers finishing at once) run one after the other. ``full``: decode
    every submission's scores again (after the split's hidden flag changed); otherwise
    only those without stored marks are.
    """
    now = time.time()
    conn.execute(update(Split).where(Split.id == split_id).values(ranked_at=now))
    sp = conn.execute(select(Split.bundle_sha256, Split.gt_hidden)
                      .where(Split.id == split_id)).first()
    if sp is None:
        return 0
    hidden = bool(sp.gt_hidden)
    cols = [getattr(Submission, c) for c in egress.COLUMNS.values()]
    subs = conn.execute(
        select(Submission.id, Submission.team_id, Submission.method, Submission.public,
               Submission.created_at, *cols)
        .where(Submission.split_id == split_id, Submission.status == "scored",
               Submission.bundle_sha256 == sp.bundle_sha256)).all()
    marks: dict[int, dict] = {}
    if not full:
        for r in conn.execute(select(Ranking.submission_id, Ranking.sort, Ranking.ci_low,
                                     Ranking.ci_high, Ranking.mean, Ranking.time_s)
                              .where(Ranking.split_id == split_id)):
            m = marks.setdefault(r.submission_id, {"time": r.time_s})
            m[r.sort] = (r.ci_low, r.ci_high, r.mean)
    need = [s.id for s in subs if set(sorts()) - set(marks.get(s.id, {}))]
    for i in range(0, len(need), 200):
        for sid, text in conn.execute(select(Submission.id, Submission.scores_json)
                                      .where(Submission.id.in_(need[i:i + 200]))):
            try:
                d = json.loads(text) if text else {}
            except ValueError:
                d = {}
            marks[sid] = _marks_of(d if isinstance(d, dict) else {}, hidden)
    # the public ones' resampled AUCs, for the tie marks (decoded once per recompute)
    reps = {sid: _replicates(text) for sid, text in conn.execute(
        select(Submission.id, Submission.replicates_json)
        .where(Submission.split_id == split_id, Submission.status == "scored",
               Submission.public, Submission.bundle_sha256 == sp.bundle_sha256))}

    def reps_of(sid: int, key: str):
        return ranking.unpack_replicates(reps.get(sid), key)

    rows = []
    for sort in sorts():
        key = ranking.metric_of(sort)
        if sort in egress.COLUMNS:
            col = egress.COLUMNS[sort]
            value = {s.id: _shown(hidden, getattr(s, col)) for s in subs}
        else:
            value = {s.id: marks[s.id][sort][2] for s in subs}
        order = sorted(subs, key=lambda s: (value[s.id] is None, -(value[s.id] or 0.0),
                                            s.created_at, s.id))
        seen: set = set()
        ranked_all, ranked_method = [], []
        placed = {}
        for pos, s in enumerate(order, 1):
            r_all = r_method = None
            if s.public:
                ranked_all.append(s.id)
                r_all = len(ranked_all)
                k = (s.team_id, method_key(s.method))
                if k not in seen:
                    seen.add(k)
                    ranked_method.append(s.id)
                    r_method = len(ranked_method)
            placed[s.id] = (pos, r_all, r_method)
        ties: dict[str, dict[int, bool]] = {"all": {}, "method": {}}
        if key in scoring.HEADLINE:  # BOP's resampled scores are not stored: no marks
            for view, seq in (("all", ranked_all), ("method", ranked_method)):
                flags = ranking.tie_flags([reps_of(sid, key) for sid in seq])
                ties[view] = dict(zip(seq, flags))
        for s in order:
            pos, r_all, r_method = placed[s.id]
            ci_low, ci_high, mean = marks[s.id][sort]
            rows.append({"split_id": split_id, "sort": sort, "submission_id": s.id,
                         "position": pos, "has_value": value[s.id] is not None,
                         "value": value[s.id], "rank_all": r_all, "rank_method": r_method,
                         "tie_all": ties["all"].get(s.id, False),
                         "tie_method": ties["method"].get(s.id, False), "ci_low": ci_low,
                         "ci_high": ci_high, "mean": mean, "time_s": marks[s.id]["time"]})
    conn.execute(delete(Ranking).where(Ranking.split_id == split_id))
    if rows:
        conn.execute(insert(Ranking), rows)
    return len(rows)


def recompute_session(session, split_id: int, *, full: bool = False) -> int:
    """:func:`recompute` inside an ORM session's transaction (the caller commits)."""
    session.flush()
    n = recompute(session.connection(), split_id, full=full)
    session.expire_all()
    return n


def ensure_ranked(session, split) -> None:
    """Compute a split's ranking if it never was (a database migrated to 0007) or was
    marked stale (``ranked_at`` None: a bundle replaced, the GT's visibility changed)."""
    if split.ranked_at is None:
        recompute_session(session, split.id, full=True)
        session.commit()


@dataclass(frozen=True)
class Entry:
    """One row of a ranking page: the submission and its stored marks."""

    rank: int | None
    sub: Submission
    tie: bool
    ci: tuple[float, float] | None
    mean: float | None
    time_s: float | None


def board(session, split, viewer_team: int | None, sort: str, order: str = "desc", *,
          per_method: bool = True, team: str | None = None, page: int = 1,
          per_page: int | None = PER_PAGE) -> dict:
    """One page of a split's ranking, in one query.

    Returns ``{"rows": [Entry], "page", "pages", "total", "team"}``. ``per_method``: each
    (team, method) once, its best public submission by the sorted metric (the viewer's
    own private ones all stay, unranked); ``team``: that team's rows only; ``per_page``
    None: every row. A page past the end is the last page. Ranks, ties, intervals and
    means are the stored ones of the whole split (the split's ranking metric's when
    sorted by date or method).
    """
    ensure_ranked(session, split)
    rs = ranking.rank_sort(split, sort)
    rank_col = Ranking.rank_method if per_method else Ranking.rank_all
    shown = and_(Submission.public, rank_col.is_not(None))
    if viewer_team is not None:
        shown = or_(shown, and_(Submission.team_id == viewer_team, ~Submission.public))
    base = (select(Submission, Ranking)
            .join(Ranking, and_(Ranking.submission_id == Submission.id,
                                Ranking.split_id == split.id, Ranking.sort == rs))
            .where(shown))
    if team:
        base = base.join(Team, Team.id == Submission.team_id).where(Team.name == team)
    total = int(session.scalar(select(func.count()).select_from(base.subquery())) or 0)
    pages = 1 if not per_page else max(1, -(-total // per_page))
    page = min(max(1, page), pages)
    desc = order == "desc"
    if sort in ("date", "method"):
        col = Submission.created_at if sort == "date" else Submission.method
        keys = [col.desc() if desc else col.asc(), Submission.id]
    else:
        keys = [Ranking.has_value.desc(),
                Ranking.position.asc() if desc else Ranking.position.desc()]
    q = base.options(joinedload(Submission.team), joinedload(Submission.split)).order_by(*keys)
    if per_page:
        q = q.offset((page - 1) * per_page).limit(per_page)
    rows = []
    for s, r in session.execute(q).unique().all():
        rank = r.rank_method if per_method else r.rank_all
        tie = r.tie_method if per_method else r.tie_all
        ci = None if r.ci_low is None or r.ci_high is None else (r.ci_low, r.ci_high)
        rows.append(Entry(rank if s.public else None, s, bool(tie and s.public), ci,
                          r.mean, r.time_s))
    return {"rows": rows, "page": page, "pages": pages, "total": total, "team": team or ""}


def bop_columns(session, split) -> set[str]:
    """The BOP sorts some submission of the split has a figure of."""
    ensure_ranked(session, split)
    return set(session.scalars(
        select(Ranking.sort).where(Ranking.split_id == split.id,
                                   Ranking.sort.in_(list(ranking.BOP)), Ranking.has_value)
        .distinct()))


def rank_of(session, sub) -> tuple[int | None, int, bool]:
    """``(rank, of how many, per method)`` of a scored submission in its split's default
    ranking: among the methods' best rows when it is its method's best, else among all
    public submissions; ``(None, 0, True)`` where it is not ranked."""
    if sub.status != "scored":
        return None, 0, True
    split = sub.split
    ensure_ranked(session, split)
    rs = ranking.rank_sort(split, ranking.default_sort(split, None))
    r = session.get(Ranking, (split.id, rs, sub.id))
    if r is None:
        return None, 0, True
    for col, per_method in ((Ranking.rank_method, True), (Ranking.rank_all, False)):
        mine = r.rank_method if per_method else r.rank_all
        if mine is not None:
            n = session.scalar(select(func.count()).select_from(Ranking).where(
                Ranking.split_id == split.id, Ranking.sort == rs, col.is_not(None)))
            return mine, int(n or 0), per_method
    return None, 0, True
