"""The web application: HTML pages and the JSON API (FastAPI).

``create_app(settings)`` builds the app, applying the database migrations first. Pages
are rendered on the server with Jinja2 (autoescaping on) and need no JavaScript; charts
are SVG made by matplotlib. The JSON API lives under ``/api/v1`` and is described by the
OpenAPI document at ``/openapi.json`` (browsable at ``/docs``).

Authentication: the API takes ``Authorization: Bearer <token>``; the web pages use a
signed session cookie set by the login form (which takes the same token). Web forms carry
a CSRF field (signed double submit). No route serves a bundle or any file by a name a
user sent: submissions are stored by SHA-256 and bundles by their checksum.
"""

# no `from __future__ import annotations`: FastAPI resolves the local Annotated aliases

import csv
import io
import json
import logging
import math
import threading
import time
from collections import OrderedDict
from pathlib import Path
from typing import Annotated, Any

from fastapi import Depends, FastAPI, File, Form, HTTPException, Query, Request, UploadFile
from fastapi import Path as PathParam
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse, Response
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from fastapi.staticfiles import StaticFiles
from sqlalchemy.orm import Session
from starlette.exceptions import HTTPException as StarletteHTTPException

from u6d_bench import __version__
from u6d_bench.errors import U6DError
from u6d_bench.leaderboard import charts, migrate, ranking, scoring, security, service
from u6d_bench.leaderboard.config import Settings
from u6d_bench.leaderboard.storage import BlobStore, make_engine, make_sessionmaker
from u6d_bench.leaderboard.storage import repository as repo
from u6d_bench.leaderboard.storage.models import ApiToken, Split, Submission
from u6d_bench.leaderboard.web.middleware import (
    BodyLimitMiddleware,
    GateMiddleware,
    SecurityHeadersMiddleware,
)
from u6d_bench.leaderboard.web.schemas import (
    CompareOut,
    Headline,
    LeaderboardEntry,
    LeaderboardOut,
    MeOut,
    PatchIn,
    Problem,
    RejectedOut,
    SplitOut,
    StatusOut,
    SubmissionOut,
)
from u6d_bench.leaderboard.web.text import (
    Rejected,
    _fmt_auc,
    _fmt_time,
    _safe_link,
    clean_filename,
    clean_link,
    clean_text,
)

log = logging.getLogger("u6d_bench.leaderboard")

HERE = Path(__file__).resolve().parent
SESSION_COOKIE = "u6d_session"
CSRF_COOKIE = "u6d_csrf"
SESSION_MAX_AGE_S = 30 * 24 * 3600
MAX_ID = 2**31 - 1

IdParam = Annotated[int, PathParam(ge=1, le=MAX_ID, description="submission id")]
SplitParam = Annotated[
    str, PathParam(min_length=1, max_length=100, description="split name, e.g. novel")
]



