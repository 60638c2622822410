"""The ranking, its storage and the names it groups by (issue 23: H6, M6, L2, L5, L8).

H6: the ranking query stopped at 1000 rows *before* keeping one row per method, so 1000
high-scoring public submissions of one team left the page, the API and the CSV with one
row. M6: every view JSON-decoded the scores of every ranked submission. L2: the queue
position counted other teams' private submissions. L5: method names of invisible
characters were accepted, and zero-width characters made twin rows. L8: one bundle could
be registered as a hidden and as a public-GT split. Each test runs on SQLite and
PostgreSQL.
"""

from __future__ import annotations

import csv
import io
import json

import lb_helpers
import lb_stack
from click.testing import CliRunner

lb_stack.require_stack()


def _upload(client, headers, path, *, method="m", public=True):
    with open(path, "rb") as f:
        return client.post("/api/v1/submissions", headers=headers,
                           data={"split": "tiny", "method": method,
                                 "public": "true" if public else "false"},
                           files={"file": (path.name, f, "text/csv")})


def _clone(stack, sub_id: int, n: int, *, iadd_from: float) -> None:
    """``n`` copies of a scored submission (same team and method, public), each with a
    higher IADD than the last, written as the worker writes a scored row; the split's
    stored ranking is marked stale as when a bundle is replaced."""
    from sqlalchemy import update

    from u6d_bench.leaderboard.storage.models import Split, Submission

    with stack[2]() as s:
        src = s.get(Submission, sub_id)
        cols = {c.key: getattr(src, c.key) for c in Submission.__table__.columns
                if c.key != "id"}
        rows = [{**cols, "id": 2_000_000_000 + j, "iadd_auc": iadd_from + j * 1e-3,
                 "created_at": cols["created_at"] + j + 1,
                 "sha256": f"{j:064x}"} for j in range(n)]  # each its own file
        s.execute(Submission.__table__.insert(), rows)
        s.execute(update(Split).where(Split.id == src.split_id).values(ranked_at=None))
        s.commit()


def test_h6_one_team_cannot_erase_the_others(stack, client, make_team, run_worker, bundle,
                                             tmp_path):
    """Before: 1100 better public submissions of one team's method left one row on the
    page, in the API and in the CSV: the other team's was cut at row 1000. Now one row
    per method is chosen before any limit; pages of every submission are numbered from
    the whole split."""
    ha, _ = make_team("spam")
    hb, _ = make_team("honest")
    ids = {}
    for name, h, noise in (("spam", ha, 8.0), ("honest", hb, 3.0)):
        r = _upload(client, h, lb_helpers.results_csv(bundle, tmp_path / f"{name}.csv",
                                                      noise_mm=noise), method=name)
        assert r.status_code == 202, r.text
        ids[name] = r.json()["id"]
    assert run_worker() == 2
    _clone(stack, ids["spam"], 1100, iadd_from=99.0)

    api = client.get("/api/v1/splits/tiny/leaderboard").json()
    assert [(e["team"], e["rank"]) for e in api["entries"]] == [("spam", 1), ("honest", 2)]
    assert api["total"] == 2
    assert "honest" in client.get("/splits/tiny").text
    rows = list(csv.DictReader(io.StringIO(client.get("/splits/tiny/leaderboard.csv").text)))
    assert [(r["team"], r["rank"]) for r in rows] == [("spam", "1"), ("honest", "2")]
    # every submission (all=1): 1102, paged by the query, ranks of the whole split
    pages = [client.get("/api/v1/splits/tiny/leaderboard",
                        params={"all": 1, "page": p, "per_page": 1000}).json()
             for p in (1, 2)]
    assert pages[0]["total"] == 1102 and pages[0]["pages"] == 2
    assert len(pages[0]["entries"]) == 1000 and len(pages[1]["entries"]) == 102
    ranks = [e["rank"] for p in pages for e in p["entries"]]
    assert ranks == list(range(1, 1103))
    # the clones, then honest, then spam's first (worse) file
    assert [e["team"] for e in pages[1]["entries"][-2:]] == ["honest", "spam"]
    # the web page of the last rows
    html = client.get("/splits/tiny", params={"all": 1, "page": 23}).text
    assert "honest" in html and "page 23 of 23" in html, html[-3000:]


