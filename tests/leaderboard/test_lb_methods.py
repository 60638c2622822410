"""Issue 14's ranking views: the rank follows the sort, one row per method (``?all=1``:
every submission), and the method's metadata on submit."""

from __future__ import annotations

import re

import lb_helpers
import lb_stack

lb_stack.require_stack()


def upload(client, headers, path, *, method="m", **extra):
    with open(path, "rb") as f:
        return client.post("/api/v1/submissions", headers=headers,
                           data={"split": "tiny", "method": method, **extra},
                           files={"file": (path.name, f, "text/csv")})


def _board(client, query=""):
    return client.get(f"/api/v1/splits/tiny/leaderboard{query}").json()["entries"]


def _scored(client, make_team, run_worker, bundle, tmp_path):
    """alpha's "precise" twice (1 and 5 mm off), beta's "sloppy" (15 mm): their ids."""
    ha, _ = make_team("alpha")
    hb, _ = make_team("beta")
    ids = {}
    for h, noise, name, method in ((ha, 1.0, "p1", "precise"), (ha, 5.0, "p5", "precise"),
                                   (hb, 15.0, "s", "sloppy")):
        path = lb_helpers.results_csv(bundle, tmp_path / f"{name}.csv", noise_mm=noise,
                                      seed=int(noise))
        r = upload(client, h, path, method=method)
        assert r.status_code == 202, r.text
        ids[name] = r.json()["id"]
    assert run_worker() == 3
    return ids


def test_one_row_per_method_and_all(client, make_team, run_worker, bundle, tmp_path):
    ids = _scored(client, make_team, run_worker, bundle, tmp_path)
    best = _board(client)
    assert [(e["id"], e["rank"]) for e in best] == [(ids["p1"], 1), (ids["s"], 2)]
    every = _board(client, "?all=1")
    assert [(e["id"], e["rank"]) for e in every] == [(ids["p1"], 1), (ids["p5"], 2),
                                                     (ids["s"], 3)]
    html = client.get("/splits/tiny").text
    assert f'href="/submissions/{ids["p5"]}"' not in html
    assert 'id="view"' in html and "all=1" in html
    assert f'href="/submissions/{ids["p5"]}"' in client.get("/splits/tiny?all=1").text
    # rank N of M counts the same rows: of 2 methods; the method's second best counts
    # among all 3 submissions
    page = client.get(f"/submissions/{ids['s']}").text
    assert re.search(r'rank <strong id="rank">2</strong> of 2 methods', page)
    page = client.get(f"/submissions/{ids['p5']}").text
    assert re.search(r'rank <strong id="rank">2</strong> of 3 submissions', page)
    assert client.get("/api/v1/splits/tiny/leaderboard?all=2").status_code == 422


def test_rank_follows_sort(client, make_team, run_worker, bundle, tmp_path, stack):
    from u6d_bench.leaderboard import board
    from u6d_bench.leaderboard.storage.models import Submission

    ids = _scored(client, make_team, run_worker, bundle, tmp_path)
    # make ADD disagree with IADD (the split's rank_by): sloppy best, p5 worst on ADD
    with stack[2]() as s:
        for name, v in (("p1", 50.0), ("p5", 10.0), ("s", 90.0)):
            s.get(Submission, ids[name]).add_auc = v
        board.recompute_session(s, s.get(Submission, ids["p1"]).split_id)  # stored ranks
        s.commit()
    every = _board(client, "?sort=add&order=asc&all=1")
    # shown worst first; ranked by ADD, best first
    assert [(e["id"], e["rank"]) for e in every] == [(ids["p5"], 3), (ids["p1"], 2),
                                                     (ids["s"], 1)]
    # by date or method the ranks stay those of the split's metric
    dated = {e["id"]: e["rank"] for e in _board(client, "?sort=date&all=1")}
    assert dated == {ids["p1"]: 1, ids["p5"]: 2, ids["s"]: 3}
    # one row per method: each method's best by the sorted metric (p1 beats p5 on ADD)
    assert [e["id"] for e in _board(client, "?sort=add")] == [ids["s"], ids["p1"]]


