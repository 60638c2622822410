"""What the routes share: page rendering, cached charts, the JSON shapes of submissions,
and the HTTP face of :func:`u6d_bench.leaderboard.service.accept`. Every number read
out of a submission goes through :mod:`u6d_bench.leaderboard.egress`."""

import json
from pathlib import Path

from fastapi import HTTPException, Request, UploadFile
from fastapi.responses import HTMLResponse, Response
from sqlalchemy.orm import Session

from u6d_bench import __version__
from u6d_bench.leaderboard import egress, scoring, security, service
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
    return SubmissionOut(
        id=s.id, split=s.split.name, team=s.team.name, method=s.method,
        description=s.description, link=s.link, public=s.public, status=s.status,
        error=s.error, sha256=s.sha256, filename=s.filename, size_bytes=s.size_bytes,
        n_rows=s.n_rows, created_at=s.created_at, scored_at=s.scored_at,
        scores=headline_of(s), warnings=egress.warnings(s),
        queue_position=repo.queued_position(session, s),
        rank=rank, own=viewer_team == s.team_id, duplicate=duplicate,
        old_bundle=bool(s.bundle_sha256) and s.bundle_sha256 != s.split.bundle_sha256,
        url=f"{base_url(request)}/submissions/{s.id}",
    )


def headline_of(s: Submission) -> Headline:
    """The headline figures of a submission as its split may show them (egress)."""
    return Headline(**egress.headline(s))


def quotas_of(request: Request, session: Session, team_id: int) -> list[tuple[str, dict]]:
    out = []
    for sp, _ in repo.list_splits(session):
        q = service.quota_status(session, sp, team_id,
                                 request.app.state.settings.quota_per_day)
        if q is not None:
            out.append((sp.name, q))
    return out


def scores_of(s: Submission) -> dict:
    """The scores a scored submission's split may show (egress); 409 if not scored."""
    if s.status != "scored" or not egress.has_scores(s):
        raise HTTPException(409, f"submission {s.id} is {s.status}, not scored")
    return egress.scores(s)


def curves_of(s: Submission) -> dict | None:
    return egress.curves(s)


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


def marks_of(rows) -> dict[int, dict]:
    """``{submission id: {"ci", "tie", "time_s", "mean"}}`` of a page of
    :func:`u6d_bench.leaderboard.board.board` (the stored marks)."""
    return {e.sub.id: {"ci": e.ci, "tie": e.tie, "time_s": e.time_s, "mean": e.mean}
            for e in rows}


def compare_data(sa: Submission, sb: Submission):
    da = egress.scores(sa) if sa.status == "scored" else {}
    db_ = egress.scores(sb) if sb.status == "scored" else {}
    ha, hb = scoring.headline(da), scoring.headline(db_)
    metrics = {k: {"a": ha[k], "b": hb[k],
                   "diff": egress.diff(sa.split if egress.hidden(sa.split) else sb.split,
                                       ha[k], hb[k])}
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
