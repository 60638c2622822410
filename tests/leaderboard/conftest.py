"""Fixtures of the leaderboard tests: the stack, a tiny bundle, both databases."""

from __future__ import annotations

import itertools
import os
import sys
from pathlib import Path

import pytest

# --import-mode=importlib puts nothing on sys.path: make the helper modules importable
sys.path.insert(0, str(Path(__file__).resolve().parent))

import lb_helpers  # noqa: E402

_counter = itertools.count()


@pytest.fixture(scope="session")
def bundle_path(tmp_path_factory):
    return lb_helpers.make_bundle(tmp_path_factory.mktemp("bundle") / "tiny.u6d")


@pytest.fixture(scope="session")
def bundle(bundle_path):
    from u6d_bench.datasets.bundle import load_bundle

    return load_bundle(bundle_path)


@pytest.fixture(scope="session")
def pg_cluster():
    """A throwaway PostgreSQL server for the whole session (stopped at the end)."""
    if not (lb_helpers.find_pg_bin("initdb") and lb_helpers.find_pg_bin("pg_ctl")):
        pytest.skip("PostgreSQL server binaries (initdb, pg_ctl) not installed: "
                    "apt-get install -y postgresql")
    pytest.importorskip("psycopg", reason="pip install 'psycopg[binary]'")
    cluster = lb_helpers.PostgresCluster().start()
    try:
        yield cluster
    finally:
        cluster.stop()


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request):
    """None (the default SQLite file in the data dir) or a fresh PostgreSQL database."""
    if request.param == "sqlite":
        return None
    cluster = request.getfixturevalue("pg_cluster")
    return cluster.create_database(f"t{os.getpid()}_{next(_counter)}")


@pytest.fixture
def settings(tmp_path, db_url):
    from u6d_bench.leaderboard.config import make_settings

    return make_settings(tmp_path / "data", db_url, secret=b"test-secret", lease_s=2.0)


@pytest.fixture
def stack(settings, bundle_path):
    """(app, engine, sessionmaker) with the tiny split registered."""
    from u6d_bench.leaderboard import app as app_module
    from u6d_bench.leaderboard import migrate
    from u6d_bench.leaderboard.storage import make_engine, make_sessionmaker
    from u6d_bench.leaderboard.storage import repository as repo

    engine = make_engine(settings.database_url)
    migrate.upgrade(engine, lock_dir=settings.data_dir)
    sm = make_sessionmaker(engine)
    with sm() as s:
        # the tests submit freely: lift the hidden-GT quota (test_lb_attacks tests it)
        repo.add_split(s, settings.bundle_dir, bundle_path).quota_per_day = 10**6
        s.commit()
    app = app_module.create_app(settings, engine=engine)
    yield app, engine, sm
    engine.dispose()


@pytest.fixture
def client(stack):
    from fastapi.testclient import TestClient

    with TestClient(stack[0]) as c:
        yield c


@pytest.fixture
def make_team(stack):
    from u6d_bench.leaderboard.storage import repository as repo

    def make(name):
        with stack[2]() as s:
            _, token = repo.create_team(s, name)
            s.commit()
        return {"Authorization": f"Bearer {token}"}, token

    return make


@pytest.fixture
def run_worker(stack, settings):
    """Process the queue in-process with the test scorer; returns jobs done."""
    from lb_scorer import scorer

    from u6d_bench.leaderboard.worker import run_worker as rw

    def run():
        return rw(settings, stack[1], scorer=scorer(), once=True)

    return run


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def live(request, tmp_path_factory, bundle_path):
    """A running `u6d-leaderboard serve` on a fresh data dir + database with split `tiny`."""
    from u6d_bench.leaderboard.config import make_settings
    from u6d_bench.leaderboard.storage import repository as repo

    tmp = tmp_path_factory.mktemp(f"live-{request.param}")
    db_url = None
    if request.param == "postgresql":
        db_url = request.getfixturevalue("pg_cluster").create_database(f"live_{tmp.name}"[:60])
    st = make_settings(tmp / "data", db_url)
    engine, sm, _ = lb_helpers.open_store(st, bundle_path)

    def team(name):
        with sm() as s:
            _, token = repo.create_team(s, name)
            s.commit()
        return token

    server, url = lb_helpers.start_server(st.data_dir, db_url, tmp / "server.log")
    try:
        yield {"url": url, "data": st.data_dir, "db": db_url, "team": team, "tmp": tmp}
    finally:
        server.kill()
        engine.dispose()


@pytest.fixture
def procs():
    """Worker processes started by a test; killed at its end."""
    started = []
    yield started
    for p in started:
        p.kill()
