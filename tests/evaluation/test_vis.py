"""u6d-vis on the synthetic benchmark: overlays match the GT masks, the gallery is complete,
hidden GT stays hidden, and missing images give a clear error."""

from __future__ import annotations

import dataclasses
import json
import re
import shutil

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image
from scipy.spatial.transform import Rotation

from u6d_bench.datasets.base import open_dataset
from u6d_bench.errors import U6DError
from u6d_bench.evaluation.vis import draw, make_gallery
from u6d_bench.evaluation.vis.gallery import MeshCache, parse_image_ids
from u6d_bench.evaluation.vis.symmetric import _mean_dist, nearest_symmetric_pose
from u6d_bench.metrics.iadd import iadd
from u6d_bench.records import ResultTable
from u6d_bench.results import write_results
from u6d_bench.symmetry.spec import SymmetrySpec

#: One noise-free synthetic scene, two frames (tests/conftest.py: dataset_tree, dataset_bundle).
DATASET_TREE = "synth-clean"


@pytest.fixture(scope="module")
def synth(dataset_tree, dataset_bundle, tmp_path_factory):
    """The scene, its bundle, a result file and a folder for the galleries."""
    tmp = tmp_path_factory.mktemp("vis")
    tree, bundle = dataset_tree.root, dataset_bundle
    ds = open_dataset("synthetic", tree)
    g = bundle.gt
    rng = np.random.default_rng(1)
    R, t = g.R.copy(), g.t_m.copy()
    wrong = np.arange(len(g)) % 2 == 1  # every other estimate is off by ~2-4 cm
    t[wrong] += rng.normal(size=(int(wrong.sum()), 3)) * 0.02
    R[wrong] = Rotation.from_rotvec(rng.normal(size=(int(wrong.sum()), 3)) * 0.4).as_matrix() @ R[
        wrong]
    keep = np.arange(len(g)) != 0  # one GT instance without an estimate
    n = int(keep.sum())
    table = ResultTable(scene_id=g.scene_id[keep], im_id=g.im_id[keep], obj_id=g.obj_id[keep],
                        score=rng.uniform(0.2, 1.0, n), R=R[keep], t_m=t[keep],
                        time_s=np.full(n, 0.1), line=np.arange(2, n + 2))
    csv = write_results(tmp / "res.csv", table)
    return {"tmp": tmp, "tree": tree, "ds": ds, "bundle": bundle, "table": table, "csv": csv}


def _scene_gt(tree, im):
    doc = json.loads((tree / "test" / "000000" / "scene_gt.json").read_text())
    return doc[str(im)]


def test_perfect_estimate_covers_the_gt_mask_and_a_wrong_one_does_not(synth):
    tree, ds = synth["tree"], synth["ds"]
    frame = next(iter(ds.frames()))
    meshes = MeshCache(ds.objects())
    good, bad = [], []
    for k, g in enumerate(_scene_gt(tree, frame.im_id)):
        gt_mask = np.asarray(Image.open(
            tree / "test" / "000000" / "mask" / f"{frame.im_id:06d}_{k:06d}.png")) > 0
        R = np.array(g["cam_R_m2c"], dtype=float).reshape(1, 3, 3)
        t = np.array(g["cam_t_m2c"], dtype=float).reshape(1, 3) / 1000.0
        mesh = [meshes(g["obj_id"])]
        perfect = draw.render_poses(mesh, R, t, frame.K, frame.width, frame.height)
        good.append(draw.mask_iou(perfect.silhouettes[0], gt_mask))
        R_off = Rotation.from_rotvec([0.0, 0.5, 0.0]).as_matrix() @ R
        wrong = draw.render_poses(mesh, R_off, t + [0.02, 0.0, 0.0], frame.K, frame.width,
                                  frame.height)
        bad.append(draw.mask_iou(wrong.silhouettes[0], gt_mask))
        # The overlay paints exactly the silhouette (fill) and its outline, nothing else.
        img = np.full((frame.height, frame.width, 3), 128, dtype=np.uint8)
        painted = (draw.overlay(img, perfect) != img).any(axis=2)
        assert draw.mask_iou(painted, perfect.silhouettes[0]) > 0.99
    assert min(good) > 0.95, good
    assert max(bad) < 0.95, bad


def test_gallery_references_every_png_and_sorts_the_worst(synth):
    out = synth["tmp"] / "g1"
    g = make_gallery(synth["bundle"], synth["table"], out, worst=4, images=["0/0"],
                     symmetric=True)
    page = g.index.read_text()
    refs = re.findall(r'<img src="([^"]+)"', page)
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert sorted(refs) == pngs and len(pngs) == 5
    assert "<script" not in page
    crops = [p for p in g.panels if "worst" in p.title]
    errs = [float(p.rows[0]["IADD (mm)"]) for p in crops]
    assert errs == sorted(errs, reverse=True) and errs[0] > 5.0
    # GT row 0 (image 0/0) has no estimate: the whole-image table lists it as missing.
    whole = g.panels[0]
    missing = [r for r in whole.rows if r["IADD (mm)"] == "missing"]
    assert len(missing) == 1 and missing[0]["score"] == "-"
    assert len(whole.rows) == int(((synth["bundle"].gt.scene_id == 0)
                                   & (synth["bundle"].gt.im_id == 0)).sum())
    # The result file's own line numbers are shown.
    lines = {r["line"] for p in g.panels for r in p.rows} - {"-"}
    assert lines <= {str(x) for x in synth["table"].line}


