"""A 2D split (issue 26 §5): BOP COCO result uploads validated with bounds, scored by the
worker as ``u6d-eval --coco`` scores them, ranked by AP, coarsened on a hidden split."""

from __future__ import annotations

import gzip
import json
import subprocess
import warnings

import lb_helpers
import lb_stack
import numpy as np
import pytest

lb_stack.require_stack()
pytest.importorskip("pycocotools")


@pytest.fixture(scope="module")
def syn2d(tmp_path_factory):
    """A synthetic bundle with its 2D ground truth (2 scenes x 2 frames)."""
    from u6d_bench.datasets.base import open_dataset
    from u6d_bench.datasets.build import build_bundle
    from u6d_bench.datasets.synth.generate import make_synthetic

    tmp = tmp_path_factory.mktemp("lbcoco")
    make_synthetic(tmp / "syn", preset="tiny", seed=3, scenes=2, frames=2, noise=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return build_bundle(open_dataset("synthetic", tmp / "syn"), tmp / "syn2d.u6d")


def _records(bundle, *, drop_every: int = 0, shift: int = 0) -> list[dict]:
    """One detection per visible GT mask (its own mask, shifted ``shift`` px right), the
    ``drop_every``-th left out."""
    from u6d_bench.datasets.masks import load_coco_gt
    from u6d_bench.geometry.rle import encode_mask

    gt = load_coco_gt(bundle)
    out = []
    for k in range(len(gt.ann["obj_id"])):
        if not gt.ann["amodal"][k] or (drop_every and k % drop_every == 0):
            continue
        seg = gt.segmentation(k)
        h, w = seg["size"]
        c = np.asarray(seg["counts"], dtype=np.int64)
        flat = np.repeat(np.arange(len(c)) % 2 == 1, c)  # runs of 0s, 1s, ... column-major
        m = np.roll(flat.reshape(w, h).T, shift, axis=1)
        if not m.any():
            continue
        rows, cols = np.flatnonzero(m.any(1)), np.flatnonzero(m.any(0))
        out.append({"scene_id": int(gt.ann["scene_id"][k]), "image_id": int(gt.ann["im_id"][k]),
                    "category_id": int(gt.ann["obj_id"][k]), "score": 0.5 + 0.01 * (k % 7),
                    "bbox": [int(cols[0]), int(rows[0]), int(cols[-1] - cols[0] + 1),
                             int(rows[-1] - rows[0] + 1)],
                    "segmentation": encode_mask(m), "time": 0.25})
    return out


def _register(stack, settings, bundle, task="segm", name="syn2d", hidden=True):
    from u6d_bench.leaderboard import ranking
    from u6d_bench.leaderboard.storage import repository as repo

    with stack[2]() as s:
        sp = repo.add_split(s, settings.bundle_dir, bundle.path, name=name)
        sp.rank_by = ranking.check_rank_by(task, bundle)
        sp.gt_hidden = hidden
        sp.quota_per_day = 10**6
        s.commit()


def _post(client, h, path, split="syn2d", method="m"):
    with open(path, "rb") as f:
        return client.post("/api/v1/submissions", headers=h,
                           data={"split": split, "method": method},
                           files={"file": (path.name, f, "application/json")})


def test_segm_split_ranks_by_the_evaluators_ap(client, make_team, run_worker, stack,
                                               settings, syn2d, tmp_path):
    from u6d_bench.evaluation.coco import evaluate_coco_file

    _register(stack, settings, syn2d)
    h, _ = make_team("alpha")
    files = {"perfect": _records(syn2d), "shifted": _records(syn2d, shift=3),
             "half": _records(syn2d, drop_every=2)}
    paths, ids = {}, {}
    for m, recs in files.items():
        p = tmp_path / f"{m}.json"
        p.write_text(json.dumps(recs))
        paths[m] = p
        r = _post(client, h, p, method=m)
        assert r.status_code == 202, r.text
        ids[m] = r.json()["id"]
    # gzipped or re-spaced, the same detections are the same submission
    gz = tmp_path / "perfect.json.gz"
    gz.write_bytes(gzip.compress(json.dumps(files["perfect"], indent=1).encode()))
    again = _post(client, h, gz, method="perfect")
    assert again.status_code in (200, 202) and again.json()["id"] == ids["perfect"]
    assert run_worker() == 3
    want = {m: 100 * evaluate_coco_file(p, syn2d, "segm")[1]["AP"] for m, p in paths.items()}
    assert want["perfect"] == 100.0 and len(set(want.values())) == 3
    board = client.get("/api/v1/splits/syn2d/leaderboard").json()
    assert board["sort"] == "segm"
    order = sorted(want, key=lambda m: -want[m])
    assert [e["method"] for e in board["entries"]] == order
    got = {e["method"]: e for e in board["entries"]}
    for m in want:  # hidden GT: rounded to 0.01 % like the AUCs
        assert got[m]["scores"]["segm"] == round(want[m], 2)
        assert got[m]["scores"]["iadd"] is None and got[m]["scores"]["bbox"] is None
    assert [got[m]["rank"] for m in order] == [1, 2, 3]
    # the scores API: the toolkit's figures, rounded to 1e-4, nothing finer
    sc = client.get(f"/api/v1/submissions/{ids['shifted']}/scores").json()
    exact = evaluate_coco_file(paths["shifted"], syn2d, "segm")[1]
    for k in ("AP", "AP50", "AR100"):
        assert sc["coco"][k] == round(exact[k], 4)
    assert sc["gt_hidden"] is True and set(sc["coco"]["per_object_AP"]) == set(
        exact["per_object_AP"])
    html = client.get("/splits/syn2d").text
    assert "segm AP" in html and "COCO segmentation AP" in html and "IADD" not in html
    # the pose split beside it is untouched: no 2D column
    assert "segm AP" not in client.get("/splits/tiny").text


def test_bbox_split_public_gt_keeps_full_precision(client, make_team, run_worker, stack,
                                                   settings, syn2d, tmp_path):
    from u6d_bench.evaluation.coco import evaluate_coco_file

    _register(stack, settings, syn2d, task="bbox", name="syn2d", hidden=False)
    h, _ = make_team("alpha")
    p = tmp_path / "b.json"
    p.write_text(json.dumps(_records(syn2d, shift=2)))
    assert _post(client, h, p).status_code == 202
    assert run_worker() == 1
    want = 100 * evaluate_coco_file(p, syn2d, "bbox")[1]["AP"]
    e = client.get("/api/v1/splits/syn2d/leaderboard").json()["entries"][0]
    assert e["scores"]["bbox"] == pytest.approx(want, abs=1e-12)


@pytest.mark.parametrize("case", ["nested", "bomb", "rle-size", "csv", "unknown-image"])
def test_malformed_uploads_get_located_errors(case, client, make_team, stack, settings,
                                              syn2d, tmp_path, monkeypatch):
    from u6d_bench.leaderboard import coco_task

    _register(stack, settings, syn2d)
    h, _ = make_team("alpha")
    recs = _records(syn2d)
    p = tmp_path / "bad.json"
    parsed = []
    if case == "nested":
        p.write_text("[" * 100_000 + "]" * 100_000)
    elif case == "bomb":
        # [{},{},...]: 3 bytes of text per dict; refused from byte counts, never parsed
        monkeypatch.setattr(coco_task, "MAX_PARSE_BYTES", 10**6)
        p.write_bytes(b"[" + b",".join([b"{}"] * 50_000) + b"]")
        from u6d_bench.results import coco_json

        real = coco_json.read_coco_results
        monkeypatch.setattr(coco_json, "read_coco_results",
                            lambda *a, **k: parsed.append(1) or real(*a, **k))
    elif case == "rle-size":
        recs[2]["segmentation"]["size"] = [10, 10]  # another image's size
        p.write_text(json.dumps(recs))
    elif case == "csv":
        p = lb_helpers.results_csv(syn2d, tmp_path / "r.csv")  # a pose CSV: not JSON
    elif case == "unknown-image":
        recs[4]["image_id"] = 999
        p.write_text(json.dumps(recs))
    r = _post(client, h, p)
    assert r.status_code == 422, r.text
    doc = r.json()
    lines = {e["line"] for e in doc["errors"]}
    if case in ("rle-size", "unknown-image"):
        assert lines == {3 if case == "rle-size" else 5}, doc["errors"]
    else:
        assert lines == {0}, doc["errors"]
    if case == "bomb":
        assert not parsed and "GB" in doc["errors"][0]["message"]
    assert str(settings.data_dir) not in r.text
    assert client.get("/api/v1/submissions", headers=h).json() == []
    assert not [q for q in settings.tmp_dir.iterdir() if q.suffix != ".owner"]  # spool gone


def test_add_split_task(syn2d, bundle_path, tmp_path):
    """``add-split --task segm`` ranks by AP; a bundle without 2D GT is refused, naming
    the rebuild; --task with another --rank-by is refused."""
    data = tmp_path / "data"
    r = subprocess.run(lb_helpers.cli("add-split", str(syn2d.path), "--task", "segm",
                                      "--data", str(data)),
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "ranked by segm" in r.stdout
    r = subprocess.run(lb_helpers.cli("add-split", str(bundle_path), "--task", "bbox",
                                      "--data", str(data)),
                       capture_output=True, text=True)
    assert r.returncode != 0 and "2D ground truth" in r.stderr and "--with-masks" in r.stderr
    r = subprocess.run(lb_helpers.cli("add-split", str(syn2d.path), "--task", "segm",
                                      "--rank-by", "iadd", "--data", str(data)),
                       capture_output=True, text=True)
    assert r.returncode != 0 and "--rank-by" in r.stderr


def test_a_split_with_submissions_keeps_its_task(client, make_team, stack, settings, syn2d,
                                                 tmp_path):
    from click.testing import CliRunner

    from u6d_bench.cli.leaderboard import main as lb

    _register(stack, settings, syn2d, task="iadd", name="pose2")
    h, _ = make_team("alpha")
    p = lb_helpers.results_csv(syn2d, tmp_path / "r.csv")
    assert _post(client, h, p, split="pose2").status_code == 202
    args = ["add-split", str(syn2d.path), "--name", "pose2", "--data", str(settings.data_dir),
            "--db", settings.database_url]
    r = CliRunner().invoke(lb, [*args, "--task", "segm"])
    assert r.exit_code != 0 and "cannot change" in r.output and "--name" in r.output
    r = CliRunner().invoke(lb, [*args, "--task", "pose"])  # the same task: fine
    assert r.exit_code == 0, r.output
