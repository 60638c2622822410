"""Worst-case overlays on the submission page (issue 19): served as PNG for a public-GT
split whose images the server was told are public, with the estimate only; 404 without
images, on a hidden-GT split, and for another team's private submission."""

from __future__ import annotations

import lb_stack
import numpy as np
import pytest

lb_stack.require_stack()


#: A noise-free synthetic scene with images and meshes (tests/conftest.py: dataset_tree).
DATASET_TREE = "synth-clean"


@pytest.fixture(scope="module")
def tree_bundle(dataset_tree, dataset_bundle, tmp_path_factory):
    """The synthetic dataset tree, its bundle and two noisy result files."""
    from scipy.spatial.transform import Rotation

    from u6d_bench.records import ResultTable
    from u6d_bench.results import write_results

    tmp = tmp_path_factory.mktemp("overlays")
    tree, bundle = dataset_tree.root, dataset_bundle
    g = bundle.gt
    csvs = []
    for seed in (1, 2):  # two different files: the public and the private submission
        rng = np.random.default_rng(seed)
        R = Rotation.from_rotvec(rng.normal(size=(len(g), 3)) * 0.2).as_matrix() @ g.R
        t = g.t_m + rng.normal(size=(len(g), 3)) * 0.01
        table = ResultTable(scene_id=g.scene_id, im_id=g.im_id, obj_id=g.obj_id,
                            score=np.full(len(g), 0.9), R=R, t_m=t,
                            time_s=np.full(len(g), 0.1), line=np.arange(2, len(g) + 2))
        csvs.append(write_results(tmp / f"res{seed}.csv", table))
    return {"tree": tree, "bundle_path": bundle.path, "bundle": bundle, "csvs": csvs}


def _stack(tmp_path, tree_bundle, *, images: bool, gt_hidden: bool):
    from fastapi.testclient import TestClient
    from lb_scorer import scorer

    from u6d_bench.leaderboard import app as app_module
    from u6d_bench.leaderboard import migrate
    from u6d_bench.leaderboard.config import make_settings, parse_images
    from u6d_bench.leaderboard.storage import make_engine, make_sessionmaker
    from u6d_bench.leaderboard.storage import repository as repo
    from u6d_bench.leaderboard.worker import run_worker

    split = tree_bundle["bundle"].split
    imgs = parse_images([f"{split}={tree_bundle['tree']}"] if images else [])
    st = make_settings(tmp_path / "data", None, secret=b"s", images=imgs)
    engine = make_engine(st.database_url)
    migrate.upgrade(engine, lock_dir=st.data_dir)
    sm = make_sessionmaker(engine)
    with sm() as s:
        sp = repo.add_split(s, st.bundle_dir, tree_bundle["bundle_path"])
        sp.quota_per_day, sp.gt_hidden = 10**6, gt_hidden
        teams = [repo.create_team(s, n)[1] for n in ("ov-a", "ov-b")]
        s.commit()
    client = TestClient(app_module.create_app(st, engine=engine))
    heads = [{"Authorization": f"Bearer {tok}"} for tok in teams]
    ids = []
    for public, csv in zip(("true", "false"), tree_bundle["csvs"]):
        with open(csv, "rb") as f:
            r = client.post("/api/v1/submissions", headers=heads[0],
                            data={"split": split, "method": "m", "public": public},
                            files={"file": ("res.csv", f, "text/csv")})
        assert r.status_code in (200, 201, 202), r.text
        ids.append(r.json()["id"])
    run_worker(st, engine, scorer=scorer(), once=True)
    return client, heads, ids, st


def test_worst_overlay_is_an_estimate_only_png_on_a_public_split(tmp_path, tree_bundle):
    from io import BytesIO

    from PIL import Image

    from u6d_bench.evaluation.vis import draw

    client, heads, (pub, priv), st = _stack(tmp_path, tree_bundle, images=True,
                                            gt_hidden=False)
    page = client.get(f"/submissions/{pub}").text
    assert f"/submissions/{pub}/worst/0.png" in page
    r = client.get(f"/submissions/{pub}/worst/0.png")
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    pic = np.asarray(Image.open(BytesIO(r.content)).convert("RGB")).astype(int)
    assert pic.std() > 5  # not blank
    # the estimate's colour is drawn, the GT's never
    est = (np.abs(pic - np.array(draw.EST_COLOR)).sum(axis=2) < 30).sum()
    gt = (np.abs(pic - np.array(draw.GT_COLOR)).sum(axis=2) < 30).sum()
    assert est > 20 and gt == 0, (est, gt)
    # all four drawn from one evaluation and cached on disk
    n_gt = len(tree_bundle["bundle"].gt)
    assert len(list((st.data_dir / "overlays").glob(f"{pub}-*.png"))) == min(4, n_gt)
    assert client.get(f"/submissions/{pub}/worst/0.png").content == r.content
    assert client.get(f"/submissions/{pub}/worst/4.png").status_code == 422
    # the private one: its team sees it, the other team and anonymous visitors get 404
    assert client.get(f"/submissions/{priv}/worst/1.png", headers=heads[0]).status_code == 200
    assert client.get(f"/submissions/{priv}/worst/1.png", headers=heads[1]).status_code == 404
    assert client.get(f"/submissions/{priv}/worst/1.png").status_code == 404


def test_no_overlay_without_public_images(tmp_path, tree_bundle):
    client, _, (pub, _), _ = _stack(tmp_path, tree_bundle, images=False, gt_hidden=False)
    assert client.get(f"/submissions/{pub}/worst/0.png").status_code == 404
    assert "/worst/0.png" not in client.get(f"/submissions/{pub}").text


def test_no_overlay_on_a_hidden_gt_split(tmp_path, tree_bundle):
    client, _, (pub, _), _ = _stack(tmp_path, tree_bundle, images=True, gt_hidden=True)
    assert client.get(f"/submissions/{pub}/worst/0.png").status_code == 404
    assert "/worst/0.png" not in client.get(f"/submissions/{pub}").text


def test_images_setting_from_env_and_bad_items():
    from u6d_bench.errors import U6DError
    from u6d_bench.leaderboard.config import Settings, parse_images

    assert parse_images(["a=/x", "", " b = /y "]) == (("a", "/x"), ("b", "/y"))
    with pytest.raises(U6DError, match="SPLIT=ROOT"):
        parse_images(["no-root"])
    st = Settings(data_dir=__import__("pathlib").Path("."),
                  images=parse_images("s1=/d1;s2=/d2".split(";")))
    assert str(st.images_root("s2")) == "/d2" and st.images_root("s3") is None


def test_serve_refuses_a_bad_images_option(tmp_path):
    from click.testing import CliRunner

    from u6d_bench.cli.leaderboard import main

    r = CliRunner().invoke(main, ["serve", "--data", str(tmp_path / "d"), "--images", "nosplit"])
    assert r.exit_code != 0 and "SPLIT=ROOT" in r.output, r.output
