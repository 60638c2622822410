"""u6d-predict --masks-out: the baselines' 2D stage as BOP COCO result JSON."""

from __future__ import annotations

import json

import numpy as np
from click.testing import CliRunner

from u6d_bench.baselines.segments import Segment, coco_records, mask_of_points
from u6d_bench.cli.predict import main as predict
from u6d_bench.results.coco_json import read_coco_results

from ._scenes import write_bop_tree
from .test_predict import FAST


def test_mask_of_points_inverts_backproject():
    from u6d_bench.baselines.scene import backproject

    rng = np.random.default_rng(0)
    K = np.array([[500.0, 0, 160], [0, 510.0, 120], [0, 0, 1]])
    depth = np.where(rng.random((240, 320)) < 0.3, rng.uniform(0.3, 2.0, (240, 320)), 0.0)
    sel = rng.random((240, 320)) < 0.5
    pts, _ = backproject(depth, K, mask=sel)
    assert (mask_of_points(pts, K, depth.shape) == (sel & (depth > 0))).all()
    assert not mask_of_points(-pts, K, depth.shape).any()  # behind the camera


def test_coco_records_skip_empty_segments():
    m = np.zeros((4, 5), bool)
    m[1:3, 2:4] = True
    recs = coco_records(1, 2, [Segment(7, 0.5, m), Segment(8, 0.9, np.zeros((4, 5), bool))], 0.3)
    assert len(recs) == 1 and recs[0]["bbox"] == [2, 1, 2, 2]
    assert recs[0]["segmentation"]["size"] == [4, 5]


def test_dbscan_icp_writes_valid_masks_and_resumes(tmp_path):
    from u6d_bench.datasets.base import open_dataset
    from u6d_bench.datasets.build import build_bundle

    root = tmp_path / "blobs"
    write_bop_tree(root, n_images=2)
    bundle = build_bundle(open_dataset("bop", root), tmp_path / "blobs.u6d")
    out, masks = tmp_path / "r.csv", tmp_path / "m.json"
    args = ["--method", "dbscan-icp", "--dataset", "bop", "--data", str(root), "--bundle",
            str(bundle.path), "-o", str(out), "--no-progress", *FAST]
    res = CliRunner().invoke(predict, [*args, "--masks-out", str(masks), "--limit", "1"])
    assert res.exit_code == 0, res.output
    sizes = {(int(s), int(i)): (int(h), int(w)) for s, i, w, h in zip(
        bundle.images.scene_id, bundle.images.im_id, bundle.images.width, bundle.images.height)}
    first = json.loads(masks.read_text())
    rep = read_coco_results(masks, task="segm", image_sizes=sizes, obj_ids=bundle.objects)
    assert rep.ok and rep.records and len(first) == len(rep.records)
    n_rows = len(out.read_text().splitlines()) - 1
    assert len(first) == n_rows  # one segment per estimate
    # resuming with --masks-out keeps the first image's masks and adds the second's
    res = CliRunner().invoke(predict, [*args, "--masks-out", str(masks)])
    assert res.exit_code == 0, res.output
    both = json.loads(masks.read_text())
    assert both[: len(first)] == first and len(both) > len(first)
    assert {r["image_id"] for r in both} == set(bundle.images.im_id.tolist())
    # a run resumed with --masks-out whose first part had none is refused, naming the fix
    out2 = tmp_path / "r2.csv"
    CliRunner().invoke(predict, [*args[:-len(FAST) - 3], "-o", str(out2), "--no-progress",
                                 *FAST, "--limit", "1"])
    res = CliRunner().invoke(predict, [*args[:-len(FAST) - 3], "-o", str(out2), "--no-progress",
                                       *FAST, "--masks-out", str(tmp_path / "m2.json")])
    assert res.exit_code != 0 and "--overwrite" in res.output
