"""The JSON API and the pages, in-process, on SQLite and on a real PostgreSQL server."""

from __future__ import annotations

import csv
import gzip
import hashlib
import io
import json
import re

import lb_helpers
import lb_stack
import numpy as np
import pytest

lb_stack.require_stack()


def upload(client, headers, path, *, split="tiny", method="m", **fields):
    with open(path, "rb") as f:
        return client.post(
            "/api/v1/submissions", headers=headers,
            data={"split": split, "method": method, **fields},
            files={"file": (path.name, f, "text/csv")},
        )


def test_submit_score_rank(client, make_team, run_worker, bundle, tmp_path, settings, stack):
    h, _ = make_team("alpha")
    good = lb_helpers.results_csv(bundle, tmp_path / "good.csv", noise_mm=1.0)
    bad = lb_helpers.results_csv(bundle, tmp_path / "worse.csv", noise_mm=15.0, seed=1)
    r1 = upload(client, h, good, method="precise")
    assert r1.status_code == 202, r1.text
    s1 = r1.json()
    assert s1["status"] == "queued" and s1["own"] and not s1["duplicate"]
    assert s1["sha256"] == hashlib.sha256(good.read_bytes()).hexdigest()
    # stored content-addressed before the request returned
    stored = settings.blob_dir / "sha256" / s1["sha256"][:2] / f"{s1['sha256']}.csv"
    assert stored.read_bytes() == good.read_bytes()
    r2 = upload(client, h, bad, method="sloppy")
    assert r2.status_code == 202
    assert client.get("/api/v1/splits/tiny/leaderboard").json()["entries"] == []

    assert run_worker() == 2
    a = client.get(f"/api/v1/submissions/{s1['id']}").json()
    b = client.get(f"/api/v1/submissions/{r2.json()['id']}").json()
    assert a["status"] == b["status"] == "scored"
    assert a["scores"]["iadd"] is not None and 0 <= a["scores"]["iadd"] <= 100
    assert a["scores"]["iadd"] > b["scores"]["iadd"]
    board = client.get("/api/v1/splits/tiny/leaderboard").json()["entries"]
    assert [e["method"] for e in board] == ["precise", "sloppy"]
    assert [e["rank"] for e in board] == [1, 2]
    # sortable: ascending IADD puts the worse first; ADD-S sort works too
    asc = client.get("/api/v1/splits/tiny/leaderboard?sort=iadd&order=asc").json()
    assert [e["method"] for e in asc["entries"]] == ["sloppy", "precise"]
    assert client.get("/api/v1/splits/tiny/leaderboard?sort=adds").status_code == 200
    assert client.get("/api/v1/splits/tiny/leaderboard?sort=nope").status_code == 422
    # the stored scores are exactly what `u6d-eval --ci` computes (server paths replaced by
    # names; the bootstrap with the CLI's default resamples and seed)
    from u6d_bench.evaluation.bootstrap import confidence_intervals, resample_images
    from u6d_bench.evaluation.evaluate import evaluate_file
    from u6d_bench.evaluation.report import plain_json
    from u6d_bench.leaderboard.scoring import coarsen, redact
    from u6d_bench.leaderboard.storage.models import Split

    full = client.get(f"/api/v1/submissions/{s1['id']}/scores").json()
    ev = evaluate_file(stored, bundle)
    ev.scores["confidence_intervals"] = confidence_intervals(
        ev, resample_images(bundle.gt.scene_id, bundle.gt.im_id, 1000, 0))
    expected = plain_json(redact(ev.scores, "good.csv"))
    # the split's GT is hidden (the default): AUCs rounded, counts, no errors
    assert full == coarsen(expected) and "median_error" not in json.dumps(full)
    with stack[2]() as s:  # a split whose GT is public shows u6d-eval's numbers unchanged
        s.query(Split).update({"gt_hidden": False})
        s.commit()
    full = client.get(f"/api/v1/submissions/{s1['id']}/scores").json()
    assert full == expected
    assert full["results"]["path"] == "good.csv" and str(settings.data_dir) not in json.dumps(full)
    # `a` was read while the GT was hidden: rounded to 0.01
    assert a["scores"]["iadd"] == round(full["metrics"]["IADD"]["auc_pooled"], 2)
    assert a["scores"]["adds"] == round(full["metrics"]["ADD-S"]["auc_pooled"], 2)
    # HTML pages
    page = client.get("/splits/tiny").text
    assert page.index("precise") < page.index("sloppy")
    sub = client.get(f"/submissions/{s1['id']}").text
    assert "Per object" in sub and "cylinder" in sub and "box" in sub
    svg = client.get(f"/submissions/{s1['id']}/curves.svg")
    assert svg.status_code == 200 and svg.headers["content-type"].startswith("image/svg+xml")
    assert b"<svg" in svg.content and b"<script" not in svg.content
    png = client.get(f"/submissions/{s1['id']}/per_object.png")
    assert png.content[:8] == b"\x89PNG\r\n\x1a\n"
    cmp_ = client.get(f"/api/v1/compare?a={s1['id']}&b={b['id']}").json()
    assert cmp_["metrics"]["iadd"]["diff"] == pytest.approx(
        b["scores"]["iadd"] - a["scores"]["iadd"], abs=0.011)
    assert {r["obj_id"] for r in cmp_["per_object"]} == {1, 2}
    cp = client.get(f"/compare?a={s1['id']}&b={b['id']}")
    assert cp.status_code == 200 and "precise" in cp.text and "sloppy" in cp.text
    assert client.get(f"/compare/curves.svg?a={s1['id']}&b={b['id']}").status_code == 200


