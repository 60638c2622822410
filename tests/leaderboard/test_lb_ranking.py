"""Bootstrap intervals and ties on the ranking, and the refusal of t in the wrong unit."""

from __future__ import annotations

import json
import re

import lb_helpers
import lb_stack
import numpy as np

lb_stack.require_stack()


def upload(client, headers, path, *, method="m"):
    with open(path, "rb") as f:
        return client.post("/api/v1/submissions", headers=headers,
                           data={"split": "tiny", "method": method},
                           files={"file": (path.name, f, "text/csv")})


def _rows(html: str) -> dict[str, str]:
    """method -> its row's HTML on the ranking page."""
    body = html.split('<table class="board" id="leaderboard">')[1].split("</table>")[0]
    out = {}
    for tr in re.findall(r"<tr.*?</tr>", body.split("<tbody>")[1], flags=re.S):
        m = re.search(r'<a href="/submissions/\d+">([^<]*)</a>', tr)
        out[m.group(1)] = tr
    return out


def test_intervals_and_ties(client, make_team, run_worker, bundle, tmp_path, stack, settings):
    from u6d_bench.evaluation.bootstrap import paired_test, replicates, resample_images
    from u6d_bench.evaluation.evaluate import evaluate_file
    from u6d_bench.leaderboard.storage.models import Split

    ha, _ = make_team("alpha")
    hb, _ = make_team("beta")
    good = lb_helpers.results_csv(bundle, tmp_path / "good.csv", noise_mm=1.0)
    bad = lb_helpers.results_csv(bundle, tmp_path / "bad.csv", noise_mm=15.0, seed=1)
    ids = {}
    for h, path, method in ((ha, good, "precise"), (hb, good, "same-numbers"),
                            (ha, bad, "sloppy")):
        r = upload(client, h, path, method=method)
        assert r.status_code == 202, r.text
        ids[method] = r.json()["id"]
    assert run_worker() == 3

    # the worker stored the replicates apart from scores.json: never served
    full = client.get(f"/api/v1/submissions/{ids['precise']}/scores").json()
    assert "_leaderboard_replicates" not in full and "replicates" not in json.dumps(full)
    ci = full["confidence_intervals"]
    assert ci["resamples"] == 1000 and ci["unit"] == "image"
    e = ci["intervals"]["IADD"]["auc_pooled"]
    # hidden GT (the default): rounded like the AUCs
    assert all(v == round(v, 2) for v in (e["low"], e["high"], e["estimate"]))
    assert e["low"] <= e["estimate"] <= e["high"]

    html = client.get("/splits/tiny").text
    rows = _rows(html)
    assert f"[{e['low']:.2f}, {e['high']:.2f}]" in rows["precise"]
    # same numbers as the entry above: a tie; 15 mm off on every image: significant
    ranked = [m for m in ("precise", "same-numbers") if 'class="tie"' in rows[m]]
    assert ranked == ["same-numbers"]
    assert 'class="tie"' not in rows["sloppy"]
    api = {x["method"]: x for x in client.get("/api/v1/splits/tiny/leaderboard").json()["entries"]}
    assert [api[m]["tie"] for m in ("precise", "same-numbers", "sloppy")] == [False, True, False]
    assert api["precise"]["ci"] == [e["low"], e["high"]]
    # the mark is the paired bootstrap `u6d-eval a.csv b.csv --ci` runs
    res = resample_images(bundle.gt.scene_id, bundle.gt.im_id, 1000, 0)
    reps = {p: replicates(evaluate_file(p, bundle), res) for p in (good, bad)}
    sig = paired_test(reps[bad], reps[good], res)["differences"]["IADD"]["auc_pooled"]
    assert sig["significant"]
    # sorted by ADD, the interval follows the sorted column
    add = full["confidence_intervals"]["intervals"]["ADD"]["auc_pooled"]
    rows = _rows(client.get("/splits/tiny?sort=add").text)
    assert f"[{add['low']:.2f}, {add['high']:.2f}]" in rows["precise"]

    # the submission page shows the intervals; a public-GT split shows them unrounded
    page = client.get(f"/submissions/{ids['precise']}").text
    assert 'id="ci"' in page and f"{e['low']:.2f} – {e['high']:.2f}" in page
    with stack[2]() as s:
        s.query(Split).update({"gt_hidden": False})
        s.commit()
    exact = client.get(f"/api/v1/submissions/{ids['precise']}/scores").json()
    ex = exact["confidence_intervals"]["intervals"]["IADD"]["auc_pooled"]
    assert abs(ex["low"] - e["low"]) <= 0.005 and abs(ex["high"] - e["high"]) <= 0.005


