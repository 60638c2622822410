"""The request dependencies: database session, API token, web session, CSRF, lookups.

Everything shared lives on ``request.app.state`` (set by
:func:`u6d_bench.leaderboard.web.app.create_app`): ``settings``, ``engine``,
``sessionmaker``, ``blobs``, ``limiter`` (per token), ``anon_limiter`` (per address
without credentials), ``templates``, ``chart_cache`` and ``chart_lock``. :func:`gate` and
:func:`anon_gate` are the checks :class:`~u6d_bench.leaderboard.web.middleware.GateMiddleware`
runs before a body is read.
"""

# no `from __future__ import annotations`: FastAPI resolves the Annotated aliases

import math
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from fastapi import Path as PathParam
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session

from u6d_bench.leaderboard import security, service
from u6d_bench.leaderboard.storage import repository as repo
from u6d_bench.leaderboard.storage.models import ApiToken, Split, Submission

SESSION_COOKIE = "u6d_session"
CSRF_COOKIE = "u6d_csrf"
SESSION_MAX_AGE_S = 30 * 24 * 3600
MAX_ID = 2**31 - 1

IdParam = Annotated[int, PathParam(ge=1, le=MAX_ID, description="submission id")]
SplitParam = Annotated[
    str, PathParam(min_length=1, max_length=100, description="split name, e.g. novel")
]

bearer = HTTPBearer(auto_error=False, description="API token from `add-team`")


def db(request: Request):
    """The request's session. It takes a connection at its first query and gives it back
    at :func:`release` (which :func:`~u6d_bench.leaderboard.web.views.page` and
    :func:`~u6d_bench.leaderboard.web.views.chart` call before rendering) or at the end."""
    with request.app.state.sessionmaker() as s:
        request.state.db = s
        yield s


def release(request: Request) -> None:
    """Give the request session's connection back to the pool before slow work.

    The read transaction is committed (the loaded objects stay usable: the sessions do
    not expire on commit); a query after this takes a connection again, briefly. A
    session with unflushed changes is left alone (its route commits them itself).
    """
    s = getattr(request.state, "db", None)
    if s is not None and s.in_transaction() and not (s.new or s.dirty or s.deleted):
        s.commit()


def short_session(request: Request):
    """A session of its own for one quick lookup (authentication): closed, with its
    connection given back, before the route's slow work starts."""
    return request.app.state.sessionmaker()


DB = Annotated[Session, Depends(db)]


def _rate(request: Request, rec: ApiToken) -> None:
    settings = request.app.state.settings
    wait = request.app.state.limiter.hit(rec.id)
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


def anon_gate(state, method: str, path: str, query: str, headers, client: str):
    """The per-address budget of requests without credentials; "upload" for the
    uploads, which :func:`gate` checks. ``state`` is the app's ``app.state``."""
    if method == "POST" and path in ("/api/v1/submissions", "/submit"):
        return "upload"
    if path == "/healthz" or path.startswith("/static/"):
        return None
    auth, session_cookie = _credentials(headers)
    if auth or session_cookie:
        return None  # per-token limits apply in the routes
    cost = state.settings.chart_cost if path.endswith((".svg", ".png")) else 1.0
    wait = state.anon_limiter.hit(("addr", client), cost)
    if wait:
        return (429, "rate limit: too many requests from this address without a "
                "token; log in or wait", {"Retry-After": max(1, math.ceil(wait))})
    return None


def gate(state, method: str, path: str, query: str, headers, client: str):
    """See :class:`GateMiddleware`: the checks of an upload before its body."""
    from urllib.parse import parse_qs

    settings = state.settings
    auth, session_cookie = _credentials(headers)
    with state.sessionmaker() as session:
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
        wait = state.limiter.hit(rec.id)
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
    request: Request,
    creds: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]
) -> ApiToken | None:
    if creds is None:
        return None
    with short_session(request) as s:  # the connection goes back at once
        rec = repo.authenticate(s, creds.credentials)
    if rec is None:
        raise HTTPException(401, "invalid or revoked token",
                            headers={"WWW-Authenticate": "Bearer"})
    if not _gated(request):
        _rate(request, rec)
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
    return security.session_id(request.app.state.settings.secret,
                               request.cookies.get(SESSION_COOKIE))


def web_viewer(request: Request) -> ApiToken | None:
    sid = web_session_id(request)
    if sid is None:
        return None
    with short_session(request) as s:  # the connection goes back at once
        return repo.token_of_web_session(s, sid, SESSION_MAX_AGE_S)


WebViewer = Annotated[ApiToken | None, Depends(web_viewer)]


def check_csrf(request: Request, field: str | None) -> None:
    if not security.csrf_ok(request.app.state.settings.secret,
                            request.cookies.get(CSRF_COOKIE), field, web_session_id(request)):
        raise HTTPException(403, "the form has expired or did not come from this site: "
                            "reload the page and submit again")


def web_login_required(viewer: ApiToken | None) -> ApiToken:
    if viewer is None:
        raise HTTPException(401, "log in first (with your team's API token)")
    return viewer


# ------------------------------------------------------------------ lookups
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


def _quota_http(e) -> HTTPException:
    return HTTPException(429, str(e), headers={"Retry-After": str(math.ceil(e.retry_after_s))})