def test_duplicates_and_gzip(client, make_team, run_worker, bundle, tmp_path):
    h, _ = make_team("alpha")
    h2, _ = make_team("beta")
    plain = lb_helpers.results_csv(bundle, tmp_path / "r.csv", noise_mm=2.0)
    gz = lb_helpers.results_csv(bundle, tmp_path / "r.csv.gz", noise_mm=2.0, gz=True)
    first = upload(client, h, plain)
    assert first.status_code == 202
    again = upload(client, h, plain, method="renamed")
    assert again.status_code == 200 and again.json()["duplicate"]
    assert again.json()["id"] == first.json()["id"]
    # the same CSV gzipped is the same content
    zipped = upload(client, h, gz)
    assert zipped.status_code == 200 and zipped.json()["id"] == first.json()["id"]
    # another team's identical file is its own submission
    other = upload(client, h2, plain)
    assert other.status_code == 202 and other.json()["id"] != first.json()["id"]
    assert run_worker() == 2


def test_invalid_file_rejected_with_lines(client, make_team, bundle, tmp_path, settings):
    h, _ = make_team("alpha")
    p = lb_helpers.results_csv(bundle, tmp_path / "bad.csv", noise_mm=1.0)
    lines = p.read_text().splitlines()
    lines[3] = lines[3].replace("0.9,", "nan,", 1)
    p.write_text("\n".join(lines) + "\n")
    r = upload(client, h, p)
    assert r.status_code == 422
    doc = r.json()
    assert doc["errors"] and any(e["line"] == 4 for e in doc["errors"])
    assert str(settings.data_dir) not in r.text
    assert client.get("/api/v1/submissions", headers=h).json() == []
    assert not list((settings.blob_dir).rglob("*.csv"))
    assert not list(settings.tmp_dir.iterdir())  # the spool file is gone too
    # garbage, truncated gzip, unknown split, bad link
    (tmp_path / "junk.csv").write_bytes(b"\x00\xff garbage")
    assert upload(client, h, tmp_path / "junk.csv").status_code == 422
    gz = lb_helpers.results_csv(bundle, tmp_path / "t.csv.gz", gz=True)
    gz.write_bytes(gz.read_bytes()[:-12])
    r = upload(client, h, gz)
    assert r.status_code == 422 and "truncated" in r.json()["detail"]
    ok = lb_helpers.results_csv(bundle, tmp_path / "ok.csv")
    assert upload(client, h, ok, split="nosuch").status_code == 404
    r = upload(client, h, ok, link="javascript:alert(1)")
    assert r.status_code == 422 and "http" in r.json()["detail"]