def test_ranking_helpers_pair_only_same_resampling():
    from u6d_bench.leaderboard import ranking

    class Res:
        n_resamples, seed, n_images = 4, 0, 3

    a = np.array([50.0, 51.0, 49.0, 50.5])
    packed = {k: json.dumps(ranking.pack_replicates({("IADD", "auc_pooled"): v}, Res))
              for k, v in (("a", a), ("b", a + [0.1, -0.1, 0.05, -0.05]), ("far", a - 10.0))}

    def reps(key, text=None):
        return ranking.unpack_replicates(text or packed[key], "iadd")

    assert ranking.tie_flags([reps("b"), reps("a"), reps("far")]) == [False, True, False]
    other = json.loads(packed["a"])
    other["seed"] = 1  # another resampling: not paired, never marked
    assert ranking.tie_flags([reps("a"), reps("a", json.dumps(other))]) == [False, False]
    # an entry without replicates is never marked, nor the one below it
    assert ranking.tie_flags([reps("a"), None, reps("a")]) == [False, False, False]
    assert ranking.unpack_replicates("not json", "iadd") is None
    assert ranking.unpack_replicates(json.loads(packed["a"]), "iadd")[0] == (4, 0, 3)


def test_translations_in_centimetres_are_refused(client, make_team, bundle, tmp_path):
    h, _ = make_team("alpha")
    good = lb_helpers.results_csv(bundle, tmp_path / "good.csv", noise_mm=1.0)
    lines = good.read_text().splitlines()
    out = [lines[0]]
    for line in lines[1:]:
        cells = line.split(",")
        cells[5] = " ".join(f"{float(v) / 10:.6f}" for v in cells[5].split())
        out.append(",".join(cells))
    cm = tmp_path / "cm.csv"
    cm.write_text("\n".join(out) + "\n")
    r = upload(client, h, cm)
    assert r.status_code == 422, r.text
    body = r.json()
    text = json.dumps(body)
    assert "centimetres" in text and "multiply t by 10" in text, text
    assert client.get("/api/v1/submissions", headers=h).json() == []
    # the same file in mm is accepted
    assert upload(client, h, good).status_code == 202


def _lmo_bundle_path(folder):
    """The LM-O bundle of the evaluator's tests (two real meshes, one real scene's GT,
    with the raw BOP tables)."""
    from pathlib import Path

    from tests.evaluation.lmo import build_lmo_bundle

    build_lmo_bundle(folder)
    return Path(folder) / "lmo-test.u6d"