def test_mean_per_object_sort(client, make_team, run_worker, bundle, tmp_path):
    from u6d_bench.leaderboard import scoring

    ids = _scored(client, make_team, run_worker, bundle, tmp_path)
    means = {}
    for i in ids.values():
        per = client.get(f"/api/v1/submissions/{i}/scores").json()
        means[i] = scoring.mean_per_object_auc(scoring.metric_entry(per, "add"))
    every = _board(client, "?sort=add_mean&order=asc&all=1")
    shown = [e["id"] for e in every]
    assert shown == sorted(ids.values(), key=lambda i: means[i])
    ranked = sorted(ids.values(), key=lambda i: -means[i])
    assert {e["id"]: e["rank"] for e in every} == {i: r for r, i in enumerate(ranked, 1)}
    html = client.get("/splits/tiny?sort=add_mean").text
    assert "?sort=add_mean&order=asc" in html  # the column's own sort link


def test_method_metadata(client, make_team, bundle, tmp_path, stack):
    import json

    from u6d_bench.leaderboard.storage.models import Submission

    h, _ = make_team("alpha")
    path = lb_helpers.results_csv(bundle, tmp_path / "a.csv", noise_mm=1.0)
    meta = {"authors": "A. Author\u202e, B. <b>Bold</b>", "publication": "https://x.org/p",
            "modality": "RGBD", "training_data": "both", "detections": "CNOS masks\n",
            "hardware": "1x H100"}
    r = upload(client, h, path, method="m", **meta)
    assert r.status_code == 202, r.text
    sid = r.json()["id"]
    with stack[2]() as s:
        stored = json.loads(s.get(Submission, sid).meta_json)
    # bidi stripped, one line, a choice lower-cased
    assert stored == {"authors": "A. Author, B. <b>Bold</b>", "publication": "https://x.org/p",
                      "modality": "rgbd", "training_data": "both",
                      "detections": "CNOS masks", "hardware": "1x H100"}
    page = client.get(f"/submissions/{sid}").text
    block = page.split('id="method-meta"')[1].split("</dl>")[0]
    assert "&lt;b&gt;Bold&lt;/b&gt;" in block and "<b>" not in block  # escaped
    assert "RGB-D" in block and "synthetic and real" in block and "1x H100" in block
    # choices and lengths are checked; nothing is stored
    other = lb_helpers.results_csv(bundle, tmp_path / "b.csv", noise_mm=2.0, seed=2)
    r = upload(client, h, other, method="m", modality="lidar")
    assert r.status_code == 422 and "rgb, depth, rgbd" in r.text
    r = upload(client, h, other, method="m", hardware="x" * 201)
    assert r.status_code == 422
    with stack[2]() as s:
        assert s.query(Submission).count() == 1
    # a submission without metadata shows no block
    r = upload(client, h, other, method="plain")
    assert r.status_code == 202
    assert 'id="method-meta"' not in client.get(f"/submissions/{r.json()['id']}").text



def test_method_metadata_web_form(client, make_team, bundle, tmp_path, stack):
    import json

    from u6d_bench.leaderboard.storage.models import Submission

    _, token = make_team("alpha")
    csrf = re.search(r'name="csrf" value="([^"]+)"', client.get("/login").text).group(1)
    assert client.post("/login", data={"token": token, "csrf": csrf},
                       follow_redirects=False).status_code == 303
    form = client.get("/submit").text
    for key in ("authors", "publication", "modality", "training_data", "detections",
                "hardware"):
        assert f'id="meta-{key}"' in form
    csrf = re.search(r'name="csrf" value="([^"]+)"', form).group(1)
    f = lb_helpers.results_csv(bundle, tmp_path / "a.csv", noise_mm=1.0)
    with open(f, "rb") as fh:  # a wrong choice: the form comes back, its values kept
        r = client.post("/submit", data={"split": "tiny", "method": "web", "csrf": csrf,
                                         "training_data": "imagined", "hardware": "CPU"},
                        files={"file": ("a.csv", fh, "text/csv")})
    assert r.status_code == 422 and "synthetic, real, both" in r.text
    assert 'value="CPU"' in r.text
    with open(f, "rb") as fh:
        r = client.post("/submit", data={"split": "tiny", "method": "web", "csrf": csrf,
                                         "modality": "depth", "hardware": "CPU"},
                        files={"file": ("a.csv", fh, "text/csv")}, follow_redirects=False)
    assert r.status_code == 303
    sid = int(r.headers["location"].rsplit("/", 1)[1])
    with stack[2]() as s:
        assert json.loads(s.get(Submission, sid).meta_json) == {"modality": "depth",
                                                                "hardware": "CPU"}