def test_auth_and_privacy(client, make_team, run_worker, bundle, tmp_path, settings):
    ha, _ = make_team("alpha")
    hb, _ = make_team("beta")
    f = lb_helpers.results_csv(bundle, tmp_path / "a.csv", noise_mm=3.0)
    assert upload(client, {}, f).status_code == 401
    assert upload(client, {"Authorization": "Bearer u6d_wrong"}, f).status_code == 401
    priv = upload(client, ha, f, method="secret-method", public="false").json()
    pub = upload(client, ha, lb_helpers.results_csv(bundle, tmp_path / "b.csv", noise_mm=4.0),
                 method="open-method").json()
    run_worker()
    pid, qid = priv["id"], pub["id"]
    # another team: a private submission does not exist for it, on every route
    for url in (f"/api/v1/submissions/{pid}", f"/api/v1/submissions/{pid}/scores",
                f"/submissions/{pid}", f"/submissions/{pid}/curves.svg",
                f"/api/v1/compare?a={pid}&b={qid}", f"/compare?a={qid}&b={pid}"):
        assert client.get(url, headers=hb).status_code == 404, url
        assert client.get(url).status_code == 404, url
    assert client.delete(f"/api/v1/submissions/{pid}", headers=hb).status_code == 404
    assert client.patch(f"/api/v1/submissions/{pid}", headers=hb,
                        json={"public": True}).status_code == 404
    # a public one can be read but not changed or deleted by others
    assert client.get(f"/api/v1/submissions/{qid}", headers=hb).status_code == 200
    assert client.delete(f"/api/v1/submissions/{qid}", headers=hb).status_code == 403
    assert client.patch(f"/api/v1/submissions/{qid}", headers=hb,
                        json={"public": False}).status_code == 403
    # leaderboard: private only for its owner, without a public rank
    names = [e["method"] for e in client.get("/api/v1/splits/tiny/leaderboard").json()["entries"]]
    assert names == ["open-method"]
    own = client.get("/api/v1/splits/tiny/leaderboard", headers=ha).json()["entries"]
    assert {e["method"]: e["rank"] for e in own} == {"open-method": 1, "secret-method": None}
    assert "secret-method" not in client.get("/splits/tiny").text
    assert "secret-method" not in client.get("/splits/tiny/leaderboard.csv").text
    # the owner flips it public, then deletes it (its stored file goes too)
    assert client.patch(f"/api/v1/submissions/{pid}", headers=ha,
                        json={"public": True}).json()["public"] is True
    assert client.get(f"/api/v1/submissions/{pid}").status_code == 200
    blob = settings.blob_dir / "sha256" / priv["sha256"][:2] / f"{priv['sha256']}.csv"
    assert blob.exists()
    assert client.delete(f"/api/v1/submissions/{pid}", headers=ha).status_code == 204
    assert client.get(f"/api/v1/submissions/{pid}", headers=ha).status_code == 404
    assert not blob.exists()
    assert [s["id"] for s in client.get("/api/v1/submissions", headers=ha).json()] == [qid]


def test_gt_never_served(client, make_team, run_worker, bundle, bundle_path, tmp_path, stack):
    """Crawl every GET route (API, pages, charts, OpenAPI) and look for the GT."""
    h, _ = make_team("alpha")
    f = lb_helpers.results_csv(bundle, tmp_path / "a.csv", noise_mm=5.0)
    sid = upload(client, h, f).json()["id"]
    sid2 = upload(client, h, lb_helpers.results_csv(bundle, tmp_path / "b.csv", noise_mm=6.0,
                                                    seed=3)).json()["id"]
    run_worker()
    values = {"split": "tiny", "sub_id": str(sid), "fmt": "svg"}
    bodies = []
    for route in stack[0].routes:
        methods = getattr(route, "methods", set()) or set()
        if "GET" not in methods:
            continue
        path = route.path
        if path.startswith("/static"):
            continue
        url = re.sub(r"{(\w+)}", lambda m: values.get(m.group(1), "1"), path)
        url += f"?a={sid}&b={sid2}" if "compare" in path else ""
        for headers in ({}, h):
            r = client.get(url, headers=headers)
            assert r.status_code < 500, url
            bodies.append(r.content)
    bundle_bytes = bundle_path.read_bytes()
    # GT translations as the result CSV would write them (mm) and as metres
    needles = [f"{v:.4f}".encode() for v in (bundle.gt.t_m * 1000).ravel()]
    needles += [f"{v:.6f}".encode() for v in bundle.gt.R.ravel() if abs(v) > 0.01]
    for body in bodies:
        assert bundle_bytes[:64] not in body
        assert b"gt/R.npy" not in body and b"t_m" not in body
        hits = [n for n in needles if n in body]
        assert not hits, hits[:3]
    # nor by walking out of the static folder or guessing file names
    for url in ("/static/../bundles", "/static/%2e%2e/leaderboard.sqlite",
                f"/bundles/{bundle.sha256}.u6d", "/static/../secret.key",
                f"/submissions/sha256/{bundle.sha256[:2]}"):
        r = client.get(url)
        assert r.status_code in (404, 405, 422), url
        assert bundle_bytes[:64] not in r.content


