"""What the routes share: page rendering, cached charts, the JSON shapes of submissions,
the ranking rows, and the HTTP face of :func:`u6d_bench.leaderboard.service.accept`."""

import json
from pathlib import Path

from fastapi import HTTPException, Request, UploadFile
from fastapi.responses import HTMLResponse, Response
from sqlalchemy.orm import Session

from u6d_bench import __version__
from u6d_bench.leaderboard import ranking, scoring, security, service
from u6d_bench.leaderboard.storage import repository as repo
from u6d_bench.leaderboard.storage.models import ApiToken, Submission
from u6d_bench.leaderboard.web.deps import (
    CSRF_COOKIE,
    _quota_http,
    release,
    split_or_404,
    web_session_id,
)
from u6d_bench.leaderboard.web.schemas import Headline, SubmissionOut
from u6d_bench.leaderboard.web.text import _fmt_auc, _fmt_time, _safe_link

HERE = Path(__file__).resolve().parent.parent  # u6d_bench/leaderboard


def make_templates():
    """The Jinja2 environment of the pages (autoescaping on, strict undefined)."""
    import jinja2

    templates = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(HERE / "templates")),
        autoescape=True,  # every user string is escaped in HTML
        undefined=jinja2.StrictUndefined,
    )
    templates.filters["auc"] = _fmt_auc
    templates.filters["when"] = _fmt_time
    templates.filters["safe_link"] = _safe_link
    templates.filters["fromjson"] = json.loads
    return templates


def base_url(request: Request) -> str:
    settings = request.app.state.settings
    if settings.public_url:
        return settings.public_url.rstrip("/")
    return str(request.base_url).rstrip("/")


def sub_out(request: Request, session: Session, s: Submission, viewer_team: int | None,
            *, duplicate: bool = False, rank: int | None = None) -> SubmissionOut:
    try:
        warnings = json.loads(s.warnings_json or "[]")
    except ValueError:
        warnings = []
    return SubmissionOut(
        id=s.id, split=s.split.name, team=s.team.name, method=s.method,
        description=s.description, link=s.link, public=s.public, status=s.status,
        error=s.error, sha256=s.sha256, filename=s.filename, size_bytes=s.size_bytes,
        n_rows=s.n_rows, created_at=s.created_at, scored_at=s.scored_at,
        scores=headline_of(s), warnings=warnings[:50],
        queue_position=repo.queued_position(session, s),
        rank=rank, own=viewer_team == s.team_id, duplicate=duplicate,
        old_bundle=bool(s.bundle_sha256) and s.bundle_sha256 != s.split.bundle_sha256,
        url=f"{base_url(request)}/submissions/{s.id}",
    )


def headline_of(s: Submission) -> Headline:
    vals = {"iadd": s.iadd_auc, "add": s.add_auc, "adds": s.adds_auc, "acpd": s.acpd_auc,
            "bop19": s.bop19_ar, "bop24": s.bop24_ap}
    if s.split.gt_hidden:  # see scoring.coarsen
        vals = {k: None if v is None else round(v, 2) for k, v in vals.items()}
    return Headline(**vals)


def quotas_of(request: Request, session: Session, team_id: int) -> list[tuple[str, dict]]:
    out = []
    for sp, _ in repo.list_splits(session):
        q = service.quota_status(session, sp, team_id,
                                 request.app.state.settings.quota_per_day)
        if q is not None:
            out.append((sp.name, q))
    return out


def scores_of(s: Submission) -> dict:
    if s.status != "scored" or not s.scores_json:
        raise HTTPException(409, f"submission {s.id} is {s.status}, not scored")
    return json.loads(s.scores_json)


def curves_of(s: Submission) -> dict | None:
    return json.loads(s.curves_json) if s.curves_json else None


def accept(request: Request, session: Session, team_id: int, split_name: str,
           upload: UploadFile, *, method: str, description: str, link: str, public: bool,
           meta: dict | None = None) -> tuple[Submission, bool]:
    """Spool, hash, validate, store (fsync) and queue one upload (see
    :func:`u6d_bench.leaderboard.service.accept`), with its HTTP errors."""
    st = request.app.state
    split = split_or_404(session, split_name)
    try:
        return service.accept(session, st.sessionmaker, st.blobs, st.settings, team_id, split,
                              upload.file, upload.filename, method=method,
                              description=description, link=link, public=public,
                              meta=meta)
    except scoring.UploadTooLarge as e:
        raise HTTPException(413, str(e)) from None
    except service.QuotaExceeded as e:
        raise _quota_http(e) from None


