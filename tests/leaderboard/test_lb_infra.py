"""Issue 23 items 3, 5, 6: no slow work under a database connection (M1), infrastructure
faults answered 503/507 with Retry-After on every route (L7), workers that survive a
PostgreSQL restart and a full disk (H7), stored files checked against their SHA-256 (M5),
spools of dead processes removed at start (L3), and the load check (item 3) at a small
size. In-process where the database is the point (SQLite and PostgreSQL); real processes
where a process dies."""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import logging
import os
import re
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import lb_helpers
import lb_stack
import pytest

lb_stack.require_stack()


def _upload(client, headers, path, *, split="tiny", method="m", **fields):
    with open(path, "rb") as f:
        return client.post("/api/v1/submissions", headers=headers,
                           data={"split": split, "method": method, **fields},
                           files={"file": (path.name, f, "text/csv")})


def _unlimited(settings):
    """The test's settings without rate limits (these tests send many requests)."""
    return dataclasses.replace(settings, rate_per_minute=10**6, rate_burst=10**6,
                               anon_rate_per_minute=10**6, anon_burst=10**6)


# --------------------------------------------------------------------- M1
def test_no_connection_held_during_slow_work(stack, settings, make_team, run_worker, bundle,
                                             tmp_path, monkeypatch):
    """Spooling, validation, HTML and chart rendering run with no database connection
    checked out (a request that held one through them exhausted the pool under load)."""
    from fastapi.testclient import TestClient

    from u6d_bench.leaderboard import charts, scoring
    from u6d_bench.leaderboard.storage.models import Split

    app, engine, _ = stack
    seen: dict[str, list[int]] = {}

    def probe(name, fn):
        def wrapped(*a, **kw):
            seen.setdefault(name, []).append(engine.pool.checkedout())
            return fn(*a, **kw)
        return wrapped

    for mod, name in ((scoring, "spool_upload"), (scoring, "validate_upload"),
                      (charts, "curves_chart"), (charts, "per_object_chart"),
                      (charts, "visibility_chart")):
        monkeypatch.setattr(mod, name, probe(name, getattr(mod, name)))
    import jinja2

    monkeypatch.setattr(jinja2.Template, "render",
                        probe("template", jinja2.Template.render))
    h, _ = make_team("slow-work")
    with stack[2]() as s:  # a public-GT split: its curves and analysis are drawn
        s.query(Split).filter(Split.name == "tiny").one().gt_hidden = False
        s.commit()
    with TestClient(app) as client:
        r = _upload(client, h, lb_helpers.results_csv(bundle, tmp_path / "a.csv", noise_mm=2))
        assert r.status_code == 202, r.text
        sid = r.json()["id"]
        run_worker()
        for path in ("/", "/splits/tiny", f"/submissions/{sid}", f"/compare?a={sid}&b={sid}",
                     f"/submissions/{sid}/curves.svg", f"/submissions/{sid}/per_object.svg",
                     f"/submissions/{sid}/visibility.svg",
                     f"/compare/curves.svg?a={sid}&b={sid}"):
            assert client.get(path).status_code == 200, path
    assert set(seen) == {"spool_upload", "validate_upload", "curves_chart",
                         "per_object_chart", "visibility_chart", "template"}, seen
    held = {k: v for k, v in seen.items() if any(v)}
    assert not held, f"connections checked out during slow work: {held}"