def test_html_escaping_csv_injection_and_link(client, make_team, run_worker, bundle,
                                              tmp_path):
    h, _ = make_team("<b>team</b>")
    evil = '<script>alert("x")</script>'
    f = lb_helpers.results_csv(bundle, tmp_path / "a.csv", noise_mm=2.0)
    sid = upload(client, h, f, method="=HYPERLINK(\"http://evil\")" + evil,
                 description=evil, link="https://example.org/p?x=1&y=2").json()
    assert sid.get("id"), sid
    run_worker()
    for url in ("/splits/tiny", f"/submissions/{sid['id']}"):
        text = client.get(url).text
        assert evil not in text and "&lt;script&gt;" in text
        assert "<b>team</b>" not in text
    sub_page = client.get(f"/submissions/{sid['id']}")
    assert "script-src 'self'" in sub_page.headers["content-security-policy"]
    rows = list(csv.reader(io.StringIO(client.get("/splits/tiny/leaderboard.csv").text)))
    assert rows[1][3].startswith("'=HYPERLINK")
    from u6d_bench.leaderboard.security import csv_cell

    assert [csv_cell(v) for v in ("@x", "+1", "-2", "\tx", "ok", -2.5, 3)] == [
        "'@x", "'+1", "'-2", "'\tx", "ok", "-2.5", "3"]
    page = client.get(f"/submissions/{sid['id']}").text
    assert 'href="https://example.org/p?x=1&amp;y=2"' in page
    svg = client.get(f"/submissions/{sid['id']}/curves.svg").content
    assert b"<script" not in svg


def test_size_limit(tmp_path, bundle_path, bundle, db_url):
    from fastapi.testclient import TestClient

    from u6d_bench.leaderboard import app as app_module
    from u6d_bench.leaderboard.config import make_settings
    from u6d_bench.leaderboard.storage import make_engine, make_sessionmaker
    from u6d_bench.leaderboard.storage import repository as repo

    settings = make_settings(tmp_path / "d", db_url, secret=b"s", max_upload_bytes=2000,
                             max_csv_bytes=3000)
    app = app_module.create_app(settings)
    sm = make_sessionmaker(make_engine(settings.database_url))
    with sm() as s:
        repo.add_split(s, settings.bundle_dir, bundle_path)
        _, token = repo.create_team(s, "t")
        s.commit()
    big = tmp_path / "big.csv"
    big.write_bytes(b"x" * 5000)
    with TestClient(app) as c:
        h = {"Authorization": f"Bearer {token}"}
        assert upload(c, h, big).status_code == 413
        # a small gzip that inflates past the CSV limit (a gzip bomb) is refused as well
        bomb = tmp_path / "bomb.csv.gz"
        bomb.write_bytes(gzip.compress(b"1" * 100_000))
        assert len(bomb.read_bytes()) < 1500
        assert upload(c, h, bomb).status_code == 413
        # chunked upload without content-length is cut off too
        head = (b'--XyZ\r\nContent-Disposition: form-data; name="file"; filename="a.csv"\r\n'
                b"Content-Type: text/csv\r\n\r\n")
        chunks = [head] + [b"y" * 10_000] * 120 + [b"\r\n--XyZ--\r\n"]
        r = c.post("/api/v1/submissions", content=iter(chunks),
                   headers={**h, "content-type": "multipart/form-data; boundary=XyZ"})
        assert r.status_code == 413, r.text
    assert not list(settings.tmp_dir.iterdir())


