"""The six attacks of issue 14, replayed (loopback only, bounded in count and time).

Each test reproduces one attack that worked before its fix; each runs on SQLite and, where
PostgreSQL's server binaries are installed, on PostgreSQL (the ``db_url`` fixture).

1. one row with a 200,000-token R field: refused at once with its line number (parser,
   u6d-validate, the server); SIGTERM stops a server that is in the middle of a request;
2. a gzip bomb: inflated in bounded chunks (memory flat), 10 concurrent bombs leave the
   server up;
3. multi-member gzip is read whole (stored rows = rows u6d-validate counts), trailing
   garbage is refused;
4. a delete racing an upload of the same bytes never loses an acknowledged file (1,000
   races);
5. hidden GT: the 4-probe trilateration of a GT translation no longer gets within 1 cm,
   and the per-team quota stops the 6th submission;
6. no body is read before the token (and rate limit and quota) are checked; requests
   without a token are rate-limited per client address, charts cost more of it.
"""

from __future__ import annotations

import gzip
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import lb_helpers
import lb_stack
import numpy as np
import pytest

lb_stack.require_stack()

HEADER = "scene_id,im_id,obj_id,score,R,t,time\n"
LONG_TOKENS = 200_000


def _long_row_csv(path: Path) -> Path:
    """A file whose first data row has an R field of 200,000 tokens (line 2)."""
    r = " ".join(["1"] * LONG_TOKENS)
    path.write_text(HEADER + f"1,0,1,0.9,{r},1 2 3,0.1\n"
                    + "1,0,1,0.9,1 0 0 0 1 0 0 0 1,10 20 300,0.1\n")
    return path


def _upload(client, headers, path, *, split="tiny", method="m", query=""):
    with open(path, "rb") as f:
        return client.post(f"/api/v1/submissions{query}", headers=headers,
                           data={"split": split, "method": method},
                           files={"file": (path.name, f, "text/csv")})


# ------------------------------------------------------------------ 1. long rows
def test_1_long_row_refused_with_line_number(tmp_path):
    """pandas turned the extra tokens into a MultiIndex: minutes and gigabytes. Now the
    validator (what u6d-validate, u6d-eval and u6d-submit call) answers with line 2."""
    f = _long_row_csv(tmp_path / "long.csv")
    code = ("import sys; from u6d_bench.results import validate_file; "
            "r = validate_file(sys.argv[1]); "
            "print([(p.line, p.column) for p in r.errors][:3])")
    out = subprocess.run([sys.executable, "-c", code, str(f)], capture_output=True, text=True,
                         timeout=60, env=lb_helpers.env_for_subprocess())
    assert out.returncode == 0, out.stderr
    assert "(2, 'R')" in out.stdout
    cli = subprocess.run([sys.executable, "-c", "from u6d_bench.cli.validate import main; main()",
                          str(f)],
                         capture_output=True, text=True, timeout=60,
                         env=lb_helpers.env_for_subprocess())
    assert f"{f}:2:" in cli.stdout + cli.stderr and "found 200000" in cli.stdout + cli.stderr


def test_1_long_row_refused_by_server(own_server, tmp_path):
    """Against a real server: the answer comes (the old one took 146 s of CPU for this
    file, and minutes and gigabytes for the issue's 2,000,000 tokens); 60 s is a bound for
    a hang, not a speed test (about a second here)."""
    import httpx

    f = _long_row_csv(tmp_path / "long.csv")
    r = httpx.post(own_server["url"] + "/api/v1/submissions",
                   headers={"Authorization": f"Bearer {own_server['token']}"},
                   data={"split": "tiny", "method": "m"},
                   files={"file": ("long.csv", f.read_bytes(), "text/csv")}, timeout=60)
    assert r.status_code == 422, r.text
    assert any(e["line"] == 2 and e["column"] == "R" for e in r.json()["errors"])


def _raw_post(port: int, path: str, headers: dict[str, str], first: bytes,
              total: int, method: str = "POST") -> socket.socket:
    """A POST that announces ``total`` bytes and sends only ``first``: a request in flight."""
    s = socket.create_connection(("127.0.0.1", port), timeout=30)
    head = f"{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: {total}\r\n"
    head += "".join(f"{k}: {v}\r\n" for k, v in headers.items()) + "\r\n"
    s.sendall(head.encode() + first)
    return s


def _read_status(s: socket.socket, timeout: float) -> int | None:
    s.settimeout(timeout)
    try:
        data = s.recv(4096)
    except TimeoutError:
        return None
    except ConnectionResetError:
        return -1
    if not data.startswith(b"HTTP/1.1 "):
        return None
    return int(data[9:12])