def test_rank_by_bop24(client, make_team, run_worker, stack, settings, tmp_path):
    from u6d_bench.datasets.bundle import load_bundle
    from u6d_bench.evaluation.evaluate import evaluate_file
    from u6d_bench.leaderboard import ranking
    from u6d_bench.leaderboard.storage import repository as repo

    (tmp_path / "lmo").mkdir()
    path = _lmo_bundle_path(tmp_path / "lmo")
    lmo = load_bundle(path)
    with stack[2]() as s:
        sp = repo.add_split(s, settings.bundle_dir, path, name="lmo")
        sp.rank_by = ranking.check_rank_by("bop24", lmo)
        sp.quota_per_day = 10**6
        s.commit()
    h, _ = make_team("alpha")
    files = {"good": lb_helpers.results_csv(lmo, tmp_path / "a.csv", noise_mm=2.0),
             "bad": lb_helpers.results_csv(lmo, tmp_path / "b.csv", noise_mm=40.0, seed=1)}
    ids = {}
    for m, p in files.items():
        with open(p, "rb") as f:
            r = client.post("/api/v1/submissions", headers=h,
                            data={"split": "lmo", "method": m},
                            files={"file": (p.name, f, "text/csv")})
        assert r.status_code == 202, r.text
        ids[m] = r.json()["id"]
    assert run_worker() == 2
    # the worker ran BOP24 (the split asks for it): the evaluator's own mAP, in percent
    want = {m: 100 * evaluate_file(p, lmo, bop24=True).scores["bop24"]["bop24_mAP"]
            for m, p in files.items()}
    board = client.get("/api/v1/splits/lmo/leaderboard").json()
    assert board["sort"] == "bop24"
    got = {e["method"]: e for e in board["entries"]}
    for m in files:  # hidden GT: rounded to 0.01 like the AUCs
        assert got[m]["scores"]["bop24"] == round(want[m], 2)
    order = sorted(files, key=lambda m: -want[m])
    assert [e["method"] for e in board["entries"]] == order
    assert [got[m]["rank"] for m in order] == [1, 2]
    html = client.get("/splits/lmo").text
    assert "BOP24 AP" in html and "ranked by BOP24 mAP (%)" in html
    assert client.get("/splits/lmo?sort=bop19").status_code == 200
    sc = client.get(f"/api/v1/submissions/{ids['good']}/scores").json()
    assert sc["bop24"]["bop24_mAP"] == round(want["good"] / 100, 4)
    # the tiny split has no BOP columns and still ranks by IADD
    assert "BOP24 AP" not in client.get("/splits/tiny").text


def test_rank_by_bop_refused_without_tables(bundle, bundle_path, tmp_path):
    import pytest

    from u6d_bench.errors import U6DError
    from u6d_bench.leaderboard import ranking

    need = "tiny.u6d: --rank-by bop19: the BOP modes need the raw BOP tables"
    with pytest.raises(U6DError, match=need):
        ranking.check_rank_by("bop19", bundle)
    with pytest.raises(U6DError, match="unknown ranking metric"):
        ranking.check_rank_by("nope", bundle)
    assert ranking.check_rank_by("add", bundle) == "add"
    # the command line says it and registers nothing
    import subprocess

    data = tmp_path / "data"
    r = subprocess.run(lb_helpers.cli("add-split", str(bundle_path), "--rank-by", "bop24",
                                      "--data", str(data)),
                       capture_output=True, text=True, env=lb_helpers.env_for_subprocess(),
                       timeout=120)
    assert r.returncode != 0 and "raw BOP tables" in r.stderr and "Traceback" not in r.stderr
    assert not (data / "bundles").exists() or not any((data / "bundles").iterdir())


def test_runtime_and_scores_download(client, make_team, run_worker, bundle, tmp_path):
    h, token = make_team("alpha")
    good = lb_helpers.results_csv(bundle, tmp_path / "good.csv", noise_mm=1.0)
    r = upload(client, h, good, method="timed")
    sid = r.json()["id"]
    assert client.patch(f"/api/v1/submissions/{sid}", headers=h,
                        json={"public": False}).status_code == 200
    assert run_worker() == 1
    full = client.get(f"/api/v1/submissions/{sid}/scores", headers=h).json()
    t = full["mean_time_per_image_s"]
    assert t is not None and t > 0
    # the owner's web session (cookie) reads its private scores.json, like its charts
    page = client.get("/login")
    csrf = re.search(r'name="csrf" value="([^"]+)"', page.text).group(1)
    assert client.post("/login", data={"token": token, "csrf": csrf},
                       follow_redirects=False).status_code in (302, 303)
    html = client.get(f"/submissions/{sid}").text
    assert f"{t:.3g} s" in html and f'href="/api/v1/submissions/{sid}/scores"' in html
    assert client.get(f"/api/v1/submissions/{sid}/scores").json() == full
    board = client.get("/splits/tiny").text  # the team's own private row, with its time
    assert f'<td class="num">{t:.3g}</td>' in board
    client.cookies.clear()  # anyone else: the private submission does not exist
    assert client.get(f"/api/v1/submissions/{sid}/scores").status_code == 404


