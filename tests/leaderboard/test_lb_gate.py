"""The gate in front of every route (issue 23, item 2 and M2; H3 was its hole).

Every route of the app's route table that takes a body (POST, PUT, PATCH, DELETE) is
called at the ASGI level with a body far over its limit, by a counting ``receive``:
with no credentials or junk ones, the answer is 401 or 413 and the app pulls no byte of
the body where it answers 401 (authentication before the body), and never more than the
small limit of a form (64 KB) elsewhere; with valid credentials the body is still cut at
the route's limit. The routes are read from ``app.routes``, so a new route is covered
without editing this file. Requests with junk credentials (``Basic eA==``, a forged
session cookie, an unknown bearer token) spend the anonymous per-address budget.
"""

from __future__ import annotations

import re

import anyio
import lb_helpers
import lb_stack
import pytest

lb_stack.require_stack()

BODY_METHODS = {"POST", "PUT", "PATCH", "DELETE"}
CHUNK = 16 * 1024
SMALL = 64 * 1024
#: the only routes that may take a body larger than a form's (the uploads)
UPLOADS = {("POST", "/api/v1/submissions"), ("POST", "/submit")}
JUNK = {
    "no credentials": [],
    "unknown bearer token": [(b"authorization", b"Bearer u6d_wrong")],
    "basic auth": [(b"authorization", b"Basic eA==")],
    "forged session cookie": [(b"cookie", b"u6d_session=abc.def; u6d_csrf=x")],
}


def _call(app, method: str, path: str, headers, total: int, *, announce: bool):
    """``(status, body bytes the app pulled)`` of one request whose body of ``total``
    bytes is offered ``CHUNK`` at a time (with a Content-Length or chunked)."""
    pulled = 0
    out: dict = {}

    async def receive():
        nonlocal pulled
        if pulled >= total:
            return {"type": "http.request", "body": b"", "more_body": False}
        n = min(CHUNK, total - pulled)
        pulled += n
        return {"type": "http.request", "body": b"x" * n, "more_body": pulled < total}

    async def send(msg):
        if msg["type"] == "http.response.start":
            out.setdefault("status", msg["status"])

    hdrs = [(b"host", b"127.0.0.1"),
            (b"content-type", b"multipart/form-data; boundary=XyZ"), *headers]
    if announce:
        hdrs.append((b"content-length", str(total).encode()))
    else:
        hdrs.append((b"transfer-encoding", b"chunked"))
    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1",
             "method": method, "scheme": "http", "path": path, "raw_path": path.encode(),
             "query_string": b"", "root_path": "", "headers": hdrs,
             "client": ("127.0.0.1", 50000), "server": ("127.0.0.1", 80), "state": {}}

    async def main():
        await app(scope, receive, send)

    anyio.run(main)
    return out.get("status"), pulled


def _body_routes(app):
    """(method, path) of every route of the app that takes a body."""

    def walk(routes, prefix=""):
        for r in routes:
            if getattr(r, "original_router", None) is not None:  # FastAPI's included router
                yield from walk(r.original_router.routes,
                                prefix + getattr(r.include_context, "prefix", ""))
            elif getattr(r, "methods", None):
                yield from ((m, prefix + r.path) for m in sorted(set(r.methods) & BODY_METHODS))
            elif getattr(r, "routes", None):  # a Mount: only if it takes bodies
                yield from walk(r.routes, prefix + r.path)

    return list(walk(app.routes))