def test_concurrent_uploads_on_a_small_pool_answer_202_or_503(stack, settings, make_team,
                                                              bundle, tmp_path):
    """M1 at a small size: 24 uploads at once from 4 teams on a pool of 2 connections
    whose checkout waits 0.5 s. Every answer is 202 or 503 with Retry-After (at 59e6042
    the upload held its connection through spooling and validation, and a pool timeout
    answered 500); a client that comes back gets its 202; each acknowledged upload is
    stored once, with its own bytes. (The full measurement, 200 uploads with real
    processes: benchmarks/bench_lb_load.py.)"""
    import hashlib
    from concurrent.futures import ThreadPoolExecutor

    from fastapi.testclient import TestClient

    from u6d_bench.leaderboard.storage import make_engine
    from u6d_bench.leaderboard.storage.models import Submission
    from u6d_bench.leaderboard.web import app as web_app

    _, _, sm = stack
    small = make_engine(settings.database_url, pool_size=2, max_overflow=0, pool_timeout=0.5)
    app = web_app.create_app(_unlimited(settings), engine=small, migrate_db=False)
    heads = [make_team(f"load-{t}")[0] for t in range(4)]
    files = [lb_helpers.results_csv(bundle, tmp_path / f"u{i}.csv", noise_mm=0.5 + 0.1 * i,
                                    seed=i) for i in range(24)]
    answers: list[list[int]] = [[] for _ in files]

    def send(i):
        for _ in range(200):  # comes back at once (the test does not wait Retry-After)
            r = _upload(client, heads[i % 4], files[i], method=f"m{i}")
            answers[i].append(r.status_code)
            if r.status_code != 503:
                return r
            assert r.headers.get("retry-after", "").isdigit(), r.headers
        return r

    try:
        with TestClient(app, raise_server_exceptions=False) as client, \
                ThreadPoolExecutor(len(files)) as ex:
            final = list(ex.map(send, range(len(files))))
    finally:
        small.dispose()
    codes = {c for a in answers for c in a}
    assert codes <= {202, 503}, answers
    assert [r.status_code for r in final] == [202] * len(files), answers
    ids = [r.json()["id"] for r in final]
    assert len(set(ids)) == len(files)
    with sm() as s:
        stored = {x.id: x for x in s.query(Submission).filter(Submission.id.in_(ids))}
    assert len(stored) == len(files)
    for i, sid in enumerate(ids):
        assert stored[sid].sha256 == hashlib.sha256(files[i].read_bytes()).hexdigest()
        assert stored[sid].status == "queued"


# --------------------------------------------------------------------- L7
def flat_routes(routes):
    """Every route of a route table, included routers opened (FastAPI >= 0.16x keeps
    them as ``_IncludedRouter`` entries whose routes ``effective_candidates`` lists)."""
    for r in routes:
        if hasattr(r, "effective_candidates"):
            yield from flat_routes(r.effective_candidates())
        elif hasattr(r, "original_router"):
            yield from flat_routes(r.original_router.routes)
        else:
            yield r


def _route_requests(app, sub_id):
    """One request per route of the app's route table (every method), path parameters
    filled in; the ones that end sessions or delete last."""
    from starlette.routing import Mount

    fill = {"sub_id": str(sub_id), "k": "0", "fmt": "svg", "split": "tiny"}
    out = []
    for route in flat_routes(app.routes):
        if isinstance(route, Mount):
            out.append(("GET", f"{route.path}/style.css"))
            continue
        path = re.sub(r"\{(\w+)(:\w+)?\}", lambda m: fill.get(m.group(1), "1"), route.path)
        for method in sorted(set(getattr(route, "methods", None) or {"GET"}) - {"HEAD"}):
            out.append((method, path))
    assert len(out) >= 30, out  # the table is read, not a list kept here
    last = ("delete", "logout", "DELETE")
    return sorted(out, key=lambda mp: any(w in mp[0] + mp[1] for w in last))


def _send(client, method, path, headers, csrf, token, sub_id):
    url = f"{path}?a={sub_id}&b={sub_id}&split=tiny"
    if method == "POST":
        return client.post(url, headers=headers,
                           data={"split": "tiny", "method": "m", "csrf": csrf,
                                 "token": token, "public": "1"},
                           files={"file": ("r.csv", b"scene_id,im_id,obj_id\n", "text/csv")})
    if method == "PATCH":
        return client.patch(url, headers=headers, json={"public": True})
    return client.request(method, url, headers=headers)