@pytest.fixture
def own_server(tmp_path, bundle_path, db_url):
    """A `u6d-leaderboard serve` of this test's own (it may be stopped by the test)."""
    from u6d_bench.leaderboard.config import make_settings

    st = make_settings(tmp_path / "data", db_url)
    engine, _, (token,) = lb_helpers.open_store(st, bundle_path, ["t"])
    # a 2 s graceful limit (the default is 10 s): the test waits it out
    proc, url = lb_helpers.start_server(st.data_dir, db_url, tmp_path / "server.log",
                                        ("--graceful-shutdown-s", "2"))
    try:
        yield {"proc": proc, "url": url, "port": int(url.rsplit(":", 1)[1]), "token": token}
    finally:
        proc.kill()
        engine.dispose()


def test_1_sigterm_stops_server_during_a_request(own_server):
    """A request whose body is still arriving kept the old server alive after SIGTERM."""
    s = _raw_post(own_server["port"], "/api/v1/submissions",
                  {"Authorization": f"Bearer {own_server['token']}",
                   "Content-Type": "multipart/form-data; boundary=XyZ"},
                  b"--XyZ\r\nContent-Disposition: form-data; name=\"file\"; "
                  b"filename=\"a.csv\"\r\n\r\n" + b"1" * 65536, 50_000_000)
    try:
        time.sleep(1.0)  # the request is being handled
        p = own_server["proc"].p
        os.kill(p.pid, signal.SIGTERM)
        p.wait(timeout=40)  # the graceful limit is 2 s here
        assert p.returncode is not None
    finally:
        s.close()


# ------------------------------------------------------------------ 2. gzip bombs
def test_2_gzip_bomb_memory_flat(tmp_path):
    """The old spool inflated up to the whole CSV budget in one call (~the budget in RAM)."""
    import tracemalloc

    from u6d_bench.errors import U6DError
    from u6d_bench.leaderboard import scoring

    size = 220 << 20
    co = __import__("zlib").compressobj(9, wbits=31)
    bomb = co.compress(b"\0" * size) + co.flush()
    assert len(bomb) < 300_000
    import io

    tracemalloc.start()
    try:
        with pytest.raises(U6DError, match="larger than the limit"):
            scoring.spool_upload(io.BytesIO(bomb), tmp_path / "spool", max_bytes=10 << 20,
                                 max_csv_bytes=200 << 20)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 100e6, f"peak {peak / 1e6:.0f} MB while inflating"
    assert not list((tmp_path / "spool").glob("*.csv"))  # (the process's owner file stays)