@pytest.fixture
def gated(tmp_path, bundle_path, bundle, db_url):
    """An app with a 1 MB upload limit, a team with a submission and a web session."""
    from fastapi.testclient import TestClient

    from u6d_bench.leaderboard import app as app_module
    from u6d_bench.leaderboard import security
    from u6d_bench.leaderboard.config import make_settings
    from u6d_bench.leaderboard.storage import repository as repo

    st = make_settings(tmp_path / "data", db_url, secret=b"gate", max_upload_bytes=1 << 20,
                       max_csv_bytes=5 << 20, rate_burst=10**6, rate_per_minute=10**6,
                       anon_burst=10**6, anon_rate_per_minute=10**6)
    engine, sm, (token,) = lb_helpers.open_store(st, bundle_path, ["gate"])
    with sm() as s:
        rec = repo.authenticate(s, token)
        sid = repo.create_web_session(s, rec.id)
        s.commit()
    app = app_module.create_app(st, engine=engine)
    f = lb_helpers.results_csv(bundle, tmp_path / "r.csv")
    with TestClient(app) as c:
        r = c.post("/api/v1/submissions", headers={"Authorization": f"Bearer {token}"},
                   data={"split": "tiny", "method": "m"},
                   files={"file": ("r.csv", f.read_bytes(), "text/csv")})
        assert r.status_code == 202, r.text
        sub_id = r.json()["id"]
    cookie = f"u6d_session={security.make_session(st.secret, sid)}"
    yield {"app": app, "token": token, "cookie": cookie, "sub_id": sub_id, "settings": st}
    engine.dispose()


def _fill(path: str, sub_id: int) -> str:
    path = path.replace("{sub_id}", str(sub_id)).replace("{split}", "tiny")
    return re.sub(r"\{[^}]+\}", "1", path)


def test_every_body_route_authenticates_before_reading_the_body(gated):
    """Before: PATCH /api/v1/submissions/{id} read (and parsed) its whole body, up to the
    upload limit, before it checked the token; every route had the upload's limit."""
    app = gated["app"]
    routes = _body_routes(app)
    assert ("PATCH", "/api/v1/submissions/{sub_id}") in routes and len(routes) >= 8
    upload_limit = gated["settings"].max_upload_bytes + (1 << 20)
    total = upload_limit + (2 << 20)  # over every route's limit
    failures = []
    for method, template in routes:
        path = _fill(template, gated["sub_id"])
        for what, headers in JUNK.items():
            for announce in (True, False):
                status, pulled = _call(app, method, path, headers, total, announce=announce)
                case = f"{method} {template} ({what}, {'length' if announce else 'chunked'})"
                if status not in (401, 413):
                    failures.append(f"{case}: HTTP {status}")
                elif status == 401 and pulled:
                    failures.append(f"{case}: 401 after reading {pulled} bytes")
                elif pulled > SMALL + CHUNK:
                    failures.append(f"{case}: {pulled} bytes read without credentials")
                elif announce and pulled:
                    failures.append(f"{case}: {pulled} bytes read past a Content-Length "
                                    "over the limit")
    assert not failures, "\n".join(failures)


def test_every_body_route_has_a_body_limit_with_valid_credentials(gated):
    """With a valid token and session the body is cut at the route's limit: a form's
    64 KB, the upload limit only for the two upload routes (or it is not read at all)."""
    app = gated["app"]
    valid = [(b"authorization", f"Bearer {gated['token']}".encode()),
             (b"cookie", gated["cookie"].encode())]
    upload_limit = gated["settings"].max_upload_bytes + (1 << 20)
    total = upload_limit + (2 << 20)
    failures = []
    for method, template in _body_routes(app):
        path = _fill(template, gated["sub_id"])
        limit = upload_limit if (method, template) in UPLOADS else SMALL
        for announce in (True, False):
            status, pulled = _call(app, method, path, valid, total, announce=announce)
            case = f"{method} {template} ({'length' if announce else 'chunked'})"
            if pulled == 0 and status is not None and status < 500:
                continue  # the route did not read the body at all (DELETE)
            if status != 413:
                failures.append(f"{case}: HTTP {status}, not 413")
            elif pulled > (0 if announce else limit + CHUNK):
                failures.append(f"{case}: {pulled} bytes read (limit {limit})")
    assert not failures, "\n".join(failures)


