"""The web application: HTML pages and the JSON API (FastAPI).

``create_app(settings)`` builds the app, applying the database migrations first. Pages
are rendered on the server with Jinja2 (autoescaping on) and need no JavaScript; charts
are SVG made by matplotlib. The JSON API lives under ``/api/v1`` and is described by the
OpenAPI document at ``/openapi.json``.

Authentication: the API takes ``Authorization: Bearer <token>``; the web pages use a
signed session cookie set by the login form (which takes the same token). Web forms carry
a CSRF field (signed double submit). No route serves a bundle or any file by a name a
user sent: submissions are stored by SHA-256 and bundles by their checksum.

The routes live in :mod:`u6d_bench.leaderboard.web.routes` (one router per resource), their
dependencies in :mod:`~u6d_bench.leaderboard.web.deps`; what they share is on
``app.state`` (listed there).
"""

import threading
from collections import OrderedDict

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from u6d_bench import __version__
from u6d_bench.errors import U6DError
from u6d_bench.leaderboard import migrate, security
from u6d_bench.leaderboard.config import Settings
from u6d_bench.leaderboard.overlays import OverlayRenderer
from u6d_bench.leaderboard.storage import BlobStore, make_engine, make_sessionmaker, spool
from u6d_bench.leaderboard.web import deps
from u6d_bench.leaderboard.web.middleware import (
    FaultMiddleware,
    GateMiddleware,
    SecurityHeadersMiddleware,
)
from u6d_bench.leaderboard.web.routes import auth, charts, pages, splits, submissions
from u6d_bench.leaderboard.web.schemas import Problem, RejectedOut
from u6d_bench.leaderboard.web.text import Rejected
from u6d_bench.leaderboard.web.views import HERE, make_templates, page, wants_html


def create_app(settings: Settings, *, engine=None, migrate_db: bool = True) -> FastAPI:
    """The leaderboard app for ``settings`` (migrates the database unless told not to)."""
    engine = engine or make_engine(settings.database_url)
    if migrate_db:
        migrate.upgrade(engine, lock_dir=settings.data_dir)
    # the spools of dead processes go at once (storage.spool: their owner's lock is
    # free), a live one's stay; unnamed strays after twice the upload deadline
    spool.clean_dead(settings.tmp_dir, max_age_s=2 * settings.upload_timeout_s + 60)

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
    st = app.state
    st.settings = settings
    st.engine = engine
    st.sessionmaker = make_sessionmaker(engine)
    st.blobs = BlobStore(settings.blob_dir)
    st.limiter = security.RateLimiter(settings.rate_per_minute, settings.rate_burst)
    st.anon_limiter = security.RateLimiter(settings.anon_rate_per_minute, settings.anon_burst)
    st.templates = make_templates()
    st.chart_cache = OrderedDict()  # (key) -> bytes, at most 256, least recently used out
    st.chart_lock = threading.Lock()
    st.overlays = OverlayRenderer(settings, exists=lambda sub_id: _exists(st.sessionmaker,
                                                                          sub_id))

    # the one gate in front of every route: body size, then credentials, then rate and
    # quota, before a byte of the body is read (deps.POLICIES says what each route needs)
    app.add_middleware(GateMiddleware, router=app.router, policy_of=deps.policy_of,
                       max_body=lambda policy: deps.max_body(st, policy),
                       check=lambda *a: deps.gate(st, *a),
                       needs_io=lambda *a: deps.needs_io(st, *a))
    app.add_middleware(SecurityHeadersMiddleware)
    # the outermost: a fault anywhere inside (gate included) answers 503/507, never 500
    app.add_middleware(FaultMiddleware)
    app.mount("/static", StaticFiles(directory=str(HERE / "static")), name="static")

    app.add_exception_handler(StarletteHTTPException, http_error)
    app.add_exception_handler(Rejected, rejected)
    app.add_exception_handler(U6DError, u6d_error)
    app.add_exception_handler(RequestValidationError, bad_request)

    for r in (splits, submissions, auth, charts, pages):
        app.include_router(r.router)
    return app


# ---------------------------------------------------------------- error handlers
async def http_error(request: Request, exc: StarletteHTTPException):
    if wants_html(request):
        return page(request, "error.html", {"status": exc.status_code,
                                            "message": str(exc.detail)},
                    status=exc.status_code, headers=getattr(exc, "headers", None))
    return JSONResponse({"detail": exc.detail}, status_code=exc.status_code,
                        headers=getattr(exc, "headers", None))


async def rejected(request: Request, exc: Rejected):
    v = exc.validation
    body = RejectedOut(
        detail=exc.detail,
        errors=[Problem(**_problem_str(p)) for p in (v.errors if v else [])],
        warnings=[Problem(**_problem_str(p)) for p in (v.warnings if v else [])],
        report=v.text if v else "",
    )
    return JSONResponse(body.model_dump(), status_code=422)


async def u6d_error(request: Request, exc: U6DError):
    return JSONResponse({"detail": str(exc)}, status_code=400)


async def bad_request(request: Request, exc: RequestValidationError):
    errors = [{"loc": list(e.get("loc", ())), "msg": e.get("msg", ""),
               "type": e.get("type", "")} for e in exc.errors()]
    return JSONResponse({"detail": errors}, status_code=422)


def _problem_str(p: dict) -> dict:
    out = {}
    for k in ("line", "column", "value", "message", "fix", "severity"):
        v = p.get(k)
        if k == "line":
            out[k] = v if isinstance(v, int) else None
        else:
            out[k] = None if v is None else str(v)[:500]
    return out


def _exists(sessionmaker, sub_id: int) -> bool:
    from u6d_bench.leaderboard.storage.models import Submission

    with sessionmaker() as s:
        return s.get(Submission, sub_id) is not None


def app_from_env() -> FastAPI:
    """App factory for ``uvicorn --factory`` (multi-process serving): settings from env."""
    return create_app(Settings.from_env())