@pytest.mark.parametrize("fault", ["database down", "pool exhausted"])
def test_infrastructure_faults_answer_503_on_every_route(fault, stack, settings, make_team,
                                                         run_worker, bundle, tmp_path):
    """Every route of the route table, with a token and a logged-in session: where the
    healthy app touches the database, the faulty one answers 503 with Retry-After; no
    route answers 500 (the gate before the body included)."""
    from fastapi.testclient import TestClient
    from sqlalchemy import event

    from u6d_bench.leaderboard import security
    from u6d_bench.leaderboard.storage import make_engine, make_sessionmaker
    from u6d_bench.leaderboard.storage import repository as repo
    from u6d_bench.leaderboard.web import app as web_app

    if fault == "database down" and settings.db_url:
        pytest.skip("the unreachable server is the same whatever the healthy database")
    _, engine, sm = stack
    h, token = make_team("faults")
    app = web_app.create_app(_unlimited(settings), engine=engine, migrate_db=False)
    with TestClient(app) as c:
        r = _upload(c, h, lb_helpers.results_csv(bundle, tmp_path / "a.csv", noise_mm=1))
        assert r.status_code == 202, r.text
    sub_id = r.json()["id"]
    run_worker()
    with sm() as s:
        rec = repo.authenticate(s, token)
        sid = repo.create_web_session(s, rec.id)
        s.commit()
    cookie = security.make_session(settings.secret, sid)
    csrf = security.csrf_field(settings.secret, "csrf-cookie", sid)
    headers = {**h, "cookie": f"u6d_session={cookie}; u6d_csrf=csrf-cookie",
               "accept": "text/html"}

    if fault == "database down":  # nothing listens there: connection refused at once
        bad = make_engine(f"postgresql+psycopg://u6d@127.0.0.1:{lb_helpers.free_port()}/x")
        held = None
    else:  # the only connection of a one-connection pool is taken
        bad = make_engine(settings.database_url, pool_size=1, max_overflow=0,
                          pool_timeout=0.05)
        held = bad.connect()
        held.exec_driver_sql("SELECT 1")
    checkouts = []
    event.listen(engine, "checkout", lambda *a: checkouts.append(1))
    good_sm, bad_sm = app.state.sessionmaker, make_sessionmaker(bad)
    failures = []
    try:
        with TestClient(app, raise_server_exceptions=False) as client:
            for method, path in _route_requests(app, sub_id):
                app.state.sessionmaker = bad_sm
                r_bad = _send(client, method, path, headers, csrf, token, sub_id)
                app.state.sessionmaker = good_sm
                checkouts.clear()
                r_good = _send(client, method, path, headers, csrf, token, sub_id)
                used_db = bool(checkouts)
                where = f"{method} {path} ({fault}, healthy {r_good.status_code})"
                if r_bad.status_code == 500:
                    failures.append(f"{where}: 500")
                elif used_db and (r_bad.status_code != 503
                                  or not r_bad.headers.get("retry-after", "").isdigit()):
                    failures.append(f"{where}: {r_bad.status_code} "
                                    f"retry-after={r_bad.headers.get('retry-after')}")
    finally:
        if held is not None:
            held.close()
        bad.dispose()
    assert not failures, "\n".join(failures)


def test_locked_sqlite_answers_503_not_500(tmp_path, bundle_path, bundle):
    """A writer holding SQLite's lock past the busy timeout: the upload is told to come
    back (503, Retry-After), nothing half-stored."""
    from fastapi.testclient import TestClient

    from u6d_bench.leaderboard.config import make_settings
    from u6d_bench.leaderboard.web import app as web_app

    st = make_settings(tmp_path / "data", None, secret=b"s")
    engine, _, (token,) = lb_helpers.open_store(st, bundle_path, ["locked"],
                                                busy_timeout_s=0.2)
    app = web_app.create_app(st, engine=engine, migrate_db=False)
    lock = sqlite3.connect(st.data_dir / "leaderboard.sqlite", isolation_level=None)
    lock.execute("BEGIN EXCLUSIVE")
    try:
        with TestClient(app, raise_server_exceptions=False) as client:
            r = _upload(client, {"Authorization": f"Bearer {token}"},
                        lb_helpers.results_csv(bundle, tmp_path / "a.csv"))
    finally:
        lock.execute("ROLLBACK")
        lock.close()
    assert r.status_code == 503 and int(r.headers["retry-after"]) > 0, (r.status_code, r.text)
    assert "busy" in r.json()["detail"]
    assert not list((st.data_dir / "tmp").glob("*.csv"))
    engine.dispose()


# --------------------------------------------------------------------- H7
def _worker_thread(settings, engine, scorer, **kw):
    from u6d_bench.leaderboard.worker import run_worker

    out: dict = {}

    def run():
        try:
            out["n"] = run_worker(settings, engine, scorer=scorer, poll_s=0.05, **kw)
        except BaseException as e:  # noqa: BLE001 - the test reports it
            out["error"] = e

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t, out


def _status(sm, sub_id):
    from u6d_bench.leaderboard.storage.models import Job, Submission

    with sm() as s:
        sub = s.get(Submission, sub_id)
        job = s.query(Job).filter(Job.submission_id == sub_id).one()
        return sub.status, job.status, job.attempts, sub.iadd_auc


