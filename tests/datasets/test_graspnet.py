"""GraspNet-1Billion loader on a miniature tree in the real layout."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.io

from tests.datasets._dataset_trees import GRASPNET_NOMINAL_K, graspnet_camK, write_graspnet_xml
from u6d_bench.datasets.base import dataset_for_bundle, open_dataset
from u6d_bench.datasets.build import build_bundle
from u6d_bench.datasets.graspnet import GraspNetDataset
from u6d_bench.errors import U6DError, U6DWarning

#: The miniature tree of these tests (tests/conftest.py: dataset_tree, dataset_copy).
DATASET_TREE = "graspnet"


def _no_images(monkeypatch):
    import PIL.Image

    def boom(*a, **k):
        raise AssertionError("an image was read")

    monkeypatch.setattr(PIL.Image, "open", boom)


def test_frames_and_gt_match_the_files(dataset_tree, monkeypatch):
    root, truth = dataset_tree
    _no_images(monkeypatch)
    ds = open_dataset("graspnet", root, split="novel", scenes=[160, 161])
    assert ds.name == "novel" and ds.camera == "realsense"
    frames = list(ds.frames())
    assert [(f.scene_id, f.im_id) for f in frames] == [(s, i) for s in (160, 161) for i in range(3)]
    f = frames[4]
    assert f.width == 1280 and f.height == 720 and f.depth_scale_mm == 1.0
    # each scene's own camK.npy, not the nominal K (nor the first scene's)
    assert np.allclose(f.K, graspnet_camK("realsense", 161))
    assert np.allclose(frames[0].K, graspnet_camK("realsense", 160))
    assert np.abs(f.K - GRASPNET_NOMINAL_K["realsense"]).max() > 5
    assert f.rgb_path.as_posix().endswith("scenes/scene_0161/realsense/rgb/0001.png")
    assert f.mask_path.as_posix().endswith("realsense/label/0001.png")
    for fr in frames:
        got = ds.gt(fr)
        want = truth[("realsense", fr.scene_id, fr.im_id)]
        assert [g.obj_id for g in got] == [w[0] for w in want]  # 0-based ids
        for g, (_, R, t) in zip(got, want):
            assert np.allclose(g.R, R, atol=1e-6) and np.allclose(g.t_m, t)
            assert np.isnan(g.visib_fract)
    # the tree lists objects in other orders than the frames' cls_indexes: ids are not
    # mapped by position
    orders = {tuple(w[0] for w in truth[("realsense", s, i)]) for s in (160, 161) for i in range(3)}
    assert orders == {(0, 1), (1, 0)}
    assert ds.scene_object_ids(160) == [1, 0] and ds.scene_object_ids(161) == [0, 1]
    objs = ds.objects()
    assert sorted(objs) == [0, 1] and objs[0].units == "m"
    assert objs[1].mesh_path.as_posix().endswith("models/001/nontextured.ply")
    assert ds.disagreements == []


def test_gt_is_in_each_frames_camera_frame(dataset_tree):
    """graspnetAPI: align @ camera_poses[f] @ (object in frame f's camera) is the object in
    the table frame, the same for every frame of a static scene. The tree's camera poses
    are not identities, so a loader returning table-frame poses (or frame 0's camera for
    every frame) fails here."""
    root, _ = dataset_tree
    ds = GraspNetDataset(root, scenes=[160])
    cam = root / "scenes/scene_0160/realsense"
    cam_poses, align = np.load(cam / "camera_poses.npy"), np.load(cam / "cam0_wrt_table.npy")
    assert not np.allclose(cam_poses[1], np.eye(4)) and not np.allclose(align, np.eye(4))
    table: dict[int, list[np.ndarray]] = {}
    cam_frame: dict[int, list[np.ndarray]] = {}
    for f in ds.frames():
        for g in ds.gt(f):
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = g.R, g.t_m
            table.setdefault(g.obj_id, []).append(align @ cam_poses[f.im_id] @ T)
            cam_frame.setdefault(g.obj_id, []).append(T)
    for oid, Ts in table.items():
        assert all(np.allclose(T, Ts[0], atol=1e-5) for T in Ts)  # one static layout
        assert not np.allclose(cam_frame[oid][1], cam_frame[oid][0], atol=1e-3)  # camera moved
        assert cam_frame[oid][0][2, 3] > 0.3  # in front of the camera, unlike the table pose
        assert not np.allclose(Ts[0], cam_frame[oid][0], atol=1e-3)


def test_kinect_and_split_aliases(dataset_tree):
    root, _ = dataset_tree
    ds = GraspNetDataset(root, split="test_novel", camera="kinect", scenes=[160])
    assert ds.split == "novel" and ds.name == "novel-kinect"
    f = next(ds.frames())
    assert np.allclose(f.K, graspnet_camK("kinect", 160)) and f.camera == "kinect"


def test_all_split_is_scenes_0_to_189(dataset_tree):
    root, _ = dataset_tree
    ds = GraspNetDataset(root, split="all", scenes=[160, 161])
    assert ds.split == "all" and [f.scene_id for f in ds.frames()][::3] == [160, 161]
    with pytest.raises(U6DError, match=r"188 scene folder\(s\) of split 'all' are missing: "
                       r"scene_\{0-159, 162-189\}"):
        GraspNetDataset(root, split="all")


def test_meta_intrinsics_differing_from_camK_are_warned_about(dataset_copy):
    root, _ = dataset_copy
    meta = root / "scenes/scene_0161/realsense/meta"
    for name in ("0001.mat", "0002.mat"):
        d = scipy.io.loadmat(meta / name)
        d["intrinsic_matrix"] = GRASPNET_NOMINAL_K["realsense"]  # camK.npy is another K
        scipy.io.savemat(meta / name, {k: v for k, v in d.items() if not k.startswith("__")})
    ds = GraspNetDataset(root, scenes=[160, 161])
    with pytest.warns(U6DWarning) as record:
        for f in ds.frames():
            ds.gt(f)
    msgs = [str(w.message) for w in record if "intrinsic_matrix" in str(w.message)]
    assert len(msgs) == 1  # once per scene
    assert "scene_0161/realsense/meta/0001.mat: intrinsic_matrix (fx 927.17" in msgs[0]
    K = graspnet_camK("realsense", 161)
    assert f"camK.npy (fx {K[0, 0]:.2f} fy {K[1, 1]:.2f}" in msgs[0]
    assert "using camK.npy" in msgs[0]
    assert ds.intrinsics_disagreements == {161: [1, 2]}
    f = [f for f in ds.frames() if f.scene_id == 161][1]
    assert np.allclose(f.K, graspnet_camK("realsense", 161))  # camK.npy is used


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"split": "nvel"}, "unknown GraspNet split 'nvel'.*novel"),
        ({"camera": "zed"}, "unknown GraspNet camera 'zed'.*realsense or kinect"),
        ({}, r"28 scene folder\(s\) of split 'novel' are missing: scene_\{162-189\}.*--scenes"),
        ({"scenes": [100]}, r"scenes \[100\] are not in GraspNet split 'novel'"),
    ],
)
def test_bad_arguments(dataset_tree, kw, message):
    root, _ = dataset_tree
    with pytest.raises(U6DError, match=message):
        GraspNetDataset(root, **kw)


def test_missing_root(tmp_path):
    with pytest.raises(U6DError, match="graspnet dataset folder not found"):
        GraspNetDataset(tmp_path / "nope")
    with pytest.raises(U6DError, match="scenes folder not found"):
        GraspNetDataset(tmp_path)


def test_build_round_trip(dataset_tree, tmp_path):
    root, truth = dataset_tree
    ds = GraspNetDataset(root, split="novel", scenes=[160, 161])
    b = build_bundle(ds, tmp_path / "n.u6d", assume_asymmetric=True, n_points=500)
    assert b.split == "novel" and b.camera == "realsense" and b.source == "graspnet"
    assert len(b.images) == 6 and len(b.gt) == 12
    assert b.manifest["annotation_disagreements"] == 0
    assert b.manifest["scenes"] == "160-161"
    for k in range(len(b.gt)):
        s, i, o = int(b.gt.scene_id[k]), int(b.gt.im_id[k]), int(b.gt.obj_id[k])
        ((_, R, t),) = [w for w in truth[("realsense", s, i)] if w[0] == o]
        assert np.allclose(b.gt.R[k], R, atol=1e-6) and np.allclose(b.gt.t_m[k], t)
    assert b.objects[0].points.shape == (500, 3)
    # deterministic: building again gives identical bytes
    b2 = build_bundle(ds, tmp_path / "n2.u6d", assume_asymmetric=True, n_points=500)
    assert (tmp_path / "n.u6d").read_bytes() == (tmp_path / "n2.u6d").read_bytes()
    assert b2.sha256 == b.sha256
    # the bundle reopens its own subset of the tree (u6d-predict reads images through it)
    again = dataset_for_bundle(b)
    assert [(f.scene_id, f.im_id) for f in again.frames()] == [
        (int(s), int(i)) for s, i in zip(b.images.scene_id, b.images.im_id)
    ]


def test_xml_disagreement_is_reported(dataset_copy, tmp_path):
    root, truth = dataset_copy
    inst = truth[("realsense", 160, 1)]
    moved = [(o, R, t + (np.array([0.01, 0, 0]) if o == 1 else 0)) for o, R, t in inst]
    (want,) = [t for o, _, t in inst if o == 1]
    write_graspnet_xml(root / "scenes/scene_0160/realsense/annotations/0001.xml", moved)
    ds = GraspNetDataset(root, scenes=[160])
    with pytest.warns(U6DWarning, match=r"0001\.xml \(object 1\).*10\.0 mm.*using the \.mat"):
        b = build_bundle(ds, tmp_path / "x.u6d", assume_asymmetric=True, n_points=100)
    assert b.manifest["annotation_disagreements"] == 1
    # the .mat pose is the one used
    k = np.flatnonzero((b.gt.im_id == 1) & (b.gt.obj_id == 1) & (b.gt.scene_id == 160))[0]
    assert np.allclose(b.gt.t_m[k], want)
    # and without the cross-check nothing is reported
    with warnings.catch_warnings():
        warnings.simplefilter("error", U6DWarning)
        ds = GraspNetDataset(root, scenes=[160], check_annotations=False)
        # with_masks=False: only the XML check is under test here
        build_bundle(ds, tmp_path / "y.u6d", assume_asymmetric=True, n_points=100,
                     with_masks=False)


def test_xml_object_set_disagreement(dataset_copy, tmp_path):
    root, truth = dataset_copy
    first = truth[("realsense", 160, 2)][:1]
    write_graspnet_xml(root / "scenes/scene_0160/realsense/annotations/0002.xml", first)
    ds = GraspNetDataset(root, scenes=[160])
    match = rf"objects differ: meta \.mat has \[0, 1\], XML has \[{first[0][0]}\]"
    with pytest.warns(U6DWarning, match=match):
        for f in ds.frames():
            ds.gt(f)


def test_corrupt_mat(dataset_copy, tmp_path):
    root, _ = dataset_copy
    p = root / "scenes/scene_161/realsense/meta/0002.mat".replace("scene_161", "scene_0161")
    p.write_bytes(p.read_bytes()[:60])
    ds = GraspNetDataset(root, scenes=[160, 161])
    with pytest.raises(U6DError, match=r"scene_0161/realsense/meta/0002\.mat: cannot read \.mat"):
        build_bundle(ds, tmp_path / "c.u6d", assume_asymmetric=True)
    assert not (tmp_path / "c.u6d").exists()
    assert not [p for p in tmp_path.iterdir() if p.suffix == ".tmp"]


def test_mat_with_wrong_shapes_and_ids(dataset_copy, tmp_path):
    root, _ = dataset_copy
    meta = root / "scenes/scene_0160/realsense/meta"
    scipy.io.savemat(meta / "0000.mat", {"poses": np.zeros((3, 4, 2)), "cls_indexes": [[1]]})
    ds = GraspNetDataset(root, scenes=[160])
    with pytest.raises(U6DError, match=r"0000\.mat: 'poses' has shape \(3, 4, 2\)"):
        ds.gt(next(ds.frames()))
    pose = np.concatenate([np.eye(3), [[0], [0], [0.5]]], axis=1)[:, :, None]
    scipy.io.savemat(meta / "0000.mat", {"poses": pose, "cls_indexes": [[9]]})
    with pytest.raises(U6DError, match=r"object 8.*object_id_list\.txt does not"):
        ds.gt(next(ds.frames()))
    scipy.io.savemat(meta / "0000.mat", {"poses": pose * [[[2]]], "cls_indexes": [[1]]})
    with pytest.raises(U6DError, match="not a rotation matrix"):
        ds.gt(next(ds.frames()))
    scipy.io.savemat(meta / "0000.mat", {"poses": pose, "cls_indexes": [[1]], "factor_depth": 10})
    with pytest.raises(U6DError, match="factor_depth is 10"):
        ds.gt(next(ds.frames()))


def test_object_without_model(dataset_copy, tmp_path):
    root, _ = dataset_copy
    (root / "models/001/nontextured.ply").unlink()
    ds = GraspNetDataset(root, scenes=[160])
    with pytest.raises(
        U6DError, match=r"models/001 \(object 1\): object has no model.*models\.zip"
    ):
        ds.objects()


def test_mm_translations_detected(dataset_copy, tmp_path):
    root, _ = dataset_copy
    meta = root / "scenes/scene_0160/realsense/meta"
    for p in meta.iterdir():
        d = scipy.io.loadmat(p)
        d["poses"][:, 3, :] *= 1000.0  # someone "converted" the translations to mm
        scipy.io.savemat(p, {k: v for k, v in d.items() if not k.startswith("__")})
    ds = GraspNetDataset(root, scenes=[160], check_annotations=False)
    with pytest.raises(U6DError, match=r"median GT distance .* translations look like mm"):
        build_bundle(ds, tmp_path / "mm.u6d", assume_asymmetric=True, n_points=100)
    assert not (tmp_path / "mm.u6d").exists()


def test_mm_model_detected(dataset_copy, tmp_path):
    import trimesh

    root, _ = dataset_copy
    p = root / "models/000/nontextured.ply"
    m = trimesh.load(p, process=False)
    m.apply_scale(1000.0)  # a model exported in mm
    p.write_bytes(trimesh.exchange.ply.export_ply(m))
    ds = GraspNetDataset(root, scenes=[160])
    with pytest.raises(U6DError, match=r"object 0.*diameter is .* looks like mm read as m"):
        build_bundle(ds, tmp_path / "mm.u6d", assume_asymmetric=True, n_points=100)


def test_missing_camK_falls_back_with_warning(dataset_copy, tmp_path):
    root, _ = dataset_copy
    (root / "scenes/scene_0160/kinect/camK.npy").unlink()
    ds = GraspNetDataset(root, scenes=[160], camera="kinect")
    with pytest.warns(U6DWarning, match="camK.npy: missing; using GraspNet's nominal kinect"):
        f = next(ds.frames())
    assert f.K[0, 0] == pytest.approx(631.55)