def test_cli_writes_the_gallery_and_a_missing_dataset_says_pass_data(synth):
    r = CliRunner().invoke(__import__("u6d_bench.cli.vis", fromlist=["main"]).main, [
        str(synth["csv"]), "--bundle", str(synth["bundle"].path), "-o",
        str(synth["tmp"] / "g2"), "--random", "1", "--seed", "3"])
    assert r.exit_code == 0, r.output
    assert (synth["tmp"] / "g2" / "index.html").is_file()
    r = CliRunner().invoke(__import__("u6d_bench.cli.vis", fromlist=["main"]).main, [
        str(synth["csv"]), "--bundle", str(synth["bundle"].path), "-o",
        str(synth["tmp"] / "g3"), "--data", str(synth["tmp"] / "nowhere")])
    assert r.exit_code == 2
    # --data was passed: the error says what was missing instead of asking for it again
    assert "nowhere is not a folder" in r.output and "pass --data" not in r.output
    assert "Traceback" not in r.output


def test_bundle_without_a_dataset_folder_names_the_fix(synth):
    b = synth["bundle"]
    man = {k: v for k, v in b.manifest.items() if k != "source_root"}
    with pytest.raises(U6DError, match="carries poses and cameras only.*pass --data"):
        make_gallery(dataclasses.replace(b, manifest=man), synth["table"],
                     synth["tmp"] / "g4", images=["0/0"])


def test_depth_is_shaded_where_there_is_no_colour_and_neither_is_an_error(synth, tmp_path):
    tree = tmp_path / "tree"
    shutil.copytree(synth["tree"], tree)
    shutil.rmtree(tree / "test" / "000000" / "rgb")
    g = make_gallery(synth["bundle"], synth["table"], tmp_path / "g", data_root=tree,
                     images=["0/0"])
    pic = np.asarray(Image.open(tmp_path / "g" / g.panels[0].png))
    assert pic.shape[2] == 3
    shutil.rmtree(tree / "test" / "000000" / "depth")
    with pytest.raises(U6DError, match="no colour or depth image .*000000.png") as e:
        make_gallery(synth["bundle"], synth["table"], tmp_path / "g2", data_root=tree,
                     images=["0/0"])
    assert "pass --data" not in str(e.value) + (e.value.hint or "")


def test_worst_chooses_among_the_images_on_disk_and_counts_the_skipped(synth, tmp_path):
    tree = tmp_path / "tree"
    shutil.copytree(synth["tree"], tree)
    b, table = synth["bundle"], synth["table"]
    full = make_gallery(b, table, tmp_path / "all", data_root=tree, worst=len(b.gt))
    order = [(p.title.split("scene ")[1]) for p in full.panels]  # "0 image k", worst first
    gone = int(order[0].split("image ")[1])  # the image of the worst instance
    for sub in ("rgb", "depth"):
        for f in (tree / "test" / "000000" / sub).glob(f"{gone:06d}.*"):
            f.unlink()
    g = make_gallery(b, table, tmp_path / "part", data_root=tree, worst=2)
    assert len(g.panels) == 2 and all(f"image {gone}" not in p.title for p in g.panels)
    assert [p.title.split(":")[0] for p in g.panels] == ["#1 worst IADD", "#2 worst IADD"]
    kept = [k for k, o in enumerate(order) if not o.endswith(f"image {gone}")]
    n_worse = kept[1] - 1  # instances of the gone image ranked above the 2nd one drawn
    assert len(g.skipped) == n_worse >= 1 and g.skipped[0][:2] == (0, gone)
    vis = __import__("u6d_bench.cli.vis", fromlist=["main"]).main
    r = CliRunner().invoke(vis, [str(synth["csv"]), "--bundle", str(b.path), "-o",
                                 str(tmp_path / "cli"), "--data", str(tree), "--worst", "2"])
    assert r.exit_code == 0, r.output
    assert f"--worst: skipped {n_worse} worse instance(s) whose image is not on disk" in r.output
    # no image left: the error names a missing file, not "pass --data"
    for f in (tree / "test" / "000000").glob("*/*.png"):
        f.unlink()
    with pytest.raises(U6DError, match=r"none of the \d+ matched instances has its image "
                                       r"on disk \(e.g. .*\.png\)") as e:
        make_gallery(b, table, tmp_path / "none", data_root=tree, worst=2)
    assert "pass --data" not in (e.value.hint or "")


