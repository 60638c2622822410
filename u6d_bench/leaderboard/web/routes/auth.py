"""Logging in and out of the web pages (a session cookie for an API token); who am I."""

# no `from __future__ import annotations`: FastAPI resolves the Annotated aliases

from typing import Annotated

from fastapi import APIRouter, Form, Request
from fastapi.responses import HTMLResponse, RedirectResponse

from u6d_bench.leaderboard import security
from u6d_bench.leaderboard.storage import repository as repo
from u6d_bench.leaderboard.web.deps import (
    DB,
    SESSION_COOKIE,
    SESSION_MAX_AGE_S,
    Token,
    WebViewer,
    _rate,
    check_csrf,
    web_session_id,
)
from u6d_bench.leaderboard.web.schemas import MeOut
from u6d_bench.leaderboard.web.views import page, sub_out

router = APIRouter()


@router.get("/api/v1/me", response_model=MeOut, tags=["account"])
def api_me(request: Request, session: DB, rec: Token) -> MeOut:
    return MeOut(team=rec.team.name, token_prefix=rec.prefix,
                 submissions=[sub_out(request, session, s, rec.team_id)
                              for s in repo.team_submissions(session, rec.team_id)])


@router.get("/login", response_class=HTMLResponse, include_in_schema=False)
def login_page(request: Request, viewer: WebViewer):
    return page(request, "login.html", {"error": ""}, viewer=viewer)


@router.post("/login", include_in_schema=False)
def login(request: Request, session: DB,
          token: Annotated[str, Form(max_length=200)] = "",
          csrf: Annotated[str, Form(max_length=200)] = ""):
    settings = request.app.state.settings
    check_csrf(request, csrf)
    rec = repo.authenticate(session, token.strip())
    if rec is None:
        return page(request, "login.html", {"error": "unknown or revoked token"},
                    status=401)
    _rate(request, rec)
    sid = repo.create_web_session(session, rec.id)
    session.commit()
    resp = RedirectResponse("/me", status_code=303)
    resp.set_cookie(SESSION_COOKIE, security.make_session(settings.secret, sid),
                    max_age=SESSION_MAX_AGE_S, httponly=True, samesite="lax",
                    secure=settings.secure_cookies, path="/")
    return resp


@router.post("/logout", include_in_schema=False)
def logout(request: Request, session: DB, csrf: Annotated[str, Form(max_length=200)] = ""):
    check_csrf(request, csrf)
    sid = web_session_id(request)
    if sid:  # the cookie stops working everywhere, not only in this browser
        repo.end_web_session(session, sid)
        session.commit()
    resp = RedirectResponse("/", status_code=303)
    resp.delete_cookie(SESSION_COOKIE, path="/")
    return resp
