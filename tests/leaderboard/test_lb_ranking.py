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
    from types import SimpleNamespace

    from u6d_bench.leaderboard import ranking

    class Res:
        n_resamples, seed, n_images = 4, 0, 3

    a = np.array([50.0, 51.0, 49.0, 50.5])
    packed = {k: json.dumps(ranking.pack_replicates({("IADD", "auc_pooled"): v}, Res))
              for k, v in (("a", a), ("b", a + [0.1, -0.1, 0.05, -0.05]), ("far", a - 10.0))}

    def sub(i, key, reps=None):
        return SimpleNamespace(id=i, scores_json="{}", replicates_json=reps or packed[key])

    marks = ranking.board_marks([(1, sub(1, "b")), (2, sub(2, "a")), (3, sub(3, "far"))],
                                "iadd", hidden=True)
    assert [marks[i]["tie"] for i in (1, 2, 3)] == [False, True, False]
    other = json.loads(packed["a"])
    other["seed"] = 1  # another resampling: not paired, never marked
    marks = ranking.board_marks([(1, sub(1, "a")), (2, sub(2, "a", json.dumps(other)))],
                                "iadd", hidden=True)
    assert not marks[2]["tie"]
    # unranked (private) rows are skipped: the comparison is with the ranked row above
    marks = ranking.board_marks([(1, sub(1, "far")), (None, sub(2, "a")), (2, sub(3, "far"))],
                                "iadd", hidden=True)
    assert marks[3]["tie"] and not marks[2]["tie"]
    assert ranking.unpack_replicates("not json", "iadd") is None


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