# ------------------------------------------------------------------------ app
def create_app(settings: Settings, *, engine=None, migrate_db: bool = True) -> FastAPI:
    """The leaderboard app for ``settings`` (migrates the database unless told not to)."""
    import jinja2

    engine = engine or make_engine(settings.database_url)
    if migrate_db:
        migrate.upgrade(engine, lock_dir=settings.data_dir)
    SessionLocal = make_sessionmaker(engine)
    blobs = BlobStore(settings.blob_dir)
    # an upload takes at most upload_timeout_s: anything older is a crashed request's
    _clean_spool(settings.tmp_dir, max_age_s=2 * settings.upload_timeout_s + 60)
    limiter = security.RateLimiter(settings.rate_per_minute, settings.rate_burst)
    anon_limiter = security.RateLimiter(settings.anon_rate_per_minute, settings.anon_burst)
    templates = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(HERE / "templates")),
        autoescape=True,  # every user string is escaped in HTML
        undefined=jinja2.StrictUndefined,
    )
    templates.filters["auc"] = _fmt_auc
    templates.filters["when"] = _fmt_time
    templates.filters["safe_link"] = _safe_link
    templates.filters["fromjson"] = json.loads

    app = FastAPI(
        title="u6d-bench leaderboard",
        version=__version__,
        description=(
            "Submit result CSVs (BOP19 format) for a split, get them scored exactly as "
            "`u6d-eval` scores them, and browse the ranking. Authenticate with "
            "`Authorization: Bearer <token>` (`u6d-leaderboard add-team` prints one)."
        ),
        # no interactive /docs or /redoc: they load JavaScript from a CDN, which neither the
        # strict CSP nor an offline deployment allows; /openapi.json is the reference
        docs_url=None, redoc_url=None,
    )
    app.state.settings = settings
    app.state.engine = engine
    app.state.sessionmaker = SessionLocal
    app.add_middleware(GateMiddleware, gate=lambda *a: gate(*a),
                       anon_gate=lambda *a: anon_gate(*a))
    app.add_middleware(SecurityHeadersMiddleware)
    # the multipart overhead is small; allow 1 MB on top of the file limit for form fields
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_upload_bytes + (1 << 20))
    app.mount("/static", StaticFiles(directory=str(HERE / "static")), name="static")

    bearer = HTTPBearer(auto_error=False, description="API token from `add-team`")

    def db():
        with SessionLocal() as s:
            yield s

    DB = Annotated[Session, Depends(db)]

    def _rate(rec: ApiToken) -> None:
        wait = limiter.hit(rec.id)
        if wait:
            raise HTTPException(
                429, f"rate limit: at most {settings.rate_per_minute} requests a minute per token",
                headers={"Retry-After": str(max(1, math.ceil(wait)))},
            )

    def _credentials(headers) -> tuple[str, str | None]:
        from starlette.requests import cookie_parser

        auth = cookie = ""
        for k, v in headers:
            if k == b"authorization":
                auth = v.decode("latin-1")
            elif k == b"cookie":
                cookie = v.decode("latin-1")
        return auth, (cookie_parser(cookie).get(SESSION_COOKIE) if cookie else None)

    def anon_gate(method: str, path: str, query: str, headers, client: str):
        """The per-address budget of requests without credentials; "upload" for the
        uploads, which :func:`gate` checks."""
        if method == "POST" and path in ("/api/v1/submissions", "/submit"):
            return "upload"
        if path == "/healthz" or path.startswith("/static/"):
            return None
        auth, session_cookie = _credentials(headers)
        if auth or session_cookie:
            return None  # per-token limits apply in the routes
        cost = settings.chart_cost if path.endswith((".svg", ".png")) else 1.0
        wait = anon_limiter.hit(("addr", client), cost)
        if wait:
            return (429, "rate limit: too many requests from this address without a "
                    "token; log in or wait", {"Retry-After": max(1, math.ceil(wait))})
        return None

    def gate(method: str, path: str, query: str, headers, client: str):
        """See :class:`GateMiddleware`: the checks of an upload before its body."""
        from urllib.parse import parse_qs

        auth, session_cookie = _credentials(headers)
        with SessionLocal() as session:
            rec = None
            if path == "/submit":
                rec = repo.token_of_web_session(
                    session, security.session_id(settings.secret, session_cookie),
                    SESSION_MAX_AGE_S)
                if rec is None:
                    return (401, "log in first (with your team's API token)", None)
            else:
                scheme, _, cred = auth.partition(" ")
                rec = repo.authenticate(session, cred.strip()) if scheme.lower() == "bearer" \
                    else None
                if rec is None:
                    return (401, "this needs a valid API token: Authorization: Bearer <token>",
                            {"WWW-Authenticate": "Bearer"})
            wait = limiter.hit(rec.id)
            if wait:
                return (429, f"rate limit: at most {settings.rate_per_minute} requests a "
                        "minute per token", {"Retry-After": max(1, math.ceil(wait))})
            name = (parse_qs(query).get("split") or [""])[0]
            split = repo.get_split(session, name) if name else None
            if split is not None:
                try:
                    service.check_quota(session, split, rec.team_id, settings.quota_per_day)
                except service.QuotaExceeded as e:
                    return (429, str(e), {"Retry-After": math.ceil(e.retry_after_s)})
        return None

    def api_viewer(
        request: Request, session: DB,
        creds: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]
    ) -> ApiToken | None:
        if creds is None:
            return None
        rec = repo.authenticate(session, creds.credentials)
        if rec is None:
            raise HTTPException(401, "invalid or revoked token",
                                headers={"WWW-Authenticate": "Bearer"})
        if not _gated(request):
            _rate(rec)
        return rec

    def api_token(rec: Annotated[ApiToken | None, Depends(api_viewer)]) -> ApiToken:
        if rec is None:
            raise HTTPException(401, "this needs an API token: Authorization: Bearer <token>",
                                headers={"WWW-Authenticate": "Bearer"})
        return rec

    Viewer = Annotated[ApiToken | None, Depends(api_viewer)]
    Token = Annotated[ApiToken, Depends(api_token)]

    def _gated(request: Request) -> bool:
        """The gate already spent this upload's rate limit."""
        return request.method == "POST" and request.url.path in ("/api/v1/submissions",
                                                                 "/submit")

    def web_session_id(request: Request) -> str | None:
        return security.session_id(settings.secret, request.cookies.get(SESSION_COOKIE))

    def web_viewer(request: Request, session: DB) -> ApiToken | None:
        return repo.token_of_web_session(session, web_session_id(request), SESSION_MAX_AGE_S)

    WebViewer = Annotated[ApiToken | None, Depends(web_viewer)]

    def base_url(request: Request) -> str:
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

    def visible_or_404(session: Session, sub_id: int, team_id: int | None) -> Submission:
        s = repo.visible_submission(session, sub_id, team_id)
        if s is None:  # private submissions of others look exactly like missing ones
            raise HTTPException(404, f"no submission {sub_id}")
        return s

    def own_or_404(session: Session, sub_id: int, team_id: int) -> Submission:
        s = visible_or_404(session, sub_id, team_id)
        if s.team_id != team_id:
            raise HTTPException(403, "only the team that submitted it can change or delete it")
        return s

    def split_or_404(session: Session, name: str) -> Split:
        split = repo.get_split(session, name)
        if split is None:
            known = ", ".join(s.name for s, _ in repo.list_splits(session)) or "none yet"
            raise HTTPException(404, f"no split {name!r} (known: {known})")
        return split

    def quotas_of(session: Session, team_id: int) -> list[tuple[str, dict]]:
        out = []
        for sp, _ in repo.list_splits(session):
            q = service.quota_status(session, sp, team_id, settings.quota_per_day)
            if q is not None:
                out.append((sp.name, q))
        return out

    def quota_or_429(session: Session, split: Split, team_id: int) -> None:
        try:
            service.check_quota(session, split, team_id, settings.quota_per_day)
        except service.QuotaExceeded as e:
            raise _quota_http(e) from None

    def scores_of(s: Submission) -> dict:
        if s.status != "scored" or not s.scores_json:
            raise HTTPException(409, f"submission {s.id} is {s.status}, not scored")
        return json.loads(s.scores_json)

    def curves_of(s: Submission) -> dict | None:
        return json.loads(s.curves_json) if s.curves_json else None

    def accept(session: Session, team_id: int, split_name: str, upload: UploadFile, *,
               method: str, description: str, link: str, public: bool
               ) -> tuple[Submission, bool]:
        """Spool, hash, validate, store (fsync) and queue one upload."""
        split = split_or_404(session, split_name)
        method = clean_text(method, 200)
        if not method:
            raise Rejected(None, "a method name is required")
        description = clean_text(description, 5000, one_line=False)
        link = clean_link(link)
        quota_or_429(session, split, team_id)
        try:
            up = scoring.spool_upload(upload.file, settings.tmp_dir,
                                      max_bytes=settings.max_upload_bytes,
                                      max_csv_bytes=settings.max_csv_bytes,
                                      deadline=time.monotonic() + settings.upload_timeout_s)
        except scoring.UploadTooLarge as e:
            raise HTTPException(413, str(e)) from None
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
            try:
                sid, created = service.store_submission(
                    SessionLocal, blobs, spooled=up.path, sha256=up.sha256, team_id=team_id,
                    split_id=split.id, default_quota=settings.quota_per_day, method=method,
                    description=description, link=link, public=public,
                    filename=clean_filename(upload.filename), size_bytes=up.size_bytes,
                    n_rows=v.n_rows, error="", warnings_json=json.dumps(v.warnings[:200]),
                    bundle_sha256="", rows_sha256=v.rows_sha256,
                )
            except service.QuotaExceeded as e:
                raise _quota_http(e) from None
            session.commit()  # ends this session's read snapshot: the new row is visible
            return repo.visible_submission(session, sid, team_id), created
        finally:
            up.path.unlink(missing_ok=True)

    # ------------------------------------------------------------ error handlers
    def wants_html(request: Request) -> bool:
        return not request.url.path.startswith("/api/") and "text/html" in request.headers.get(
            "accept", ""
        )

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException):
        if wants_html(request):
            return page(request, "error.html", {"status": exc.status_code,
                                                "message": str(exc.detail)},
                        status=exc.status_code, headers=getattr(exc, "headers", None))
        return JSONResponse({"detail": exc.detail}, status_code=exc.status_code,
                            headers=getattr(exc, "headers", None))

    @app.exception_handler(Rejected)
    async def rejected(request: Request, exc: Rejected):
        v = exc.validation
        body = RejectedOut(
            detail=exc.detail,
            errors=[Problem(**_problem_str(p)) for p in (v.errors if v else [])],
            warnings=[Problem(**_problem_str(p)) for p in (v.warnings if v else [])],
            report=v.text if v else "",
        )
        return JSONResponse(body.model_dump(), status_code=422)

    @app.exception_handler(U6DError)
    async def u6d_error(request: Request, exc: U6DError):
        return JSONResponse({"detail": str(exc)}, status_code=400)

    @app.exception_handler(RequestValidationError)
    async def bad_request(request: Request, exc: RequestValidationError):
        errors = [{"loc": list(e.get("loc", ())), "msg": e.get("msg", ""),
                   "type": e.get("type", "")} for e in exc.errors()]
        return JSONResponse({"detail": errors}, status_code=422)

    # ----------------------------------------------------------------- rendering
    def page(request: Request, name: str, ctx: dict, *, status: int = 200,
             viewer: ApiToken | None = None, headers=None) -> HTMLResponse:
        cookie = request.cookies.get(CSRF_COOKIE)
        new_cookie = None
        if not cookie or len(cookie) > 200:
            cookie = new_cookie = security.new_csrf_cookie()
        ctx = {
            "viewer": viewer,
            "csrf": security.csrf_field(settings.secret, cookie, web_session_id(request)),
            "version": __version__, "request_path": request.url.path, **ctx,
        }
        html = templates.get_template(name).render(**ctx)
        resp = HTMLResponse(html, status_code=status, headers=headers)
        resp.headers["cache-control"] = "no-store"
        if new_cookie:
            resp.set_cookie(CSRF_COOKIE, new_cookie, httponly=True, samesite="lax",
                            secure=settings.secure_cookies, path="/")
        return resp

    def check_csrf(request: Request, field: str | None) -> None:
        if not security.csrf_ok(settings.secret, request.cookies.get(CSRF_COOKIE), field,
                                web_session_id(request)):
            raise HTTPException(403, "the form has expired or did not come from this site: "
                                "reload the page and submit again")

    def web_login_required(viewer: ApiToken | None) -> ApiToken:
        if viewer is None:
            raise HTTPException(401, "log in first (with your team's API token)")
        return viewer

    def board_rows(session, split, viewer_team, sort, order):
        subs = repo.leaderboard(session, split, viewer_team, sort=sort,
                                descending=order == "desc")
        ranks = repo.ranks(session, split)
        return [(ranks.get(s.id), s) for s in subs]

    # ===================================================================== API
    @app.get("/api/v1/splits", response_model=list[SplitOut], tags=["splits"])
    def api_splits(request: Request, session: DB) -> list[SplitOut]:
        """Every split that accepts submissions."""
        return [
            SplitOut(name=s.name, bundle_sha256=s.bundle_sha256, n_submissions=n,
                     info=json.loads(s.info_json), url=f"{base_url(request)}/splits/{s.name}")
            for s, n in repo.list_splits(session)
        ]

    @app.get("/api/v1/splits/{split}", response_model=SplitOut, tags=["splits"])
    def api_split(request: Request, split: SplitParam, session: DB) -> SplitOut:
        s = split_or_404(session, split)
        n = dict((x.name, c) for x, c in repo.list_splits(session)).get(s.name, 0)
        return SplitOut(name=s.name, bundle_sha256=s.bundle_sha256, n_submissions=n,
                        info=json.loads(s.info_json), url=f"{base_url(request)}/splits/{s.name}")

    @app.get("/api/v1/splits/{split}/leaderboard", response_model=LeaderboardOut,
             tags=["splits"])
    def api_leaderboard(
        request: Request, split: SplitParam, session: DB, viewer: Viewer,
        sort: Annotated[str | None, Query(pattern=ranking.SORT_PATTERN)] = None,
        order: Annotated[str, Query(pattern="^(asc|desc)$")] = "desc",
    ) -> LeaderboardOut:
        """The ranking (by the split's rank_by metric unless ``sort`` says otherwise); with a
        token, the team's private entries are included (rank null)."""
        s = split_or_404(session, split)
        sort = ranking.default_sort(s, sort)
        rows = board_rows(session, s, viewer.team_id if viewer else None, sort, order)
        marks = ranking.board_marks(rows, sort, hidden=s.gt_hidden)
        return LeaderboardOut(split=s.name, sort=sort, order=order, entries=[
            LeaderboardEntry(
                rank=r, id=x.id, team=x.team.name, method=x.method, description=x.description,
                link=x.link, public=x.public, created_at=x.created_at,
                scores=headline_of(x),
                url=f"{base_url(request)}/submissions/{x.id}", **ranking.api_marks(marks, x.id),
            ) for r, x in rows
        ])

    @app.post(
        "/api/v1/submissions", response_model=SubmissionOut, status_code=202,
        tags=["submissions"],
        responses={200: {"model": SubmissionOut, "description": "the same file was already "
                         "submitted by this team for this split: that submission"},
                   413: {"description": "file over the size limit"},
                   422: {"model": RejectedOut, "description": "the file is invalid"}},
    )
    def api_submit(
        request: Request, session: DB, rec: Token,
        file: Annotated[UploadFile, File(description="result CSV (BOP19) or .csv.gz")],
        split: Annotated[str, Form(min_length=1, max_length=100)],
        method: Annotated[str, Form(min_length=1, max_length=200)],
        description: Annotated[str, Form(max_length=5000)] = "",
        link: Annotated[str, Form(max_length=500)] = "",
        public: Annotated[bool, Form()] = True,
    ):
        """Upload a result file. It is validated at once (an invalid file is rejected with
        its line-numbered errors), stored by its sha256, and queued for scoring."""
        sub, created = accept(session, rec.team_id, split, file, method=method,
                              description=description, link=link, public=public)
        out = sub_out(request, session, sub, rec.team_id, duplicate=not created)
        return JSONResponse(out.model_dump(), status_code=202 if created else 200)

    @app.get("/api/v1/submissions", response_model=list[SubmissionOut], tags=["submissions"])
    def api_my_submissions(request: Request, session: DB, rec: Token) -> list[SubmissionOut]:
        """The caller's team's submissions, newest first, with their status."""
        return [sub_out(request, session, s, rec.team_id)
                for s in repo.team_submissions(session, rec.team_id)]

    @app.get("/api/v1/submissions/{sub_id}", response_model=SubmissionOut, tags=["submissions"])
    def api_submission(request: Request, sub_id: IdParam, session: DB,
                       viewer: Viewer) -> SubmissionOut:
        team = viewer.team_id if viewer else None
        s = visible_or_404(session, sub_id, team)
        rank = repo.ranks(session, s.split).get(s.id) if s.status == "scored" else None
        return sub_out(request, session, s, team, rank=rank)

    @app.get("/api/v1/submissions/{sub_id}/scores", response_model=dict[str, Any],
             tags=["submissions"])
    def api_scores(sub_id: IdParam, session: DB, viewer: Viewer, web: WebViewer) -> dict:
        """The full scores (the ``scores.json`` that ``u6d-eval`` writes)."""
        viewer = viewer or web  # the submission page's download link, logged in on the web
        s = visible_or_404(session, sub_id, viewer.team_id if viewer else None)
        scores = scores_of(s)
        return scoring.coarsen(scores) if s.split.gt_hidden else scores

    @app.patch("/api/v1/submissions/{sub_id}", response_model=SubmissionOut,
               tags=["submissions"])
    def api_patch(request: Request, sub_id: IdParam, body: PatchIn, session: DB,
                  rec: Token) -> SubmissionOut:
        """Make a submission public or private, or edit its method name / description."""
        s = own_or_404(session, sub_id, rec.team_id)
        if body.public is not None:
            s.public = body.public
        if body.method is not None:
            m = clean_text(body.method, 200)
            if not m:
                raise HTTPException(422, "the method name cannot be empty")
            s.method = m
        if body.description is not None:
            s.description = clean_text(body.description, 5000, one_line=False)
        session.commit()
        return sub_out(request, session, s, rec.team_id)

    @app.delete("/api/v1/submissions/{sub_id}", status_code=204, tags=["submissions"])
    def api_delete(sub_id: IdParam, session: DB, rec: Token) -> Response:
        """Delete one of the caller's submissions (and its stored file)."""
        s = own_or_404(session, sub_id, rec.team_id)
        sid, sha = s.id, s.sha256
        session.commit()  # end the read; the delete runs in its own transaction
        service.delete_submission(SessionLocal, blobs, sid, sha)
        return Response(status_code=204)

    @app.get("/api/v1/compare", response_model=CompareOut, tags=["submissions"])
    def api_compare(
        request: Request, session: DB, viewer: Viewer,
        a: Annotated[int, Query(ge=1, le=MAX_ID)], b: Annotated[int, Query(ge=1, le=MAX_ID)],
    ) -> CompareOut:
        """Two submissions side by side: headline AUCs and per-object IADD AUCs."""
        team = viewer.team_id if viewer else None
        sa, sb = visible_or_404(session, a, team), visible_or_404(session, b, team)
        ca, cb = compare_data(sa, sb)
        return CompareOut(a=sub_out(request, session, sa, team),
                          b=sub_out(request, session, sb, team), metrics=ca, per_object=cb)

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

    @app.get("/api/v1/me", response_model=MeOut, tags=["account"])
    def api_me(request: Request, session: DB, rec: Token) -> MeOut:
        return MeOut(team=rec.team.name, token_prefix=rec.prefix,
                     submissions=[sub_out(request, session, s, rec.team_id)
                                  for s in repo.team_submissions(session, rec.team_id)])

    @app.get("/api/v1/status", response_model=StatusOut, tags=["service"])
    def api_status(session: DB) -> StatusOut:
        """Service health: version, database kind, submissions per status."""
        return StatusOut(version=__version__, database=engine.dialect.name,
                         submissions=repo.count_by_status(session))

    # ================================================================== charts
    chart_cache: OrderedDict[tuple, bytes] = OrderedDict()
    chart_lock = threading.Lock()

    def chart(key: tuple, fmt: str, draw) -> Response:
        """A chart, drawn once per (submissions, scoring time, format) and cached."""
        with chart_lock:
            data = chart_cache.get(key)
            if data is not None:
                chart_cache.move_to_end(key)
        if data is None:
            data = draw()
            with chart_lock:
                chart_cache[key] = data
                while len(chart_cache) > 256:
                    chart_cache.popitem(last=False)
        return Response(data, media_type="image/svg+xml" if fmt == "svg" else "image/png",
                        headers={"cache-control": "private, max-age=60"})

    @app.get("/submissions/{sub_id}/curves.{fmt}", tags=["charts"],
             response_class=Response, responses={200: {"content": {"image/svg+xml": {}}}})
    def curves(sub_id: IdParam, fmt: Annotated[str, PathParam(pattern="^(svg|png)$")],
               session: DB, viewer: WebViewer, api: Viewer):
        """Accuracy-vs-threshold curves of a scored submission."""
        team = (viewer or api).team_id if (viewer or api) else None
        s = visible_or_404(session, sub_id, team)
        scores = scores_of(s)
        return chart(("curves", s.id, s.scored_at, s.method, fmt), fmt,
                     lambda: charts.curves_chart([(s.method, scores, curves_of(s))], fmt=fmt))

    @app.get("/submissions/{sub_id}/per_object.{fmt}", tags=["charts"],
             response_class=Response, responses={200: {"content": {"image/svg+xml": {}}}})
    def per_object(sub_id: IdParam, fmt: Annotated[str, PathParam(pattern="^(svg|png)$")],
                   session: DB, viewer: WebViewer, api: Viewer,
                   metric: Annotated[str, Query(pattern="^(iadd|add|adds|acpd)$")] = "iadd"):
        """AUC per object of one metric (bars)."""
        team = (viewer or api).team_id if (viewer or api) else None
        s = visible_or_404(session, sub_id, team)
        scores = scores_of(s)
        return chart(("per_object", s.id, s.scored_at, s.method, metric, fmt), fmt,
                     lambda: charts.per_object_chart([(s.method, scores)], metric, fmt=fmt))

    @app.get("/submissions/{sub_id}/visibility.{fmt}", tags=["charts"],
             response_class=Response, responses={200: {"content": {"image/svg+xml": {}}}})
    def visibility(sub_id: IdParam, fmt: Annotated[str, PathParam(pattern="^(svg|png)$")],
                   session: DB, viewer: WebViewer, api: Viewer):
        """Accuracy against visible fraction and distance to the camera."""
        team = (viewer or api).team_id if (viewer or api) else None
        s = visible_or_404(session, sub_id, team)
        scores = scores_of(s)
        return chart(("visibility", s.id, s.scored_at, fmt), fmt,
                     lambda: charts.visibility_chart(scores, fmt=fmt))

    @app.get("/compare/curves.{fmt}", tags=["charts"], response_class=Response,
             responses={200: {"content": {"image/svg+xml": {}}}})
    def compare_curves(fmt: Annotated[str, PathParam(pattern="^(svg|png)$")], session: DB,
                       viewer: WebViewer, api: Viewer,
                       a: Annotated[int, Query(ge=1, le=MAX_ID)],
                       b: Annotated[int, Query(ge=1, le=MAX_ID)]):
        """The curves of two submissions overlaid."""
        team = (viewer or api).team_id if (viewer or api) else None
        sa, sb = visible_or_404(session, a, team), visible_or_404(session, b, team)
        series = [(f"#{sa.id} {sa.method}", scores_of(sa), curves_of(sa)),
                  (f"#{sb.id} {sb.method}", scores_of(sb), curves_of(sb))]
        key = ("compare", sa.id, sa.scored_at, sa.method, sb.id, sb.scored_at, sb.method, fmt)
        return chart(key, fmt, lambda: charts.curves_chart(series, fmt=fmt))

    # =================================================================== pages
    @app.get("/", response_class=HTMLResponse, include_in_schema=False)
    def index(request: Request, session: DB, viewer: WebViewer):
        return page(request, "index.html", {"splits": repo.list_splits(session)}, viewer=viewer)

    @app.get("/splits/{split}", response_class=HTMLResponse, include_in_schema=False)
    def split_page(request: Request, split: SplitParam, session: DB, viewer: WebViewer,
                   sort: Annotated[str | None, Query(pattern=ranking.SORT_PATTERN)] = None,
                   order: Annotated[str, Query(pattern="^(asc|desc)$")] = "desc",
                   team: Annotated[str | None, Query(max_length=200)] = None,
                   page_no: Annotated[int, Query(alias="page", ge=1, le=100000)] = 1):
        s = split_or_404(session, split)
        sort = ranking.default_sort(s, sort)
        rows = board_rows(session, s, viewer.team_id if viewer else None, sort, order)
        pg = ranking.page_of(rows, team=team, page=page_no)  # marks: of the whole ranking
        return page(request, "split.html", {"pg": pg,
            "split": s, "info": json.loads(s.info_json), "rows": pg["rows"], "sort": sort,
            "order": order, "columns": ranking.columns(s, rows),
            "marks": ranking.board_marks(rows, sort, hidden=s.gt_hidden),
        }, viewer=viewer)

    @app.get("/splits/{split}/leaderboard.csv", include_in_schema=False)
    def split_csv(split: SplitParam, session: DB):
        s = split_or_404(session, split)
        buf = io.StringIO()
        w = csv.writer(buf, quoting=csv.QUOTE_ALL)  # and every cell defused
        w.writerow(["rank", "id", "team", "method", "iadd_auc", "add_auc", "adds_auc",
                    "acpd_auc", "link", "submitted_utc"])
        for r, x in board_rows(session, s, None, ranking.default_sort(s, None), "desc"):
            w.writerow([security.csv_cell(v) for v in (
                r, x.id, x.team.name, x.method, x.iadd_auc, x.add_auc, x.adds_auc,
                x.acpd_auc, x.link, _fmt_time(x.created_at))])
        return Response(buf.getvalue(), media_type="text/csv; charset=utf-8", headers={
            "content-disposition": f'attachment; filename="leaderboard-{s.id}.csv"'})

    @app.get("/submissions/{sub_id}", response_class=HTMLResponse, include_in_schema=False)
    def submission_page(request: Request, sub_id: IdParam, session: DB, viewer: WebViewer):
        team = viewer.team_id if viewer else None
        s = visible_or_404(session, sub_id, team)
        scores = json.loads(s.scores_json) if s.status == "scored" and s.scores_json else {}
        keys = [k for k in scoring.HEADLINE if scoring.metric_entry(scores, k)]
        per = {}
        for k in keys:
            for r in scoring.per_object(scores, k):
                per.setdefault(r["obj_id"], {"name": r["name"]})[k] = r["auc"]
        rank = repo.ranks(session, s.split).get(s.id) if s.status == "scored" else None
        others = [x for x in repo.leaderboard(session, s.split, team) if x.id != s.id][:50]
        return page(request, "submission.html", {
            "s": s, "scores": scores, "keys": keys,
            "labels": {k: scoring.HEADLINE[k][0] for k in scoring.HEADLINE},
            "means": {k: scoring.mean_per_object_auc(scoring.metric_entry(scores, k))
                      for k in keys},
            "per_object": sorted(per.items()), "rank": rank, "own": team == s.team_id,
            "n_ranked": len(repo.ranks(session, s.split)) if rank else 0,
            "warnings": json.loads(s.warnings_json or "[]")[:50],
            "queue_position": repo.queued_position(session, s), "others": others,
        }, viewer=viewer)

    @app.get("/compare", response_class=HTMLResponse, include_in_schema=False)
    def compare_page(request: Request, session: DB, viewer: WebViewer,
                     a: Annotated[int, Query(ge=1, le=MAX_ID)],
                     b: Annotated[int, Query(ge=1, le=MAX_ID)]):
        team = viewer.team_id if viewer else None
        sa, sb = visible_or_404(session, a, team), visible_or_404(session, b, team)
        metrics, per = compare_data(sa, sb)
        return page(request, "compare.html", {
            "a": sa, "b": sb, "metrics": metrics, "per_object": per,
            "labels": {k: scoring.HEADLINE[k][0] for k in scoring.HEADLINE},
            "both_scored": sa.status == "scored" and sb.status == "scored",
        }, viewer=viewer)

    @app.get("/login", response_class=HTMLResponse, include_in_schema=False)
    def login_page(request: Request, viewer: WebViewer):
        return page(request, "login.html", {"error": ""}, viewer=viewer)

    @app.post("/login", include_in_schema=False)
    def login(request: Request, session: DB,
              token: Annotated[str, Form(max_length=200)] = "",
              csrf: Annotated[str, Form(max_length=200)] = ""):
        check_csrf(request, csrf)
        rec = repo.authenticate(session, token.strip())
        if rec is None:
            return page(request, "login.html", {"error": "unknown or revoked token"},
                        status=401)
        _rate(rec)
        sid = repo.create_web_session(session, rec.id)
        session.commit()
        resp = RedirectResponse("/me", status_code=303)
        resp.set_cookie(SESSION_COOKIE, security.make_session(settings.secret, sid),
                        max_age=SESSION_MAX_AGE_S, httponly=True, samesite="lax",
                        secure=settings.secure_cookies, path="/")
        return resp

    @app.post("/logout", include_in_schema=False)
    def logout(request: Request, session: DB, csrf: Annotated[str, Form(max_length=200)] = ""):
        check_csrf(request, csrf)
        sid = web_session_id(request)
        if sid:  # the cookie stops working everywhere, not only in this browser
            repo.end_web_session(session, sid)
            session.commit()
        resp = RedirectResponse("/", status_code=303)
        resp.delete_cookie(SESSION_COOKIE, path="/")
        return resp

    @app.get("/me", response_class=HTMLResponse, include_in_schema=False)
    def me_page(request: Request, session: DB, viewer: WebViewer):
        if viewer is None:
            return RedirectResponse("/login", status_code=303)
        subs = repo.team_submissions(session, viewer.team_id)
        pending = any(s.status in ("queued", "scoring") for s in subs)
        return page(request, "me.html", {"subs": subs, "pending": pending}, viewer=viewer)

    @app.get("/submit", response_class=HTMLResponse, include_in_schema=False)
    def submit_page(request: Request, session: DB, viewer: WebViewer,
                    split: Annotated[str, Query(max_length=100)] = ""):
        if viewer is None:
            return RedirectResponse("/login", status_code=303)
        return page(request, "submit.html", {
            "splits": [s for s, _ in repo.list_splits(session)], "selected": split,
            "rejected": None, "form": {}, "max_mb": settings.max_upload_bytes / 1e6,
            "quotas": quotas_of(session, viewer.team_id),
        }, viewer=viewer)

    @app.post("/submit", include_in_schema=False)
    def submit_form(
        request: Request, session: DB, viewer: WebViewer,
        file: Annotated[UploadFile, File()],
        split: Annotated[str, Form(max_length=100)] = "",
        method: Annotated[str, Form(max_length=200)] = "",
        description: Annotated[str, Form(max_length=5000)] = "",
        link: Annotated[str, Form(max_length=500)] = "",
        private: Annotated[str, Form(max_length=10)] = "",
        csrf: Annotated[str, Form(max_length=200)] = "",
    ):
        check_csrf(request, csrf)
        rec = web_login_required(viewer)
        try:
            sub, _ = accept(session, rec.team_id, split, file, method=method,
                            description=description, link=link, public=not private)
        except Rejected as e:
            return page(request, "submit.html", {
                "splits": [s for s, _ in repo.list_splits(session)], "selected": split,
                "rejected": e, "max_mb": settings.max_upload_bytes / 1e6,
                "quotas": quotas_of(session, rec.team_id),
                "form": {"method": method, "description": description, "link": link,
                         "private": bool(private)},
            }, viewer=viewer, status=422)
        return RedirectResponse(f"/submissions/{sub.id}", status_code=303)

    @app.post("/submissions/{sub_id}/visibility", include_in_schema=False)
    def visibility_form(request: Request, sub_id: IdParam, session: DB, viewer: WebViewer,
                        public: Annotated[str, Form(max_length=10)] = "",
                        csrf: Annotated[str, Form(max_length=200)] = ""):
        check_csrf(request, csrf)
        rec = web_login_required(viewer)
        s = own_or_404(session, sub_id, rec.team_id)
        s.public = public == "1"
        session.commit()
        return RedirectResponse(f"/submissions/{s.id}", status_code=303)

    @app.post("/submissions/{sub_id}/delete", include_in_schema=False)
    def delete_form(request: Request, sub_id: IdParam, session: DB, viewer: WebViewer,
                    csrf: Annotated[str, Form(max_length=200)] = ""):
        check_csrf(request, csrf)
        rec = web_login_required(viewer)
        s = own_or_404(session, sub_id, rec.team_id)
        sid, sha = s.id, s.sha256
        session.commit()  # end the read; the delete runs in its own transaction
        service.delete_submission(SessionLocal, blobs, sid, sha)
        return RedirectResponse("/me", status_code=303)

    @app.get("/healthz", include_in_schema=False)
    def healthz():
        return {"ok": True, "time": time.time()}

    return app


def _clean_spool(tmp_dir: Path, max_age_s: float = 24 * 3600) -> None:
    """Remove uploads a crashed server left half-received (nothing refers to them)."""
    now = time.time()
    for f in [*tmp_dir.glob("*.csv"), *tmp_dir.glob("*.part")]:
        try:
            if now - f.stat().st_mtime > max_age_s:
                f.unlink()
        except OSError:
            pass


def _quota_http(e) -> HTTPException:
    return HTTPException(429, str(e), headers={"Retry-After": str(math.ceil(e.retry_after_s))})


def _problem_str(p: dict) -> dict:
    out = {}
    for k in ("line", "column", "value", "message", "fix", "severity"):
        v = p.get(k)
        if k == "line":
            out[k] = v if isinstance(v, int) else None
        else:
            out[k] = None if v is None else str(v)[:500]
    return out


def app_from_env() -> FastAPI:
    """App factory for ``uvicorn --factory`` (multi-process serving): settings from env."""
    return create_app(Settings.from_env())
