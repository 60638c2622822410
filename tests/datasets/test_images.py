"""Image readers (colour, depth, labels, masks) of the GraspNet and BOP loaders."""

from __future__ import annotations

import numpy as np
import pytest

from tests.datasets._dataset_trees import make_bop, write_png
from u6d_bench.datasets.bop import BopDataset
from u6d_bench.datasets.graspnet import GraspNetDataset
from u6d_bench.datasets.images import read_depth_m, read_label, read_mask, read_rgb
from u6d_bench.errors import U6DError

#: GraspNet scene 160, two frames, realsense, images of frame 0 (tests/conftest.py:
#: dataset_tree, dataset_copy).
DATASET_TREE = "graspnet-images"


def test_graspnet_images(dataset_copy):
    gn = dataset_copy.root  # a copy: the test writes a broken colour image into it
    ds = GraspNetDataset(gn, scenes=[160])
    f0, f1 = list(ds.frames())
    rgb = read_rgb(f0)
    assert rgb.shape == (720, 1280, 3) and rgb.dtype == np.uint8 and rgb[5, 5, 0] == 90
    d = read_depth_m(f0)
    assert d.dtype == np.float32 and d[100, 100] == pytest.approx(0.8) and d[0, 0] == 0
    assert read_label(f0).max() == 1
    m = read_mask(f0, obj_id=0)  # GraspNet label = obj_id + 1
    assert m.sum() == 100 * 200 and not read_mask(f0, obj_id=1).any()
    # ds.mask takes the instance's index in gt(frame): the tree lists object 1 first
    k0, k1 = ([g.obj_id for g in ds.gt(f0)].index(o) for o in (0, 1))
    assert (k0, k1) == (1, 0)
    assert ds.mask(f0, k0).sum() == 100 * 200 and not ds.mask(f0, k1).any()
    with pytest.raises(U6DError, match=r"rgb/0001\.png: colour image not found"):
        read_rgb(f1)
    (f1.rgb_path).write_bytes(b"\x89PNG\r\n\x1a\nbroken")
    with pytest.raises(U6DError, match=r"0001\.png: cannot read colour image"):
        read_rgb(f1)


def test_bop_images_and_masks(tmp_path):
    make_bop(tmp_path / "ds", scenes=(1,), n_images=1, images=True, targets=True)
    f = next(BopDataset(tmp_path / "ds", targets=False).frames())
    assert read_rgb(f)[0, 0, 0] == 7
    assert read_depth_m(f)[0, 0] == pytest.approx(0.9)  # 9000 x 0.1 mm
    assert read_mask(f, instance=1).sum() == 200
    with pytest.raises(U6DError, match="per instance"):
        read_mask(f, obj_id=1)
    # with BOP19 targets only object 3 (scene_gt index 2) of image 0 remains: the loader
    # maps gt() positions to scene_gt indices for the mask file names
    m = np.zeros((480, 640), np.uint8)
    m[:3, :5] = 255
    write_png(f.mask_path / "000000_000002.png", m)
    ds = BopDataset(tmp_path / "ds")
    f = next(ds.frames())
    assert [g.obj_id for g in ds.gt(f)] == [3]
    assert ds.mask(f, 0).sum() == 15
    full = BopDataset(tmp_path / "ds", targets=False)
    assert full.mask(f, 1).sum() == 200 and full.mask(f, 2).sum() == 15
