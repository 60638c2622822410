"""The request dependencies: database session, API token, web session, CSRF, lookups.

Everything shared lives on ``request.app.state`` (set by
:func:`u6d_bench.leaderboard.web.app.create_app`): ``settings``, ``engine``,
``sessionmaker``, ``blobs``, ``limiter`` (per token), ``anon_limiter`` (per address
without credentials), ``templates``, ``chart_cache`` and ``chart_lock``. :func:`gate` is
what :class:`~u6d_bench.leaderboard.web.middleware.GateMiddleware` checks of every
request before its body is read, by the route's :class:`Policy` (:data:`POLICIES`).
"""

# no `from __future__ import annotations`: FastAPI resolves the Annotated aliases

import math
from dataclasses import dataclass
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


#: The body limit of every route but the two uploads (bytes): forms and JSON are small.
SMALL_BODY_BYTES = 64 * 1024
UPLOAD = "upload"  # the body limit of the uploads: the upload limit plus 1 MB of form fields


@dataclass(frozen=True)
class Policy:
    """What the gate needs of a request before its body is read.

    auth : str
        ``"bearer"`` (a valid API token), ``"session"`` (a valid web session),
        ``"any"`` (either) or ``"none"`` (no credentials needed: the per-address budget
        applies unless valid credentials come with it).
    max_body : int or str
        Body limit in bytes, or ``UPLOAD``.
    quota : bool
        An upload: the split's quota (``?split=`` in the URL) is checked too.
    """

    auth: str
    max_body: int | str = SMALL_BODY_BYTES
    quota: bool = False


BODY_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
#: The policy of each route that takes a body, by method and route path. A route that
#: takes a body and is not listed gets :data:`DEFAULT_BODY_POLICY`: valid credentials
#: and a small body, so that a new route is guarded the day it is added.
POLICIES: dict[tuple[str, str], Policy] = {
    ("POST", "/api/v1/submissions"): Policy("bearer", UPLOAD, quota=True),
    ("POST", "/submit"): Policy("session", UPLOAD, quota=True),
    ("PATCH", "/api/v1/submissions/{sub_id}"): Policy("bearer"),
    ("DELETE", "/api/v1/submissions/{sub_id}"): Policy("bearer"),
    ("POST", "/submissions/{sub_id}/visibility"): Policy("session"),
    ("POST", "/submissions/{sub_id}/delete"): Policy("session"),
    ("POST", "/login"): Policy("none"),  # the token is in the body
    ("POST", "/logout"): Policy("none"),  # an expired session may log out
}
DEFAULT_BODY_POLICY = Policy("any")
#: Reading routes, and paths no route takes (404 and 405 read no body).
OPEN_POLICY = Policy("none")


def policy_of(method: str, route_path: str | None) -> Policy:
    """The gate's :class:`Policy` for a request matching ``route_path`` (None: no route)."""
    if route_path is None or method not in BODY_METHODS:
        return OPEN_POLICY
    return POLICIES.get((method, route_path), DEFAULT_BODY_POLICY)


def max_body(state, policy: Policy) -> int:
    if policy.max_body == UPLOAD:
        return state.settings.max_upload_bytes + (1 << 20)
    return int(policy.max_body)


def _bearer(auth: str) -> str | None:
    scheme, _, cred = auth.partition(" ")
    return cred.strip() if scheme.lower() == "bearer" and cred.strip() else None


def needs_io(state, policy: Policy, headers) -> bool:
    """Whether :func:`gate` must query the database (then it runs in a worker thread):
    it checks credentials that could be valid, an anonymous request needs no query."""
    auth, cookie = _credentials(headers)
    sid = security.session_id(state.settings.secret, cookie)  # a forged one: no query
    return policy.auth != "none" or _bearer(auth) is not None or sid is not None


def _valid(state, session, policy: Policy, auth: str, cookie: str | None):
    """The token record of the request's valid credentials that ``policy`` accepts."""
    rec = None
    if policy.auth in ("bearer", "any", "none") and _bearer(auth) is not None:
        rec = repo.authenticate(session, _bearer(auth))
    if rec is None and policy.auth in ("session", "any", "none"):
        rec = repo.token_of_web_session(
            session, security.session_id(state.settings.secret, cookie), SESSION_MAX_AGE_S)
    return rec


def gate(state, policy: Policy, method: str, path: str, query: str, headers, client: str):
    """See :class:`~u6d_bench.leaderboard.web.middleware.GateMiddleware`: the checks of a
    request before its body. Valid credentials (of the kind the route takes) are
    required unless ``policy.auth`` is ``"none"``; their token's rate limit is spent
    here for the routes that take a body (the routes then do not spend it again). A
    request without valid credentials (none, or junk such as ``Basic eA==`` or a forged
    session cookie) spends its client address's budget; valid ones skip it."""
    from urllib.parse import parse_qs

    settings = state.settings
    auth, cookie = _credentials(headers)
    rec = None
    if needs_io(state, policy, headers):
        with state.sessionmaker() as session:
            rec = _valid(state, session, policy, auth, cookie)
            if rec is None and policy.auth != "none":
                if policy.auth == "session":
                    return (401, "log in first (with your team's API token)", None)
                return (401, "this needs a valid API token: Authorization: Bearer <token>",
                        {"WWW-Authenticate": "Bearer"})
            if rec is not None and policy.auth != "none":
                wait = state.limiter.hit(rec.id)
                if wait:
                    return (429, f"rate limit: at most {settings.rate_per_minute} requests "
                            "a minute per token", {"Retry-After": max(1, math.ceil(wait))})
            if rec is not None and policy.quota:
                name = (parse_qs(query).get("split") or [""])[0]
                split = repo.get_split(session, name) if name else None
                if split is not None:
                    try:
                        service.check_quota(session, split, rec.team_id,
                                            settings.quota_per_day)
                    except service.QuotaExceeded as e:
                        return (429, str(e), {"Retry-After": math.ceil(e.retry_after_s)})
    if rec is not None or path == "/healthz" or path.startswith("/static/"):
        return None  # valid credentials: the per-token limits of the routes apply
    cost = settings.chart_cost if path.endswith((".svg", ".png")) else 1.0
    wait = state.anon_limiter.hit(("addr", client), cost)
    if wait:
        return (429, "rate limit: too many requests from this address without a "
                "token; log in or wait", {"Retry-After": max(1, math.ceil(wait))})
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
    """The gate already spent this request's rate limit (a route that takes a body)."""
    policy = request.scope.get("u6d.gated")
    return policy is not None and policy.auth != "none"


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