def test_worker_survives_a_postgresql_restart(tmp_path, bundle_path, bundle, caplog):
    """The PostgreSQL server stops while a job is being scored and while the worker
    waits for work, and comes back: the worker waits (and says so), the job is scored
    once, in its first attempt, and the next job too."""
    if not (lb_helpers.find_pg_bin("initdb") and lb_helpers.find_pg_bin("pg_ctl")):
        pytest.skip("PostgreSQL server binaries (initdb, pg_ctl) not installed")
    pytest.importorskip("psycopg")
    from fastapi.testclient import TestClient
    from lb_scorer import scorer as real_scorer

    from u6d_bench.leaderboard.config import make_settings
    from u6d_bench.leaderboard.web import app as web_app

    cluster = lb_helpers.PostgresCluster().start()  # its own: the shared one stays up
    try:
        url = cluster.create_database("restart")
        st = make_settings(tmp_path / "data", url, secret=b"s", lease_s=30.0)
        engine, sm, (token,) = lb_helpers.open_store(st, bundle_path, ["restart"])
        h = {"Authorization": f"Bearer {token}"}
        client = TestClient(web_app.create_app(st, engine=engine, migrate_db=False))
        r = _upload(client, h, lb_helpers.results_csv(bundle, tmp_path / "a.csv", noise_mm=1))
        assert r.status_code == 202, r.text
        first = r.json()["id"]
        scoring, resume = threading.Event(), threading.Event()

        def scorer(path, b, **kw):
            scoring.set()
            assert resume.wait(30)
            return real_scorer()(path, b, **kw)

        caplog.set_level(logging.WARNING, logger="u6d_bench.leaderboard.worker")
        stop = threading.Event()
        t, out = _worker_thread(st, engine, scorer, stop=stop)
        assert scoring.wait(30)
        cluster.stop_server()  # mid-job: the outcome cannot be written
        resume.set()
        lb_helpers.wait_for(lambda: "recording the outcome: waiting for the database"
                            in caplog.text, timeout=20, what="the worker to wait")
        cluster.start_server()
        lb_helpers.wait_for(lambda: _status(sm, first)[0] == "scored", timeout=30,
                            what="the job scored after the restart")
        assert _status(sm, first)[1:3] == ("scored", 1)  # one attempt, never re-claimed
        # the server goes away again while the worker polls an empty queue
        cluster.stop_server()
        lb_helpers.wait_for(lambda: "claiming a job: waiting for the database" in caplog.text,
                            timeout=20, what="the idle worker to wait")
        cluster.start_server()
        assert t.is_alive(), out
        r = _upload(client, h, lb_helpers.results_csv(bundle, tmp_path / "b.csv", noise_mm=2))
        assert r.status_code == 202, r.text
        lb_helpers.wait_for(lambda: _status(sm, r.json()["id"])[0] == "scored", timeout=30,
                            what="the next job scored")
        stop.set()
        t.join(30)
        assert "error" not in out and out["n"] == 2, out
        engine.dispose()
    finally:
        cluster.stop()


@pytest.fixture
def small_disk(tmp_path):
    """A 6 MB tmpfs mounted on a temporary folder (needs root; skipped otherwise)."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    try:
        subprocess.run(["mount", "-t", "tmpfs", "-o", "size=6m,mode=0700", "tmpfs", str(mnt)],
                       check=True, capture_output=True, timeout=30)
    except (OSError, subprocess.SubprocessError) as e:
        pytest.skip(f"cannot mount a small tmpfs here (root needed): {e}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False, capture_output=True,
                       timeout=30)


def _fill(disk: Path) -> Path:
    """Fill the file system of ``disk`` to the last byte; the filler file's path."""
    filler = disk / "filler"
    with open(filler, "wb", buffering=0) as f:  # unbuffered: nothing left to flush
        for size in (1 << 20, 1 << 12, 1):
            try:
                while True:
                    f.write(b"\0" * size)
            except OSError as e:
                assert e.errno == errno.ENOSPC, e
    return filler