def test_m6_a_view_decodes_no_scores(stack, client, make_team, run_worker, bundle, tmp_path,
                                     monkeypatch):
    """Before: every view of a ranking JSON-decoded the scores of every ranked submission
    (1.2-2.4 s a page at 1,057). Now the ranking, intervals, means and runtimes are stored
    when a submission is scored: a view decodes none of them."""
    from u6d_bench.leaderboard.storage.models import Submission

    h, _ = make_team("m6")
    for j in range(3):
        r = _upload(client, h, lb_helpers.results_csv(bundle, tmp_path / f"m{j}.csv",
                                                      noise_mm=1.0 + j, seed=j),
                    method=f"m{j}")
        assert r.status_code == 202
    assert run_worker() == 3
    with stack[2]() as s:
        stored = {x.scores_json for x in s.query(Submission).all()}
        stored |= {x.replicates_json for x in s.query(Submission).all()}
    stored.discard(None)
    decoded = []
    real = json.loads

    def counting(text, *a, **k):
        if text in stored:
            decoded.append(text[:40])
        return real(text, *a, **k)

    monkeypatch.setattr(json, "loads", counting)
    for url, params in (("/splits/tiny", {}), ("/splits/tiny", {"sort": "add"}),
                        ("/splits/tiny", {"all": 1}), ("/api/v1/splits/tiny/leaderboard", {}),
                        ("/api/v1/splits/tiny/leaderboard", {"sort": "iadd_mean"}),
                        ("/splits/tiny/leaderboard.csv", {})):
        r = client.get(url, params=params)
        assert r.status_code == 200, (url, r.text)
        assert "m0" in r.text
    assert decoded == [], f"{len(decoded)} stored score dicts decoded by views"
    # the marks are there all the same (read from the stored ranking)
    e = client.get("/api/v1/splits/tiny/leaderboard").json()["entries"][0]
    assert e["ci"] is not None


def test_l2_queue_position_counts_only_what_the_viewer_may_see(client, make_team,
                                                               bundle, tmp_path):
    """Before: a public submission queued behind another team's private one was told
    "position 2": the private one's existence leaked. Now the position counts the
    queued public submissions and the viewer's own."""
    ha, _ = make_team("secretive")
    hb, _ = make_team("open")
    pa = lb_helpers.results_csv(bundle, tmp_path / "a.csv", noise_mm=2.0, seed=1)
    pb = lb_helpers.results_csv(bundle, tmp_path / "b.csv", noise_mm=3.0, seed=2)
    a = _upload(client, ha, pa, public=False, method="hidden-one").json()["id"]
    b = _upload(client, hb, pb, method="open-one").json()["id"]
    assert client.get(f"/api/v1/submissions/{a}", headers=ha).json()["queue_position"] == 1
    assert client.get(f"/api/v1/submissions/{b}", headers=hb).json()["queue_position"] == 1
    assert client.get(f"/api/v1/submissions/{b}").json()["queue_position"] == 1
    # the team's own private one counts for it
    pa2 = lb_helpers.results_csv(bundle, tmp_path / "a2.csv", noise_mm=4.0, seed=3)
    a2 = _upload(client, ha, pa2, public=True, method="second").json()["id"]
    assert client.get(f"/api/v1/submissions/{a2}", headers=ha).json()["queue_position"] == 3
    assert client.get(f"/api/v1/submissions/{a2}").json()["queue_position"] == 3  # b, a2
    assert "position 1 in the queue" in client.get(f"/submissions/{b}").text


def test_l5_invisible_method_names(client, make_team, run_worker, bundle, tmp_path):
    """Before: a method name of zero-width characters was accepted (an empty-looking row)
    and "alpha" with a zero-width space made a twin row of "alpha". Now the first is
    refused, saying why, and invisible characters are dropped from names."""
    h, _ = make_team("l5")
    p = lb_helpers.results_csv(bundle, tmp_path / "a.csv", noise_mm=2.0)
    for name in ("\u200b\u200b", "\u200d\ufeff\u2060", "\u3164", " \u200b "):
        r = _upload(client, h, p, method=name)
        assert r.status_code == 422, (name, r.text)
        assert "invisible" in r.json()["detail"] or "required" in r.json()["detail"], r.text
    assert _upload(client, h, p, method="alpha").status_code == 202
    p2 = lb_helpers.results_csv(bundle, tmp_path / "b.csv", noise_mm=5.0, seed=4)
    r = _upload(client, h, p2, method="al\u200bpha\u200d")
    assert r.status_code == 202 and r.json()["method"] == "alpha", r.text
    assert run_worker() == 2
    entries = client.get("/api/v1/splits/tiny/leaderboard").json()["entries"]
    assert [e["method"] for e in entries] == ["alpha"], entries
    every = client.get("/api/v1/splits/tiny/leaderboard", params={"all": 1}).json()
    assert [e["method"] for e in every["entries"]] == ["alpha", "alpha"]