def test_rate_limit(tmp_path, bundle_path, db_url):
    from fastapi.testclient import TestClient

    from u6d_bench.leaderboard import app as app_module
    from u6d_bench.leaderboard.config import make_settings
    from u6d_bench.leaderboard.storage import make_engine, make_sessionmaker
    from u6d_bench.leaderboard.storage import repository as repo

    settings = make_settings(tmp_path / "d", db_url, secret=b"s", rate_per_minute=1,
                             rate_burst=3)
    app = app_module.create_app(settings)
    sm = make_sessionmaker(make_engine(settings.database_url))
    with sm() as s:
        _, t1 = repo.create_team(s, "a")
        _, t2 = repo.create_team(s, "b")
        s.commit()
    with TestClient(app) as c:
        codes = [c.get("/api/v1/submissions", headers={"Authorization": f"Bearer {t1}"})
                 .status_code for _ in range(5)]
        assert codes[:3] == [200, 200, 200] and codes[3:] == [429, 429]
        r = c.get("/api/v1/me", headers={"Authorization": f"Bearer {t1}"})
        assert r.status_code == 429 and int(r.headers["retry-after"]) >= 1
        # per token: another team is unaffected
        assert c.get("/api/v1/me", headers={"Authorization": f"Bearer {t2}"}).status_code == 200