def test_full_disk_on_sqlite_worker_waits_and_uploads_get_507(small_disk, bundle_path,
                                                              bundle, tmp_path, caplog):
    """SQLite's file on a full disk: the worker cannot write its job's outcome, waits
    (saying for what) and finishes it once space is back, scored once; an upload
    meanwhile is answered 507 with Retry-After, never 500."""
    from fastapi.testclient import TestClient
    from lb_scorer import scorer as real_scorer

    from u6d_bench.leaderboard.config import make_settings
    from u6d_bench.leaderboard.web import app as web_app

    st = make_settings(small_disk / "data", None, secret=b"s", lease_s=30.0)
    engine, sm, (token,) = lb_helpers.open_store(st, bundle_path, ["disk"])
    h = {"Authorization": f"Bearer {token}"}
    client = TestClient(web_app.create_app(st, engine=engine, migrate_db=False),
                        raise_server_exceptions=False)
    r = _upload(client, h, lb_helpers.results_csv(bundle, tmp_path / "a.csv", noise_mm=1))
    assert r.status_code == 202, r.text
    sub = r.json()["id"]
    full = threading.Event()

    def scorer(path, b, **kw):
        out = real_scorer()(path, b, **kw)
        # the WAL emptied first, so that writing the outcome needs new blocks
        with contextlib.closing(sqlite3.connect(st.data_dir / "leaderboard.sqlite")) as c:
            c.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        _fill(small_disk)
        full.set()
        return out

    caplog.set_level(logging.WARNING, logger="u6d_bench.leaderboard.worker")
    t, out = _worker_thread(st, engine, scorer, max_jobs=1)
    assert full.wait(60)
    try:
        lb_helpers.wait_for(lambda: "recording the outcome: waiting for" in caplog.text,
                            timeout=20, what="the worker to wait for space")
        r = _upload(client, h, lb_helpers.results_csv(bundle, tmp_path / "b.csv", noise_mm=2))
        assert r.status_code == 507 and int(r.headers["retry-after"]) > 0, (r.status_code,
                                                                          r.text)
        assert _status(sm, sub)[0] == "scoring" and t.is_alive(), out
    finally:
        (small_disk / "filler").unlink()
    t.join(30)
    assert "error" not in out and out.get("n") == 1, out
    assert _status(sm, sub)[:3] == ("scored", "scored", 1)
    engine.dispose()


def test_stopped_while_waiting_leaves_the_job_to_the_lease(stack, settings, make_team,
                                                          bundle, tmp_path, client):
    """A worker told to stop while it waits for its database gives the job up without
    failing it; the lease runs out and the next worker scores it (never abandoned)."""
    from lb_scorer import scorer as real_scorer

    from u6d_bench.leaderboard import worker as w

    _, engine, sm = stack
    h, _ = make_team("stopper")
    r = _upload(client, h, lb_helpers.results_csv(bundle, tmp_path / "a.csv", noise_mm=1))
    sub = r.json()["id"]
    stop = threading.Event()
    real_finish = w.finish_job
    down = {"on": True}

    def finish(*a, **kw):
        if down["on"]:
            stop.set()
            from sqlalchemy.exc import OperationalError
            raise OperationalError("UPDATE jobs", {}, Exception("server closed the "
                                                                  "connection"))
        return real_finish(*a, **kw)

    w.finish_job = finish
    try:
        n = w.run_worker(settings, engine, scorer=real_scorer(), stop=stop, poll_s=0.05)
    finally:
        w.finish_job = real_finish
    assert n == 1 and _status(sm, sub)[:2] == ("scoring", "scoring")
    time.sleep(settings.lease_s + 0.2)
    down["on"] = False
    assert w.run_worker(settings, engine, scorer=real_scorer(), once=True) == 1
    assert _status(sm, sub)[:3] == ("scored", "scored", 2)


# --------------------------------------------------------------------- M5
def _corrupt_in_place(path: Path) -> None:
    """Change one digit of the first row's translation: same size, still valid CSV."""
    data = bytearray(path.read_bytes())
    line2 = data.index(b"\n") + 1
    fields = data[line2:data.index(b"\n", line2)].split(b",")
    t_at = line2 + sum(len(f) + 1 for f in fields[:5])
    digit = next(i for i in range(t_at, t_at + 20) if chr(data[i]).isdigit())
    before = os.stat(path).st_size
    data[digit] = ord(str((int(chr(data[digit])) + 5) % 10))
    with open(path, "r+b") as f:  # in place: the same inode, as a disk fault would
        f.write(bytes(data))
    assert os.stat(path).st_size == before


def test_damaged_blob_is_quarantined_and_fails_its_job(stack, settings, make_team,
                                                       run_worker, bundle, tmp_path,
                                                       client, caplog):
    h, _ = make_team("damaged")
    f = lb_helpers.results_csv(bundle, tmp_path / "a.csv", noise_mm=1)
    r = _upload(client, h, f)
    sub, sha = r.json()["id"], r.json()["sha256"]
    blob = stack[0].state.blobs.path(sha)
    _corrupt_in_place(blob)
    caplog.set_level(logging.ERROR, logger="u6d_bench.leaderboard.integrity")
    run_worker()
    doc = client.get(f"/api/v1/submissions/{sub}", headers=h).json()
    assert doc["status"] == "failed" and doc["scores"]["iadd"] is None, doc
    assert "damaged" in doc["error"] and "quarantined" in doc["error"], doc["error"]
    assert "upload the file again" in doc["error"] and str(settings.data_dir) not in doc["error"]
    assert not blob.exists()
    q = list((settings.blob_dir / "quarantine").glob(f"{sha}.*"))
    assert len(q) == 1 and q[0].stat().st_size == f.stat().st_size
    assert "INTEGRITY" in caplog.text and sha in caplog.text and str(q[0]) in caplog.text