def test_a_route_added_later_is_walked_and_gated(gated):
    """A route nobody listed (a future one, added after the app is built) is found by
    the walk of ``app.routes`` and gated like the others: 401 before any byte of its
    body without credentials, 413 at the small limit with them."""
    from starlette.responses import JSONResponse

    from u6d_bench.leaderboard import app as app_module
    from u6d_bench.leaderboard.storage import make_engine

    engine = make_engine(gated["settings"].database_url)
    app = app_module.create_app(gated["settings"], engine=engine)

    async def future(request):  # reads its whole body, as a careless new route would
        return JSONResponse({"n": len(await request.body())})

    app.router.add_route("/api/v1/zz-future/{x}", future, methods=["POST", "PUT"])
    try:
        routes = _body_routes(app)
        assert {("POST", "/api/v1/zz-future/{x}"), ("PUT", "/api/v1/zz-future/{x}")} <= set(
            routes)
        valid = [(b"authorization", f"Bearer {gated['token']}".encode())]
        for method in ("POST", "PUT"):
            for what, headers in JUNK.items():
                status, pulled = _call(app, method, "/api/v1/zz-future/1", headers,
                                       4 << 20, announce=False)
                assert (status, pulled) == (401, 0), (method, what, status, pulled)
            status, pulled = _call(app, method, "/api/v1/zz-future/1", valid, 4 << 20,
                                   announce=False)
            assert status == 413 and pulled <= SMALL + CHUNK, (method, status, pulled)
    finally:
        engine.dispose()


def test_small_bodies_still_work_through_the_gate(gated):
    """The gate lets through what it should: PATCH and DELETE with a token."""
    from fastapi.testclient import TestClient

    h = {"Authorization": f"Bearer {gated['token']}"}
    with TestClient(gated["app"]) as c:
        sid = gated["sub_id"]
        r = c.patch(f"/api/v1/submissions/{sid}", headers=h, json={"method": "renamed"})
        assert r.status_code == 200 and r.json()["method"] == "renamed"
        r = c.patch(f"/api/v1/submissions/{sid}", json={"method": "x"})
        assert r.status_code == 401
        r = c.patch(f"/api/v1/submissions/{sid}", headers=h, content=b"{" + b" " * SMALL
                    + b"}", )
        assert r.status_code == 413
        assert c.delete(f"/api/v1/submissions/{sid}", headers=h).status_code == 204


# ------------------------------------------------------------------ M2
@pytest.mark.parametrize("what", ["basic auth", "forged session cookie",
                                  "unknown bearer token"])
def test_junk_credentials_do_not_skip_the_anonymous_budget(tmp_path, db_url, what):
    """Before: any Authorization header or any u6d_session cookie skipped the per-address
    budget, so charts were drawn without limit (106 in 20 s, both cores pinned)."""
    from fastapi.testclient import TestClient

    from u6d_bench.leaderboard import app as app_module
    from u6d_bench.leaderboard.config import make_settings

    settings = make_settings(tmp_path / "d", db_url, secret=b"s", anon_rate_per_minute=1,
                             anon_burst=25, chart_cost=10)
    headers = {k.decode(): v.decode() for k, v in JUNK[what]}
    with TestClient(app_module.create_app(settings)) as c:
        codes = [c.get("/submissions/1/curves.svg", headers=headers).status_code
                 for _ in range(3)]
    assert codes[2] == 429 and 429 not in codes[:2], codes


def test_valid_credentials_skip_the_anonymous_budget(gated, tmp_path, db_url):
    from fastapi.testclient import TestClient

    from u6d_bench.leaderboard import app as app_module
    from u6d_bench.leaderboard.config import make_settings

    st = gated["settings"]
    settings = make_settings(st.data_dir, db_url, secret=st.secret, anon_rate_per_minute=1,
                             anon_burst=25, chart_cost=10)
    app = app_module.create_app(settings)
    sid = gated["sub_id"]
    for headers in ({"Authorization": f"Bearer {gated['token']}"},
                    {"Cookie": gated["cookie"]}):
        with TestClient(app) as c:
            codes = [c.get(f"/submissions/{sid}/curves.svg", headers=headers).status_code
                     for _ in range(4)]
        assert 429 not in codes, (headers, codes)
    with TestClient(app) as c:  # and the same address without them is limited
        codes = [c.get(f"/submissions/{sid}/curves.svg").status_code for _ in range(4)]
    assert 429 in codes