def test_web_forms_need_csrf_and_login(client, make_team, bundle, tmp_path):
    _, token = make_team("alpha")
    assert client.get("/me", follow_redirects=False).status_code == 303
    # no CSRF field -> refused, even with the right token
    assert client.post("/login", data={"token": token}).status_code == 403
    page = client.get("/login")
    csrf = re.search(r'name="csrf" value="([^"]+)"', page.text).group(1)
    bad = client.post("/login", data={"token": token, "csrf": csrf[:-2] + "xx"})
    assert bad.status_code == 403
    assert client.post("/login", data={"token": "nope", "csrf": csrf}).status_code == 401
    ok = client.post("/login", data={"token": token, "csrf": csrf}, follow_redirects=False)
    assert ok.status_code == 303 and "u6d_session" in ok.cookies
    assert "alpha" in client.get("/me").text
    f = lb_helpers.results_csv(bundle, tmp_path / "a.csv", noise_mm=1.0)
    with open(f, "rb") as fh:
        files = {"file": ("a.csv", fh, "text/csv")}
        r = client.post("/submit", data={"split": "tiny", "method": "web", "csrf": "x"},
                        files=files)
    assert r.status_code == 403
    # the field of the login form (before the session existed) is refused: CSRF is bound
    # to the session
    with open(f, "rb") as fh:
        r = client.post("/submit", data={"split": "tiny", "method": "web", "csrf": csrf},
                        files={"file": ("a.csv", fh, "text/csv")}, follow_redirects=False)
    assert r.status_code == 403
    csrf = re.search(r'name="csrf" value="([^"]+)"', client.get("/submit").text).group(1)
    with open(f, "rb") as fh:
        r = client.post("/submit", data={"split": "tiny", "method": "web", "csrf": csrf},
                        files={"file": ("a.csv", fh, "text/csv")}, follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"].startswith("/submissions/")
    sid = int(r.headers["location"].rsplit("/", 1)[1])
    assert "queued" in client.get("/me").text
    # a cookie session is not an API credential, and the session cookie is HttpOnly
    assert "httponly" in ok.headers["set-cookie"].lower()
    client.cookies.clear()
    assert client.get(f"/api/v1/submissions/{sid}").status_code == 200  # public
    assert client.delete(f"/api/v1/submissions/{sid}").status_code == 401


def test_worker_reclaims_stale_job_and_gives_up(stack, settings, make_team, client, bundle,
                                                tmp_path):
    import time

    from lb_scorer import scorer

    from u6d_bench.leaderboard import worker

    h, _ = make_team("alpha")
    sid = upload(client, h, lb_helpers.results_csv(bundle, tmp_path / "a.csv")).json()["id"]
    engine = stack[1]
    # a worker claims it and "dies" (never heartbeats or finishes)
    dead = worker.claim_job(engine, worker="dead", lease_s=settings.lease_s, max_attempts=3)
    assert dead is not None and dead.submission_id == sid
    assert client.get(f"/api/v1/submissions/{sid}").json()["status"] == "scoring"
    # within the lease nobody else takes it (a long lease here: no timing assumption)
    assert worker.claim_job(engine, worker="w2", lease_s=600, max_attempts=3) is None
    time.sleep(settings.lease_s + 0.2)
    assert worker.run_worker(settings, engine, scorer=scorer(), once=True) == 1
    doc = client.get(f"/api/v1/submissions/{sid}").json()
    assert doc["status"] == "scored"
    # the dead worker's late result is refused: its claim token is stale
    assert worker.finish_job(engine, dead, error="late") is False
    assert client.get(f"/api/v1/submissions/{sid}").json()["status"] == "scored"

    # a job that keeps crashing its workers is failed with the reason, not retried forever
    sid2 = upload(client, h, lb_helpers.results_csv(bundle, tmp_path / "b.csv", noise_mm=9.0)
                  ).json()["id"]
    for _ in range(3):
        assert worker.claim_job(engine, worker="crashy", lease_s=0.0, max_attempts=3)
        time.sleep(0.01)
    assert worker.claim_job(engine, worker="next", lease_s=0.0, max_attempts=3) is None
    doc = client.get(f"/api/v1/submissions/{sid2}").json()
    assert doc["status"] == "failed" and "interrupted 3 times" in doc["error"]


def test_scoring_failure_is_reported(stack, settings, make_team, client, bundle, tmp_path):
    from u6d_bench.errors import U6DError
    from u6d_bench.leaderboard import worker

    h, _ = make_team("alpha")
    sid = upload(client, h, lb_helpers.results_csv(bundle, tmp_path / "a.csv")).json()["id"]

    def broken(path, bundle):
        raise U6DError("object 7 has no evaluation points", path=path)

    assert worker.run_worker(settings, stack[1], scorer=broken, once=True) == 1
    doc = client.get(f"/api/v1/submissions/{sid}", headers=h).json()
    assert doc["status"] == "failed" and "no evaluation points" in doc["error"]
    assert str(settings.data_dir) not in doc["error"]
    login = client.get("/login")
    csrf = re.search(r'name="csrf" value="([^"]+)"', login.text).group(1)
    client.post("/login", data={"token": h["Authorization"][7:], "csrf": csrf})
    me = client.get("/me").text
    assert "failed" in me and "no evaluation points" in me


def test_migrations_match_models(stack):
    from alembic.autogenerate import compare_metadata
    from alembic.runtime.migration import MigrationContext

    from u6d_bench.leaderboard import migrate
    from u6d_bench.leaderboard.storage.models import Base

    engine = stack[1]
    assert migrate.current_revision(engine) == "0007"
    with engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
    assert diff == []


def test_openapi_document(client):
    doc = client.get("/openapi.json").json()
    paths = set(doc["paths"])
    for p in ("/api/v1/splits", "/api/v1/splits/{split}/leaderboard", "/api/v1/submissions",
              "/api/v1/submissions/{sub_id}", "/api/v1/submissions/{sub_id}/scores",
              "/api/v1/compare", "/api/v1/me"):
        assert p in paths, p
    assert "HTTPBearer" in json.dumps(doc["components"]["securitySchemes"])
    splits = client.get("/api/v1/splits").json()
    assert splits[0]["name"] == "tiny" and splits[0]["info"]["n_gt_instances"] == 8
    assert set(splits[0]["info"]["objects"].values()) == {"box", "cylinder"}


def test_scores_reader_and_curves(bundle, tmp_path):
    """The headline numbers and curves the pages show agree with the evaluator's."""
    from u6d_bench.leaderboard import scoring

    f = lb_helpers.results_csv(bundle, tmp_path / "r.csv", noise_mm=8.0, drop=1)
    scores, curves = scoring.default_scorer(f, bundle)
    head = scoring.headline(scores)
    for key, name in (("iadd", "IADD"), ("add", "ADD"), ("adds", "ADD-S"), ("acpd", "ACPD")):
        assert head[key] == scores["metrics"][name]["auc_pooled"]
        x, y = scoring.curve(curves, key)
        x, y = np.asarray(x), np.asarray(y)
        assert np.all(np.diff(y) >= 0) and 0 <= y[0] and y[-1] <= 100
        # the sampled curve integrates to the AUC (relative: x over [0, 1])
        area = float(np.sum(np.diff(x) * y[1:]) / (x[-1] - x[0]))
        assert area == pytest.approx(head[key], abs=1.5)
    # one instance missing: the curve never reaches 100 %
    assert scoring.curve(curves, "add")[1][-1] <= 100 * 7 / 8 + 1e-9
    rows = scoring.per_object(scores, "iadd")
    assert [(r["obj_id"], r["name"]) for r in rows] == [(1, "box"), (2, "cylinder")]
    assert np.mean([r["auc"] for r in rows]) == pytest.approx(
        scores["metrics"]["IADD"]["auc_mean_per_object"])
