"""The should-fix items of issue 14, one test each (in-process; SQLite and PostgreSQL)."""

from __future__ import annotations

import csv
import gzip
import io
import os
import re
import stat
import time

import lb_helpers
import lb_stack
import pytest

lb_stack.require_stack()


def _upload(client, headers, path, *, split="tiny", method="m", **fields):
    with open(path, "rb") as f:
        return client.post("/api/v1/submissions", headers=headers,
                           data={"split": split, "method": method, **fields},
                           files={"file": (path.name, f, "text/csv")})


def _login(client, token):
    page = client.get("/login")
    csrf = re.search(r'name="csrf" value="([^"]+)"', page.text).group(1)
    r = client.post("/login", data={"token": token, "csrf": csrf}, follow_redirects=False)
    assert r.status_code == 303
    return r


def _csrf(client, path="/me"):
    return re.search(r'name="csrf" value="([^"]+)"', client.get(path).text).group(1)


def test_api_docs_are_offline_and_under_the_csp(client):
    # the interactive pages loaded JavaScript from a CDN with no CSP: gone, the OpenAPI
    # document is linked instead
    assert client.get("/docs").status_code == 404
    assert client.get("/redoc").status_code == 404
    assert client.get("/openapi.json").status_code == 200
    home = client.get("/")
    assert 'href="/openapi.json"' in home.text and "cdn" not in home.text.lower()
    assert "script-src 'self'" in home.headers["content-security-policy"]


def test_csv_export_quotes_and_defuses_after_any_delimiter(client, make_team, run_worker,
                                                          bundle, tmp_path):
    from u6d_bench.leaderboard.security import csv_cell

    assert csv_cell("a;=HYPERLINK(1)") == "a;'=HYPERLINK(1)"
    assert csv_cell("x,+1\t-2") == "x,'+1\t'-2"
    assert csv_cell("=1") == "'=1" and csv_cell(-1.5) == "-1.5"
    h, _ = make_team("csv")
    f = lb_helpers.results_csv(bundle, tmp_path / "a.csv")
    assert _upload(client, h, f, method="m;=cmd|' /C calc'!A0").status_code == 202
    run_worker()
    text = client.get("/splits/tiny/leaderboard.csv").text
    rows = list(csv.reader(io.StringIO(text)))
    assert rows[1][3] == "m;'=cmd|' /C calc'!A0"
    for line in text.splitlines():  # every field quoted
        assert line.startswith('"') and line.endswith('"')


def test_bidi_stripped_and_confusable_team_names_refused(client, make_team, bundle,
                                                        tmp_path, stack):
    from u6d_bench.errors import U6DError
    from u6d_bench.leaderboard.storage import repository as repo

    h, _ = make_team("alpha")
    f = lb_helpers.results_csv(bundle, tmp_path / "a.csv")
    r = _upload(client, h, f, method="good\u202egnp.exe", description="x\u2066y\u2069")
    assert r.status_code == 202
    assert r.json()["method"] == "goodgnp.exe" and r.json()["description"] == "xy"
    with stack[2]() as s:
        for twin in ("ALPHA", "\u0430lpha", "al pha", "alpha\u202e", "a\u200blpha"):
            with pytest.raises(U6DError, match="looks like|already exists"):
                repo.create_team(s, twin)
        repo.create_team(s, "beta")  # a different name is fine


def test_long_names_wrap(client):
    css = client.get("/static/style.css").text
    assert "overflow-wrap: anywhere" in css


def test_logout_ends_the_session_server_side(client, make_team):
    _, token = make_team("sess")
    _login(client, token)
    cookie = client.cookies.get("u6d_session")
    assert "sess" in client.get("/me").text
    client.post("/logout", data={"csrf": _csrf(client)}, follow_redirects=False)
    client.cookies.set("u6d_session", cookie)  # a copy of the cookie, replayed
    assert client.get("/me", follow_redirects=False).status_code == 303


def test_revoke_token_and_new_token_revoke_old(tmp_path, bundle_path, db_url):
    from click.testing import CliRunner
    from fastapi.testclient import TestClient

    from u6d_bench.cli.leaderboard import main
    from u6d_bench.leaderboard import app as app_module
    from u6d_bench.leaderboard.config import make_settings

    data = str(tmp_path / "data")
    db = ["--db", db_url] if db_url else []

    def run(*args):
        return CliRunner().invoke(main, [*args, "--data", data, *db], catch_exceptions=False)

    old = run("add-team", "t").output.strip().splitlines()[-1]
    r = run("add-team", "t", "--new-token")
    assert r.exit_code == 0 and "revoked 1 old token" in r.output
    new = r.output.strip().splitlines()[-1]
    app = app_module.create_app(make_settings(data, db_url, secret=b"s"))
    with TestClient(app) as c:
        def me(tok):
            return c.get("/api/v1/me", headers={"Authorization": f"Bearer {tok}"}).status_code

        assert me(old) == 401 and me(new) == 200
        _login(c, new)
        assert run("revoke-token", "t").exit_code == 0
        assert me(new) == 401
        assert c.get("/me", follow_redirects=False).status_code == 303  # session ended
    assert run("revoke-token", "t").exit_code != 0  # nothing left to revoke