def _ordered(session, split, viewer_team, sort, descending):
    base = ranking.metric_of(sort)
    subs = repo.leaderboard(session, split, viewer_team, sort=base, descending=descending)
    return ranking.by_mean(subs, base, descending) if sort in ranking.MEAN_SORTS else subs


def board_ranks(session, split, sort, *, per_method=True) -> dict[int, int]:
    """Public ranks that follow ``sort`` (see :func:`ranking.rank_sort`); ``per_method``:
    one rank per (team, method), its best public submission by that metric."""
    public = _ordered(session, split, None, ranking.rank_sort(split, sort), True)
    return ranking.rank_ids(public, per_method=per_method)


def board_rows(session, split, viewer_team, sort, order, *, per_method=True):
    """``[(rank or None, Submission)]`` of a ranking in display order; ``per_method``:
    each (team, method) once, its best public submission (the viewer's private ones
    all stay, unranked)."""
    subs = _ordered(session, split, viewer_team, sort, order == "desc")
    ranks = board_ranks(session, split, sort, per_method=per_method)
    if per_method:
        subs = [s for s in subs if not s.public or s.id in ranks]
    return [(ranks.get(s.id), s) for s in subs]


def rank_of(session, sub) -> tuple[int | None, int, bool]:
    """``(rank, of how many, per method)`` of a scored submission in its split's default
    ranking: among the methods' best rows when it is its method's best, else among
    all public submissions."""
    if sub.status != "scored":
        return None, 0, True
    for per_method in (True, False):
        ranks = board_ranks(session, sub.split, ranking.default_sort(sub.split, None),
                            per_method=per_method)
        if sub.id in ranks:
            return ranks[sub.id], len(ranks), per_method
    return None, 0, True


def compare_data(sa: Submission, sb: Submission):
    da = json.loads(sa.scores_json) if sa.scores_json else {}
    db_ = json.loads(sb.scores_json) if sb.scores_json else {}
    if sa.split.gt_hidden:
        da = scoring.coarsen(da)
    if sb.split.gt_hidden:
        db_ = scoring.coarsen(db_)
    ha, hb = scoring.headline(da), scoring.headline(db_)
    metrics = {k: {"a": ha[k], "b": hb[k],
                   "diff": None if ha[k] is None or hb[k] is None else hb[k] - ha[k]}
               for k in scoring.HEADLINE}
    pa = {r["obj_id"]: r for r in scoring.per_object(da, "iadd")}
    pb = {r["obj_id"]: r for r in scoring.per_object(db_, "iadd")}
    per = []
    for oid in sorted(set(pa) | set(pb)):
        x, y = pa.get(oid, {}), pb.get(oid, {})
        per.append({"obj_id": oid, "name": x.get("name") or y.get("name", ""),
                    "a": x.get("auc"), "b": y.get("auc")})
    return metrics, per


# ----------------------------------------------------------------- rendering
def wants_html(request: Request) -> bool:
    return not request.url.path.startswith("/api/") and "text/html" in request.headers.get(
        "accept", ""
    )


def page(request: Request, name: str, ctx: dict, *, status: int = 200,
         viewer: ApiToken | None = None, headers=None) -> HTMLResponse:
    settings = request.app.state.settings
    release(request)  # rendering runs without a database connection
    cookie = request.cookies.get(CSRF_COOKIE)
    new_cookie = None
    if not cookie or len(cookie) > 200:
        cookie = new_cookie = security.new_csrf_cookie()
    ctx = {
        "viewer": viewer,
        "csrf": security.csrf_field(settings.secret, cookie, web_session_id(request)),
        "version": __version__, "request_path": request.url.path, **ctx,
    }
    html = request.app.state.templates.get_template(name).render(**ctx)
    resp = HTMLResponse(html, status_code=status, headers=headers)
    resp.headers["cache-control"] = "no-store"
    if new_cookie:
        resp.set_cookie(CSRF_COOKIE, new_cookie, httponly=True, samesite="lax",
                        secure=settings.secure_cookies, path="/")
    return resp


def chart(request: Request, key: tuple, fmt: str, draw) -> Response:
    """A chart, drawn once per (submissions, scoring time, format) and cached."""
    st = request.app.state
    chart_cache, chart_lock = st.chart_cache, st.chart_lock
    with chart_lock:
        data = chart_cache.get(key)
        if data is not None:
            chart_cache.move_to_end(key)
    if data is None:
        release(request)  # drawing runs without a database connection
        data = draw()
        with chart_lock:
            chart_cache[key] = data
            while len(chart_cache) > 256:
                chart_cache.popitem(last=False)
    return Response(data, media_type="image/svg+xml" if fmt == "svg" else "image/png",
                    headers={"cache-control": "private, max-age=60"})