def test_labels_are_placed_without_overlap():
    anchors = [(100, 50)] * 6 + [(0, 0), (630, 470)]
    sizes = [(120, 19)] * 8
    spots = draw.place_labels(anchors, sizes, 640, 480)
    boxes = [(x, y, x + w, y + h) for (x, y), (w, h) in zip(spots, sizes)]
    for k, a in enumerate(boxes):
        assert 0 <= a[0] and a[2] <= 640 and 0 <= a[1] and a[3] <= 480
        for b in boxes[k + 1:]:
            assert a[2] <= b[0] or b[2] <= a[0] or a[3] <= b[1] or b[3] <= a[1], (a, b)
    assert spots[0] == (100, 50)  # the first keeps its anchor
    assert all(abs(y - 50) <= 3 * 20 + 3 for x, y in spots[:6])  # the others stay near it
    # drawn: six labels at one anchor give six separate dark boxes
    img = np.full((480, 640, 3), 255, np.uint8)
    out = draw.draw_labels(img, [((100, 50), f"object {k} 0.9") for k in range(6)])
    dark_rows = (out[:, 100:110] == 0).all(axis=(1, 2))
    runs = np.flatnonzero(np.diff(dark_rows.astype(int)) == 1)
    assert len(runs) + int(dark_rows[0]) >= 3


def _count(png, color):
    a = np.asarray(Image.open(png))[..., :3]
    return int((a == np.array(color, dtype=np.uint8)).all(axis=2).sum())


def test_hidden_gt_never_shows_gt_outlines_or_errors(synth):
    b = synth["bundle"]
    shown = make_gallery(b, synth["table"], synth["tmp"] / "g5", images=["0/0"],
                         symmetric=True)
    assert _count(shown.index.parent / shown.panels[0].png, draw.GT_COLOR) > 100
    hidden_b = dataclasses.replace(b, manifest={**b.manifest, "gt_hidden": True})
    hid = make_gallery(hidden_b, synth["table"], synth["tmp"] / "g6", images=["0/0"],
                       symmetric=True)
    png = hid.index.parent / hid.panels[0].png
    assert _count(png, draw.GT_COLOR) == 0 and _count(png, draw.SYM_COLOR) == 0
    assert _count(png, draw.EST_COLOR) > 100
    assert "IADD (mm)" not in hid.columns and "hidden" in hid.index.read_text()
    assert all(set(r) == {"object", "score", "line"} for r in hid.panels[0].rows)
    with pytest.raises(U6DError, match="hidden"):
        make_gallery(hidden_b, synth["table"], synth["tmp"] / "g7", worst=2)
    flag = make_gallery(b, synth["table"], synth["tmp"] / "g8", images=["0/0"], hide_gt=True)
    assert _count(flag.index.parent / flag.panels[0].png, draw.GT_COLOR) == 0


def test_bad_selections_are_refused(synth):
    with pytest.raises(U6DError, match="SCENE/IM"):
        parse_image_ids(["12"])
    with pytest.raises(U6DError, match="not in split"):
        make_gallery(synth["bundle"], synth["table"], synth["tmp"] / "g9", images=["7/7"])
    with pytest.raises(U6DError, match="not in metres"):
        make_gallery(synth["bundle"], synth["table"], synth["tmp"] / "g9", metric="MSPD")


FLIP = np.diag([1.0, -1.0, -1.0, 1.0])


@pytest.mark.parametrize("spec", [
    SymmetrySpec.none(), SymmetrySpec.finite([FLIP]),
    SymmetrySpec.continuous([0, 0, 1], [0.01, 0.0, 0.0]),
    SymmetrySpec.continuous([0, 1, 1], [0.0, 0.01, 0.0]),
    SymmetrySpec.continuous([0, 0, 1], [0.0, 0.0, 0.0], [FLIP]),
], ids=["C1", "C2", "C-inf", "C-inf-tilted", "D-inf"])
def test_the_symmetric_copy_is_the_one_iadd_measures(spec):
    rng = np.random.default_rng(2)
    pts = rng.normal(size=(300, 3)) * [0.03, 0.02, 0.05]
    B = 12
    R_e = Rotation.random(B, random_state=1).as_matrix()
    R_g = Rotation.random(B, random_state=2).as_matrix()
    t_e = rng.normal(size=(B, 3)) * 0.02 + [0, 0, 0.7]
    t_g = rng.normal(size=(B, 3)) * 0.02 + [0, 0, 0.7]
    R, t = nearest_symmetric_pose(R_e, t_e, R_g, t_g, pts, spec)
    np.testing.assert_allclose(_mean_dist(R_e, t_e, R, t, pts),
                               iadd(R_e, t_e, R_g, t_g, pts, spec), atol=1e-9)
    # The copy is the GT moved by a symmetry: the points' set as seen is unchanged.
    assert np.allclose(np.linalg.det(R), 1.0)


def test_sphere_copy_takes_the_estimates_orientation():
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(200, 3)) * 0.03
    spec = SymmetrySpec.sphere(pts.mean(axis=0))
    R_e, R_g = Rotation.random(4, random_state=4).as_matrix(), np.repeat(np.eye(3)[None], 4, 0)
    t_e, t_g = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    R, t = nearest_symmetric_pose(R_e, t_e, R_g, t_g, pts, spec)
    np.testing.assert_allclose(R, R_e, atol=1e-12)
    np.testing.assert_allclose(_mean_dist(R_e, t_e, R, t, pts),
                               iadd(R_e, t_e, R_g, t_g, pts, spec), atol=1e-12)