def test_empty_and_header_only_refused_by_server(client, make_team, tmp_path):
    from u6d_bench.results import validate_file

    h, _ = make_team("empty")
    for name, body in (("empty.csv", b""), ("head.csv", b"scene_id,im_id,obj_id,score,R,t,time\n")):
        f = tmp_path / name
        f.write_bytes(body)
        assert validate_file(f).ok  # locally a warning
        r = _upload(client, h, f)
        assert r.status_code == 422 and "no estimates" in r.json()["detail"]


def test_byte_variants_of_the_same_rows_are_one_submission(client, make_team, bundle,
                                                          tmp_path):
    h, _ = make_team("variants")
    f = lb_helpers.results_csv(bundle, tmp_path / "a.csv")
    first = _upload(client, h, f).json()
    raw = f.read_bytes()
    variants = {
        "crlf.csv": raw.replace(b"\n", b"\r\n"),
        "bom.csv": b"\xef\xbb\xbf" + raw,
        "nohead.csv": raw.split(b"\n", 1)[1],
        "nested.csv.gz": gzip.compress(gzip.compress(raw)),
        "spaces.csv": raw.replace(b" ", b"  "),
    }
    for name, data in variants.items():
        g = tmp_path / name
        g.write_bytes(data)
        r = _upload(client, h, g)
        assert r.status_code == 200, (name, r.text)
        assert r.json()["id"] == first["id"] and r.json()["duplicate"], name


def test_replaced_bundle_scores_not_ranked_with_new(client, make_team, run_worker, bundle,
                                                   tmp_path, stack, settings):
    from u6d_bench.leaderboard.storage import repository as repo

    h, _ = make_team("old")
    sid = _upload(client, h, lb_helpers.results_csv(bundle, tmp_path / "a.csv")).json()["id"]
    run_worker()
    assert [e["id"] for e in client.get("/api/v1/splits/tiny/leaderboard").json()["entries"]] \
        == [sid]
    other = lb_helpers.make_bundle(tmp_path / "other.u6d", seed=5)
    with stack[2]() as s:
        repo.add_split(s, settings.bundle_dir, other, name="tiny", replace=True)
        s.commit()
    assert client.get("/api/v1/splits/tiny/leaderboard").json()["entries"] == []
    doc = client.get(f"/api/v1/submissions/{sid}").json()
    assert doc["old_bundle"] and doc["rank"] is None
    assert 'id="old-bundle"' in client.get(f"/submissions/{sid}").text


def test_status_does_not_count_private(client, make_team, bundle, tmp_path):
    h, _ = make_team("priv")
    f = lb_helpers.results_csv(bundle, tmp_path / "a.csv")
    assert _upload(client, h, f, public="false").status_code == 202
    assert sum(client.get("/api/v1/status").json()["submissions"].values()) == 0
    g = lb_helpers.results_csv(bundle, tmp_path / "b.csv", noise_mm=3.0)
    assert _upload(client, h, g).status_code == 202
    assert sum(client.get("/api/v1/status").json()["submissions"].values()) == 1


def test_crashed_spool_files_removed_at_start(settings, stack):
    from u6d_bench.leaderboard import app as app_module

    settings.tmp_dir.mkdir(parents=True, exist_ok=True)
    crashed = settings.tmp_dir / "tmpcrashed.csv"
    crashed.write_bytes(b"half an upload")
    old = time.time() - 2 * settings.upload_timeout_s - 120
    os.utime(crashed, (old, old))
    live = settings.tmp_dir / "tmplive.csv"  # another process's upload in flight
    live.write_bytes(b"x")
    app_module.create_app(settings, engine=stack[1], migrate_db=False)
    assert not crashed.exists() and live.exists()


def test_files_are_private(settings, client, make_team, bundle, tmp_path):
    h, _ = make_team("modes")
    r = _upload(client, h, lb_helpers.results_csv(bundle, tmp_path / "a.csv"))
    assert r.status_code == 202

    def mode(p):
        return stat.S_IMODE(os.stat(p).st_mode)

    assert mode(settings.data_dir) == 0o700
    for sub in ("submissions", "bundles", "tmp"):
        assert mode(settings.data_dir / sub) == 0o700
    for b in settings.bundle_dir.glob("*.u6d"):
        assert mode(b) == 0o600
    sha = r.json()["sha256"]
    assert mode(settings.blob_dir / "sha256" / sha[:2] / f"{sha}.csv") == 0o600
    if settings.db_url is None:
        assert mode(settings.data_dir / "leaderboard.sqlite") == 0o600


def test_public_ids_are_not_sequential(client, make_team, bundle, tmp_path):
    h, _ = make_team("ids")
    ids = []
    for k in range(4):
        f = lb_helpers.results_csv(bundle, tmp_path / f"{k}.csv", noise_mm=float(k + 1))
        r = _upload(client, h, f)
        assert r.status_code == 202
        ids.append(r.json()["id"])
    # sequential ids would tell anyone how many (private) submissions were made in between
    assert sorted(ids) != list(range(min(ids), min(ids) + 4))
    assert all(1 <= i < 2**31 for i in ids)
    mine = [s["id"] for s in client.get("/api/v1/submissions", headers=h).json()]
    assert mine == ids[::-1]  # still listed newest first