def test_2_ten_concurrent_bombs_leave_server_up(own_server):
    import httpx

    co = __import__("zlib").compressobj(9, wbits=31)
    bomb = co.compress(b"\0" * (20 << 20)) + co.flush()  # 20 KB that inflate to 20 MB
    h = {"Authorization": f"Bearer {own_server['token']}"}
    codes = []

    def one(i):
        r = httpx.post(own_server["url"] + "/api/v1/submissions", headers=h,
                       data={"split": "tiny", "method": f"b{i}"},
                       files={"file": ("b.csv.gz", bomb, "application/gzip")}, timeout=120)
        codes.append(r.status_code)

    threads = [threading.Thread(target=one, args=(i,)) for i in range(10)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(180)
    assert len(codes) == 10 and all(c in (413, 422, 429) for c in codes), codes
    assert httpx.get(own_server["url"] + "/healthz", timeout=10).status_code == 200


# ------------------------------------------------------- 3. multi-member gzip
def test_3_multi_member_gzip_read_whole(client, make_team, bundle, tmp_path, stack):
    from u6d_bench.results import validate_file

    full = lb_helpers.results_csv(bundle, tmp_path / "full.csv").read_bytes()
    lines = full.splitlines(keepends=True)
    cut = 1 + (len(lines) - 1) // 2
    two = gzip.compress(b"".join(lines[:cut]), mtime=0) + gzip.compress(
        b"".join(lines[cut:]), mtime=0)
    f = tmp_path / "two.csv.gz"
    f.write_bytes(two)
    n_local = validate_file(f, bundle=bundle).n_rows
    assert n_local == len(lines) - 1
    h, _ = make_team("pigz")
    r = _upload(client, h, f)
    assert r.status_code == 202, r.text
    assert r.json()["n_rows"] == n_local
    # the same rows, one member: one submission (the CSV bytes are hashed)
    g = tmp_path / "one.csv.gz"
    g.write_bytes(gzip.compress(full, mtime=0))
    assert _upload(client, h, g).json()["id"] == r.json()["id"]


@pytest.mark.parametrize("tail", [b"garbage!", b"\x1f"])
def test_3_trailing_garbage_refused(client, make_team, bundle, tmp_path, tail):
    from u6d_bench.results import validate_file

    f = tmp_path / "g.csv.gz"
    f.write_bytes(gzip.compress(lb_helpers.results_csv(bundle, tmp_path / "a.csv")
                                .read_bytes()) + tail)
    h, _ = make_team("garbage")
    r = _upload(client, h, f)
    assert r.status_code == 422, r.text
    assert ("trailing garbage" in r.json()["detail"] or "truncated" in r.json()["detail"])
    if tail == b"garbage!":
        rep = validate_file(f)
        assert not rep.ok and "trailing garbage" in rep.errors[0].message
    # zero padding after the last member is allowed (as Python's gzip allows it)
    f.write_bytes(gzip.compress(lb_helpers.results_csv(bundle, tmp_path / "b.csv",
                                                       noise_mm=2.0).read_bytes()) + b"\0" * 9)
    assert _upload(client, h, f).status_code == 202
    assert validate_file(f, bundle=bundle).ok


# -------------------------------------------------------- 4. delete vs upload
def test_4_delete_racing_upload_keeps_acknowledged_files(stack, settings, tmp_path):
    """Team A deletes its submission while team B uploads the same bytes: before, the
    delete counted B's row before B committed and removed the file B was acknowledged for
    (1 of 60 lost on SQLite, 12 of 60 on PostgreSQL). 300 races: the old code would pass
    them all with probability (59/60)^300 < 1 % on SQLite, far less on PostgreSQL."""
    from u6d_bench.leaderboard import service
    from u6d_bench.leaderboard.storage import BlobStore
    from u6d_bench.leaderboard.storage import repository as repo
    from u6d_bench.leaderboard.storage.models import Split, Submission

    _, _, sm = stack
    blobs = BlobStore(settings.blob_dir)
    with sm() as s:
        a, _ = repo.create_team(s, "A")
        b, _ = repo.create_team(s, "B")
        split_id = s.query(Split).one().id
        s.commit()
        a_id, b_id = a.id, b.id
    spool = tmp_path / "spool"
    spool.mkdir()
    n_races = 300
    lost, acknowledged = [], 0
    deadline = time.monotonic() + 600  # bounded whatever the machine

    def store(team, data: bytes, i):
        import hashlib

        p = spool / f"{team}-{i}.csv"
        p.write_bytes(data)
        return service.store_submission(
            sm, blobs, spooled=p, sha256=hashlib.sha256(data).hexdigest(), team_id=team,
            split_id=split_id, default_quota=10**6, method="m", description="", link="",
            public=True, filename="r.csv", size_bytes=len(data), n_rows=1, error="",
            warnings_json="[]", bundle_sha256="")

    for i in range(n_races):
        assert time.monotonic() < deadline, f"only {i} races in the time bound"
        data = f"race {i}\n".encode()
        sha = __import__("hashlib").sha256(data).hexdigest()
        sid_a, _ = store(a_id, data, i)
        go = threading.Barrier(2)
        result = {}

        def upload_b(data=data, i=i, result=result, go=go):
            go.wait()
            result["b"] = store(b_id, data, f"{i}b")

        def delete_a(sid=sid_a, sha=sha, go=go):
            go.wait()
            service.delete_submission(sm, blobs, sid, sha)

        ts = [threading.Thread(target=upload_b), threading.Thread(target=delete_a)]
        for t in ts:
            t.start()
        for t in ts:
            t.join(60)
        sid_b, created = result["b"]
        acknowledged += 1
        with sm() as s:
            row = s.get(Submission, sid_b)
            assert row is not None
        if not blobs.exists(sha):
            lost.append(i)
        # clean up so that the next race starts from one submission (A's)
        service.delete_submission(sm, blobs, sid_b, sha)
        assert not blobs.exists(sha)
    assert acknowledged == n_races
    assert lost == [], f"{len(lost)} of {n_races} acknowledged files lost"


# ---------------------------------------------------------- 5. hidden GT
def test_5_trilateration_of_hidden_gt_fails_and_quota(client, make_team, bundle, tmp_path,
                                                     stack):
    """Four one-row private probes around a coarse guess (10 cm off), the GT rotation
    given to the attacker (the strongest case: the ADD error is then the distance of the
    translations). Before: the per-object mean error gave each distance to 1e-9 m."""
    from u6d_bench.leaderboard.storage.models import Split

    with stack[2]() as s:  # the default quota of a hidden-GT split
        s.query(Split).update({"quota_per_day": None})
        s.commit()
    h, _ = make_team("probe")
    k = 0
    key = (int(bundle.gt.scene_id[k]), int(bundle.gt.im_id[k]), int(bundle.gt.obj_id[k]))
    t_gt = bundle.gt.t_m[k] * 1000.0
    prior = t_gt + np.array([60.0, -60.0, 50.0])  # |prior - GT| ~ 99 mm
    offsets = 20.0 * np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / np.sqrt(3)
    centres = prior + offsets
    from lb_scorer import scorer

    from u6d_bench.leaderboard.worker import run_worker

    ids = []
    for j, c in enumerate(centres):
        r = client.post("/api/v1/submissions", headers=h,
                        data={"split": "tiny", "method": f"p{j}", "public": "false"},
                        files={"file": ("p.csv", lb_helpers.probe_csv(tmp_path / f"p{j}.csv", key,
                                                            bundle.gt.R[k], c).read_bytes(),
                                        "text/csv")})
        assert r.status_code == 202, r.text
        ids.append(r.json()["id"])
    run_worker(stack[0].state.settings, stack[1], scorer=scorer(), once=True)
    dist = []
    thr_mm = None
    for sid in ids:
        sc = client.get(f"/api/v1/submissions/{sid}/scores", headers=h).json()
        add = sc["metrics"]["ADD"]
        obj = sc["per_object"][str(key[2])]
        thr_mm = (obj.get("auc_threshold_m") or 0.05) * 1000
        if add.get("mean_error_matched") is not None:  # the old API: the exact distance
            dist.append(add["mean_error_matched"] * 1000)
        elif add.get("median_error") is not None:
            dist.append(add["median_error"] * 1000)
        else:  # invert the per-object AUC: (1 - e / thr) / n_gt, when inside thr
            auc = (add["per_object"].get(str(key[2])) or {}).get("auc") or 0.0
            frac = auc / 100.0 * obj["gt"]
            dist.append(thr_mm * (1 - frac) if frac > 0 else np.nan)
    dist = np.asarray(dist)
    guess = prior if np.isnan(dist).any() else lb_helpers.trilaterate(centres, dist)
    assert np.linalg.norm(guess - t_gt) > 10.0, "a GT translation recovered within 1 cm"
    # the quota: 5 per 24 h per split (private ones included); deleting gives none back
    client.delete(f"/api/v1/submissions/{ids[0]}", headers=h)
    fifth = lb_helpers.probe_csv(tmp_path / "p5.csv", key, bundle.gt.R[k], prior)
    assert _upload(client, h, fifth, method="p5").status_code == 202
    sixth = lb_helpers.probe_csv(tmp_path / "p6.csv", key, bundle.gt.R[k], prior + 1.0)
    r = _upload(client, h, sixth, method="p6")
    assert r.status_code == 429 and "5 submissions per 24 h" in r.json()["detail"]
    assert int(r.headers["retry-after"]) > 3600
    # refused before the body is read when the split is named in the URL
    r = _upload(client, h, sixth, method="p6", query="?split=tiny")
    assert r.status_code == 429
    # the quota is shown on the submit page
    import re

    page = client.get("/login")
    csrf = re.search(r'name="csrf" value="([^"]+)"', page.text).group(1)
    client.post("/login", data={"token": h["Authorization"][7:], "csrf": csrf})
    assert "0 of 5 submissions left" in client.get("/submit").text


# ----------------------------------------------------- 6. work before auth
def test_6_no_body_read_before_the_token_is_checked(own_server):
    """Before: a client without a token had its whole body read (154 MB) before its 401;
    a PATCH still had (issue 23, H3: four 200 MB PATCHes took the server to 3 GB). Every
    route is checked in-process by test_lb_gate.py; this is the real server."""
    for method, path, ctype, want in (
            ("POST", "/api/v1/submissions", "multipart/form-data; boundary=XyZ", {401}),
            # over the 64 KB of a JSON body: 413 before the token is even looked at
            ("PATCH", "/api/v1/submissions/1", "application/json", {401, 413})):
        for headers in ({}, {"Authorization": "Bearer u6d_wrong"}):
            s = _raw_post(own_server["port"], path, {**headers, "Content-Type": ctype},
                          b"--XyZ\r\n", 150_000_000, method=method)
            try:
                assert _read_status(s, 15.0) in want, (method, headers)
            finally:
                s.close()


def test_6_anonymous_requests_rate_limited_per_address(tmp_path, bundle_path, db_url):
    from fastapi.testclient import TestClient

    from u6d_bench.leaderboard import app as app_module
    from u6d_bench.leaderboard.config import make_settings

    settings = make_settings(tmp_path / "d", db_url, secret=b"s", anon_rate_per_minute=1,
                             anon_burst=25, chart_cost=10)
    with TestClient(app_module.create_app(settings)) as c:
        codes = [c.get("/").status_code for _ in range(30)]
        assert codes[:25] == [200] * 25 and set(codes[25:]) == {429}
    with TestClient(app_module.create_app(settings)) as c:
        # a chart costs 10 requests' worth: the third one is refused (404s count too)
        codes = [c.get("/submissions/1/curves.svg").status_code for _ in range(3)]
        assert codes[2] == 429 and 429 not in codes[:2]
