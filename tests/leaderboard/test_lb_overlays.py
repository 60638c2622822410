"""Worst-case overlays on the submission page (issue 19): served as PNG for a public-GT
split whose images the server was told are public, with the estimate only; 404 without
images, on a hidden-GT split, and for another team's private submission."""

from __future__ import annotations

import time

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


def _stack(tmp_path, tree_bundle, *, images: bool, gt_hidden: bool, **engine_kw):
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
    engine = make_engine(st.database_url, **engine_kw)
    migrate.upgrade(engine, lock_dir=st.data_dir)
    sm = make_sessionmaker(engine)
    with sm() as s:
        sp = repo.add_split(s, st.bundle_dir, tree_bundle["bundle_path"])
        sp.quota_per_day, sp.gt_hidden = 10**6, gt_hidden
        teams = [repo.create_team(s, n)[1] for n in ("ov-a", "ov-b")]
        s.commit()
    client = TestClient(app_module.create_app(st, engine=engine),
                        raise_server_exceptions=False)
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


def test_concurrent_overlays_never_exhaust_the_pool(tmp_path, tree_bundle, monkeypatch):
    """H5: 45 overlay requests at once (both submissions, every k), on SQLite's default
    pool (5 + 10 connections, 10 s checkout): while the render is held back, every one
    of the 45 waits for it with no database connection checked out, the site's pages
    answer 200 meanwhile, and once the render is let go all 45 get their PNG, none a
    500. At 59e6042 each request waited for the render lock with its session's
    connection, so 15 held the pool and the rest (pages included) timed out into 500."""
    import threading
    from concurrent.futures import ThreadPoolExecutor

    from u6d_bench.evaluation.vis import worst as worst_mod
    from u6d_bench.leaderboard import overlays

    gate, arrived, renders, lock = threading.Event(), [0], [0], threading.Lock()
    real_render, real_submit = worst_mod.worst_estimate_crops, overlays.OverlayRenderer.submit

    def held(*a, **kw):  # the render waits until the test lets it go (no timing)
        assert gate.wait(300), "the test never let the render go"
        renders[0] += 1
        return real_render(*a, **kw)

    def counted(self, job):  # a request that reached the executor (it waits from here)
        with lock:
            arrived[0] += 1
        return real_submit(self, job)

    monkeypatch.setattr(worst_mod, "worst_estimate_crops", held)
    monkeypatch.setattr(overlays.OverlayRenderer, "submit", counted)
    client, heads, (pub, priv), st = _stack(tmp_path, tree_bundle, images=True,
                                            gt_hidden=False)
    app_state = client.app.state
    app_state.overlays.wait_s = 600.0  # long enough that no request is told to come back
    pool = app_state.engine.pool
    urls = [f"/submissions/{sid}/worst/{k}.png" for sid in (pub, priv) for k in range(4)]
    urls = (urls * 6)[:45]
    with ThreadPoolExecutor(len(urls)) as ex:
        futs = [ex.submit(client.get, u, headers=heads[0]) for u in urls]
        for _ in range(1200):  # until all 45 wait for the render (a deadlock guard only)
            if arrived[0] >= len(urls) or any(f.done() for f in futs):
                break
            time.sleep(0.05)
        try:
            assert arrived[0] == len(urls), (arrived[0], [f.result().status_code
                                                          for f in futs if f.done()])
            assert pool.checkedout() == 0, pool.status()  # 45 waiting, no connection held
            for u in (f"/submissions/{pub}", f"/splits/{tree_bundle['bundle'].split}",
                      "/", f"/api/v1/submissions/{pub}") * 2:
                r = client.get(u, headers=heads[0])
                assert r.status_code == 200, (u, r.status_code, r.text[:300])
        finally:
            gate.set()
        res = [f.result() for f in futs]
    codes = [r.status_code for r in res]
    assert codes == [200] * len(urls), codes
    assert all(r.headers["content-type"] == "image/png" for r in res)
    assert pool.checkedout() == 0, pool.status()
    assert renders[0] == 2  # one render per submission, shared by its 22-23 requests
    for sid in (pub, priv):
        assert len([f for f in overlays.files_of(st.data_dir / "overlays", sid)
                    if f.suffix == ".png"]) == 4


def test_deleting_a_submission_deletes_its_overlays(tmp_path, tree_bundle):
    """L4: the cached PNGs of a deleted submission go with it (they outlived it), by the
    API and by the page's form."""
    import re

    from u6d_bench.leaderboard import overlays

    client, heads, (pub, priv), st = _stack(tmp_path, tree_bundle, images=True,
                                            gt_hidden=False)
    cache = st.data_dir / "overlays"
    for sid in (pub, priv):
        assert client.get(f"/submissions/{sid}/worst/0.png", headers=heads[0]).status_code \
            == 200
        assert overlays.files_of(cache, sid)
    assert client.delete(f"/api/v1/submissions/{pub}", headers=heads[0]).status_code == 204
    assert overlays.files_of(cache, pub) == [] and overlays.files_of(cache, priv)
    # the web form: log in, then delete
    page = client.get("/login")
    csrf = re.search(r'name="csrf" value="([^"]+)"', page.text).group(1)
    token = heads[0]["Authorization"].split()[1]
    client.post("/login", data={"token": token, "csrf": csrf}, follow_redirects=False)
    csrf = re.search(r'name="csrf" value="([^"]+)"', client.get("/me").text).group(1)
    r = client.post(f"/submissions/{priv}/delete", data={"csrf": csrf},
                    follow_redirects=False)
    assert r.status_code == 303
    assert overlays.files_of(cache, priv) == []


def test_a_render_that_ends_after_the_delete_removes_its_files(tmp_path, tree_bundle):
    """The render asks whether its submission still exists after writing: a delete that
    committed meanwhile leaves no files behind."""
    from u6d_bench.leaderboard import overlays

    client, heads, (pub, _), st = _stack(tmp_path, tree_bundle, images=True,
                                         gt_hidden=False)
    sub = client.get(f"/api/v1/submissions/{pub}", headers=heads[0]).json()
    renderer = overlays.OverlayRenderer(st, exists=lambda sub_id: False)
    job = overlays.OverlayJob(pub, sub["sha256"], tree_bundle["bundle"].sha256,
                              float(sub["scored_at"]), st.images_root(tree_bundle["bundle"].split))
    with pytest.raises(overlays.Unavailable, match="deleted"):
        renderer.get(job, 0)
    assert overlays.files_of(st.data_dir / "overlays", pub) == []