def test_submission_page_counts_errors_rank_of(client, make_team, run_worker, bundle, tmp_path,
                                               stack):
    from u6d_bench.leaderboard.storage.models import Split

    h, _ = make_team("alpha")
    a = lb_helpers.results_csv(bundle, tmp_path / "a.csv", noise_mm=2.0, drop=1)
    b = lb_helpers.results_csv(bundle, tmp_path / "b.csv", noise_mm=9.0, seed=3)
    with open(a, "rb") as f:
        ra = client.post("/api/v1/submissions", headers=h,
                         data={"split": "tiny", "method": "a", "description": "line one\nline two"},
                         files={"file": ("a.csv", f, "text/csv")})
    sid = ra.json()["id"]
    upload(client, h, b, method="b")
    assert run_worker() == 2
    html = client.get(f"/submissions/{sid}").text
    assert re.search(r'rank <strong id="rank">1</strong> of 2', html)
    assert "line one\nline two" in html  # .description { white-space: pre-line }
    assert "white-space: pre-line" in client.get("/static/style.css").text
    c = client.get(f"/api/v1/submissions/{sid}/scores").json()["counts"]
    assert c["missing"] == 1
    assert (f'{c["gt"]} GT instances · {c["matched"]} matched · 1 missing · '
            f'{c["extra"]} extra') in html
    # hidden GT (the default): no error is shown; public GT: the median errors, mm
    assert 'id="median-error"' not in html
    with stack[2]() as s:
        s.query(Split).update({"gt_hidden": False})
        s.commit()
    full = client.get(f"/api/v1/submissions/{sid}/scores").json()
    html = client.get(f"/submissions/{sid}").text
    med = full["metrics"]["IADD"]["median_error"] * 1000
    assert 'id="median-error"' in html and f"{med:.2f}" in html
    # the ranking shows the sorted metric's mean per object
    mean = full["metrics"]["ADD"]["auc_mean_per_object"]
    rows = _rows(client.get("/splits/tiny?sort=add").text)
    assert f'<td class="num">{mean:.2f}</td>' in rows["a"]
    assert "ADD mean/object" in client.get("/splits/tiny?sort=add").text


def test_team_filter_and_pages(client, make_team, run_worker, bundle, tmp_path, monkeypatch):
    from u6d_bench.leaderboard import board

    ha, _ = make_team("alpha")
    hb, _ = make_team("beta & co")
    for i, (h, m) in enumerate(((ha, "a1"), (hb, "b1"), (ha, "a2"))):
        p = lb_helpers.results_csv(bundle, tmp_path / f"{m}.csv", noise_mm=1.0 + 4 * i, seed=i)
        assert upload(client, h, p, method=m).status_code == 202
    assert run_worker() == 3
    monkeypatch.setattr(board, "PER_PAGE", 2)
    html = client.get("/splits/tiny").text
    assert set(_rows(html)) == {"a1", "b1"} and "page 1 of 2" in html
    assert "page=2" in html
    html = client.get("/splits/tiny?page=2").text
    assert set(_rows(html)) == {"a2"}
    # past the end: the last page
    assert set(_rows(client.get("/splits/tiny?page=99").text)) == {"a2"}
    # one team's rows, with their ranks in the whole ranking; the name is escaped
    html = client.get("/splits/tiny", params={"team": "beta & co"}).text
    rows = _rows(html)
    assert set(rows) == {"b1"} and "<td>2" in rows["b1"]
    assert "team beta &amp; co: 1 entries" in html
    assert "team=beta+%26+co" in html or "team=beta%20%26%20co" in html
    assert client.get("/splits/tiny?page=0").status_code == 422