def test_l8_one_bundle_hidden_and_public_is_refused(tmp_path, bundle_path, db_url):
    """Before: ``add-split B --name x`` (GT hidden) and ``add-split B --name y
    --public-gt`` both succeeded: y's unrounded scores, curves and overlays give away what
    x withholds. Now the second is refused, naming the first; a second hidden split of
    the same bundle is allowed with a warning (each has its own quota)."""
    from u6d_bench.cli.leaderboard import main

    def run(*args):
        return CliRunner().invoke(main, [*args, "--data", str(tmp_path / "data"),
                                         *(["--db", db_url] if db_url else [])])

    assert run("add-split", str(bundle_path), "--name", "hidden-one").exit_code == 0
    r = run("add-split", str(bundle_path), "--name", "public-one", "--public-gt")
    assert r.exit_code != 0, r.output
    assert "hidden-one" in r.output and "hidden" in r.output, r.output
    r = run("add-split", str(bundle_path), "--name", "hidden-two")
    assert r.exit_code == 0 and "warning" in r.output and "hidden-one" in r.output, r.output
    # and the other way round: public first, then hidden
    other = lb_helpers.make_bundle(tmp_path / "other.u6d", split="other", seed=5)
    assert run("add-split", str(other), "--name", "open", "--public-gt").exit_code == 0
    r = run("add-split", str(other), "--name", "closed")
    assert r.exit_code != 0 and "open" in r.output, r.output


def test_the_stored_ranking_follows_every_change(client, make_team, run_worker, bundle,
                                                 tmp_path):
    """The ranking is stored, so each change that moves it must redo it: a submission
    scored, made private or public, renamed (two methods become one), deleted; the API
    and the CSV read the same stored rows."""
    ha, _ = make_team("alpha")
    hb, _ = make_team("beta")
    ids = {}
    for name, h, noise, seed in (("a1", ha, 1.0, 0), ("a2", ha, 4.0, 1), ("b1", hb, 2.5, 2)):
        p = lb_helpers.results_csv(bundle, tmp_path / f"{name}.csv", noise_mm=noise, seed=seed)
        r = _upload(client, h, p, method=name)
        assert r.status_code == 202
        ids[name] = r.json()["id"]
    assert run_worker() == 3

    def board_now(**params):
        doc = client.get("/api/v1/splits/tiny/leaderboard", params=params).json()
        return [(e["method"], e["rank"]) for e in doc["entries"]]

    assert board_now() == [("a1", 1), ("b1", 2), ("a2", 3)]
    r = client.patch(f"/api/v1/submissions/{ids['a1']}", headers=ha, json={"public": False})
    assert r.status_code == 200
    assert board_now() == [("b1", 1), ("a2", 2)]
    r = client.patch(f"/api/v1/submissions/{ids['a1']}", headers=ha, json={"public": True})
    assert board_now() == [("a1", 1), ("b1", 2), ("a2", 3)]
    # a2 renamed a1: one method, its best row (a1's) stays; all=1 keeps both
    r = client.patch(f"/api/v1/submissions/{ids['a2']}", headers=ha,
                     json={"method": "a\u200b1"})
    assert r.status_code == 200 and r.json()["method"] == "a1"
    assert board_now() == [("a1", 1), ("b1", 2)]
    assert board_now(all=1) == [("a1", 1), ("b1", 2), ("a1", 3)]
    assert client.delete(f"/api/v1/submissions/{ids['a1']}", headers=ha).status_code == 204
    assert board_now() == [("b1", 1), ("a1", 2)]
    csv_rows = list(csv.DictReader(io.StringIO(
        client.get("/splits/tiny/leaderboard.csv").text)))
    assert [(r["method"], r["rank"]) for r in csv_rows] == [("b1", "1"), ("a1", "2")]