def test_damaged_blob_not_reused_for_an_identical_upload(stack, settings, make_team,
                                                         run_worker, bundle, tmp_path,
                                                         client, caplog):
    """Another team uploads the same bytes after the stored copy was damaged in place:
    the damaged copy is quarantined (and logged), the new upload's verified bytes are
    stored, and it scores what the file scores (it scored 61 for 97 before)."""
    from lb_scorer import scorer

    from u6d_bench.leaderboard.scoring import headline

    f = lb_helpers.results_csv(bundle, tmp_path / "same.csv", noise_mm=1)
    ha, _ = make_team("first-team")
    hb, _ = make_team("second-team")
    a = _upload(client, ha, f).json()
    run_worker()
    blob = stack[0].state.blobs.path(a["sha256"])
    _corrupt_in_place(blob)
    caplog.set_level(logging.ERROR, logger="u6d_bench.leaderboard.integrity")
    b = _upload(client, hb, f)
    assert b.status_code == 202, b.text
    run_worker()
    doc = client.get(f"/api/v1/submissions/{b.json()['id']}", headers=hb).json()
    assert doc["status"] == "scored", doc
    assert blob.read_bytes() == f.read_bytes()
    ref = round(headline(scorer()(f, bundle)[0])["iadd"], 2)  # the split's GT is hidden
    assert doc["scores"]["iadd"] == pytest.approx(ref, abs=1e-9)
    assert client.get(f"/api/v1/submissions/{a['id']}", headers=ha).json()["scores"][
        "iadd"] == pytest.approx(ref, abs=1e-9)
    assert len(list((settings.blob_dir / "quarantine").glob(f"{a['sha256']}.*"))) == 1
    assert "INTEGRITY" in caplog.text


# --------------------------------------------------------------------- L3
_SPOOLER = """
import sys, time
from pathlib import Path
from u6d_bench.leaderboard import scoring

class Stalled:  # an upload whose sender stopped after two bytes
    n = 0
    def read(self, k=-1):
        self.n += 1
        if self.n == 1:
            return b"sc"
        print("spooling", flush=True)
        time.sleep(120)
        return b""

scoring.spool_upload(Stalled(), Path(sys.argv[1]), max_bytes=10**6, max_csv_bytes=10**6)
"""


def test_spools_of_a_killed_process_removed_at_start_a_live_ones_kept(settings, stack):
    """Two processes spool an upload into the same data dir; one is SIGKILLed. The next
    start removes the dead one's spool at once (it survived 11 min before) and keeps the
    live one's, however young or old."""
    from u6d_bench.leaderboard.web import app as web_app

    tmp = settings.tmp_dir
    procs = [subprocess.Popen([sys.executable, "-c", _SPOOLER, str(tmp)],
                              stdout=subprocess.PIPE, env=lb_helpers.env_for_subprocess(),
                              start_new_session=True) for _ in range(2)]
    try:
        for p in procs:
            assert p.stdout.readline().strip() == b"spooling"
        spools = sorted(tmp.glob("up-*.csv"))
        assert len(spools) == 2
        dead, alive = procs
        os.kill(dead.pid, signal.SIGKILL)
        dead.wait(30)
        owner_of = {p: next(s for s in spools if _owner_pid(tmp, s) == p.pid) for p in procs}
        web_app.create_app(settings, engine=stack[1], migrate_db=False)
        assert not owner_of[dead].exists()
        assert owner_of[alive].exists()
        os.kill(alive.pid, signal.SIGKILL)
        alive.wait(30)
        web_app.create_app(settings, engine=stack[1], migrate_db=False)
        assert not list(tmp.glob("up-*"))  # spools and owner files of both gone
    finally:
        for p in procs:
            with contextlib.suppress(ProcessLookupError):
                os.kill(p.pid, signal.SIGKILL)
            p.wait(30)


def _owner_pid(tmp: Path, spool: Path) -> int:
    token = spool.name[len("up-"):].split("-", 1)[0]
    return int((tmp / f"up-{token}.owner").read_text().split()[1])
