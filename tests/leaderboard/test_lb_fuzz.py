"""Property-based fuzzing of every API operation from the OpenAPI document: no 500s."""

from __future__ import annotations

import lb_helpers
import lb_stack
import pytest

lb_stack.require_stack()

schemathesis = pytest.importorskip("schemathesis",
                                   reason="pip install 'u6d-bench[leaderboard-test]'")
from hypothesis import HealthCheck, settings  # noqa: E402

TOKEN = {}


@pytest.fixture(scope="module")
def fuzz_app(tmp_path_factory, bundle_path, bundle):
    """An app on SQLite with one scored public and one private submission."""
    from fastapi.testclient import TestClient
    from lb_scorer import scorer

    from u6d_bench.leaderboard import app as app_module
    from u6d_bench.leaderboard.config import make_settings
    from u6d_bench.leaderboard.storage import make_engine, make_sessionmaker
    from u6d_bench.leaderboard.storage import repository as repo
    from u6d_bench.leaderboard.worker import run_worker

    tmp = tmp_path_factory.mktemp("fuzz")
    st = make_settings(tmp / "data", None, secret=b"fuzz", rate_per_minute=10**6,
                       anon_rate_per_minute=10**6, anon_burst=10**6,
                       rate_burst=10**6)
    engine = make_engine(st.database_url)
    app = app_module.create_app(st, engine=engine)
    with make_sessionmaker(engine)() as s:
        repo.add_split(s, st.bundle_dir, bundle_path)
        _, TOKEN["a"] = repo.create_team(s, "fuzz-a")
        _, TOKEN["b"] = repo.create_team(s, "fuzz-b")
        s.commit()
    with TestClient(app) as c:
        for i, public in enumerate(("true", "false")):
            f = lb_helpers.results_csv(bundle, tmp / f"r{i}.csv", noise_mm=2.0 + i)
            with open(f, "rb") as fh:
                r = c.post("/api/v1/submissions",
                           headers={"Authorization": f"Bearer {TOKEN['a']}"},
                           data={"split": "tiny", "method": f"m{i}", "public": public},
                           files={"file": ("r.csv", fh, "text/csv")})
            assert r.status_code == 202, r.text
    run_worker(st, engine, scorer=scorer(), once=True)
    return app


@pytest.fixture(scope="module")
def api_schema(fuzz_app):
    return schemathesis.openapi.from_asgi("/openapi.json", fuzz_app)


schema = schemathesis.pytest.from_fixture("api_schema")


@schema.parametrize()
@settings(max_examples=10, deadline=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
def test_no_server_error(case):
    # alternate between no token, team b's token (the other team) and team a's
    import zlib

    who = zlib.crc32(repr(case.path_parameters).encode() + repr(case.query).encode()) % 3
    headers = dict(case.headers or {})
    if who and not any(k.lower() == "authorization" for k in headers):
        headers["Authorization"] = f"Bearer {TOKEN['a' if who == 1 else 'b']}"
    response = case.call(headers=headers)
    assert response.status_code < 500, (case.method, case.formatted_path, response.text[:500])
