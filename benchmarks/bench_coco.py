"""Scoring 100,000 masks: ``u6d-eval --coco segm`` against the toolkit's eval_bop22_coco.py.

    flock /tmp/u6d-heavy.lock python benchmarks/bench_coco.py [--images 1000] [--per-image 100]
                                                              [--work DIR] [--skip-toolkit]

Writes a BOP tree (the conformance tree's four models and camera, ``--images`` images of
640 x 480 in scenes of 100, five instances each with ``mask/`` and ``mask_visib/`` PNGs,
``scene_gt_info.json``, ``test_targets_bop19.json``) and one BOP COCO result file of
``--per-image`` detections per image (noisy shifted copies of the GT masks, compressed
RLE with boxes; 100,000 masks by default), then times, each as a new process:

- toolkit: ``scripts/calc_gt_coco.py`` (its GT, once per dataset) and
  ``scripts/eval_bop22_coco.py --ann_type=segm`` (the scoring), with BOP's pycocotools
  fork as the conformance test runs it (tests/conformance/test_coco_toolkit.py);
- ours: ``u6d-bench build bop`` (the bundle with its 2D GT, once per dataset) and
  ``u6d-eval results.json --bundle B --coco segm`` (reading, validating every record and
  RLE, scoring, writing scores.json).

Prints the table with the machine and ``uptime``, and the two APs (which must be equal).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

H, W = 480, 640
OBJS = (1, 10, 11, 20)
PER_SCENE = 100


def _uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _blob(rng, h, w, cy, cx) -> np.ndarray:
    yy, xx = np.ogrid[0:H, 0:W]
    return ((yy - cy) / max(h / 2, 0.5)) ** 2 + ((xx - cx) / max(w / 2, 0.5)) ** 2 <= 1.0


def write_tree(root: Path, n_images: int, seed: int = 0) -> dict:
    """The tree (module docstring); returns the toolkit's dataset facts."""
    from PIL import Image

    from tests.conformance.trees import K_LMO, lmo_like_tree

    lmo_like_tree(root)  # models, models_info, camera.json; its test/ is replaced
    import shutil

    shutil.rmtree(root / "test")
    rng = np.random.default_rng(seed)
    targets, scenes = [], []
    for first in range(0, n_images, PER_SCENE):
        s = len(scenes) + 1
        scenes.append(s)
        sdir = root / "test" / f"{s:06d}"
        (sdir / "mask").mkdir(parents=True)
        (sdir / "mask_visib").mkdir()
        gt, gti, cam = {}, {}, {}
        for im in range(min(PER_SCENE, n_images - first)):
            objs = rng.choice(OBJS, 5)
            gt[str(im)] = [{"cam_R_m2c": np.eye(3).ravel().tolist(),
                            "cam_t_m2c": [0.0, 0.0, 800.0], "obj_id": int(o)} for o in objs]
            info = []
            for k in range(5):
                hh, ww = rng.uniform(10, 150, 2)
                cy, cx = rng.uniform(20, H - 20), rng.uniform(20, W - 20)
                full = _blob(rng, hh * 1.3, ww * 1.3, cy, cx)
                vis = full & _blob(rng, hh, ww, cy + 3, cx - 2)
                Image.fromarray(full.astype(np.uint8) * 255).save(
                    sdir / "mask" / f"{im:06d}_{k:06d}.png")
                Image.fromarray(vis.astype(np.uint8) * 255).save(
                    sdir / "mask_visib" / f"{im:06d}_{k:06d}.png")
                v = float(vis.sum() / max(full.sum(), 1))
                info.append({"visib_fract": v, "px_count_visib": int(vis.sum())})
            gti[str(im)] = info
            cam[str(im)] = {"cam_K": K_LMO, "depth_scale": 1.0}
            for o in sorted(set(objs.tolist())):
                targets.append({"scene_id": s, "im_id": im, "obj_id": int(o),
                                "inst_count": int((objs == o).sum())})
        for name, doc in (("scene_gt", gt), ("scene_gt_info", gti), ("scene_camera", cam)):
            (sdir / f"{name}.json").write_text(json.dumps(doc))
    (root / "test_targets_bop19.json").write_text(json.dumps(targets))
    return {"obj_ids": list(OBJS), "symmetric_obj_ids": [10, 11, 20], "scene_ids": scenes,
            "im_size": [W, H]}


def write_results(root: Path, path: Path, per_image: int, seed: int = 1) -> int:
    """``per_image`` detections per image: shifted copies of its visible masks (scores
    from a small set: ties), some under the wrong object; returns the count."""
    from PIL import Image
    from pycocotools import mask as cmask

    rng = np.random.default_rng(seed)
    n = 0
    with open(path, "w") as f:
        f.write("[")
        for sdir in sorted((root / "test").iterdir()):
            s = int(sdir.name)
            gt = json.loads((sdir / "scene_gt.json").read_text())
            for im_key, insts in sorted(gt.items(), key=lambda kv: int(kv[0])):
                im = int(im_key)
                vis = [np.asarray(Image.open(sdir / "mask_visib" / f"{im:06d}_{k:06d}.png")) > 0
                       for k in range(len(insts))]
                stack = np.zeros((H, W, per_image), dtype=np.uint8, order="F")
                cats = []
                for d in range(per_image):
                    k = d % len(insts)
                    dy, dx = rng.integers(-8, 9, 2)
                    stack[:, :, d] = np.roll(vis[k], (int(dy), int(dx)), axis=(0, 1))
                    wrong = rng.uniform() < 0.2
                    cats.append(int(rng.choice(OBJS)) if wrong else int(insts[k]["obj_id"]))
                rles = cmask.encode(stack)
                boxes = cmask.toBbox(rles)
                t = round(0.1 + 0.001 * im, 4)
                for d, r in enumerate(rles):
                    rec = {"scene_id": s, "image_id": im, "category_id": cats[d],
                           "score": float(rng.choice((0.25, 0.5, 0.75, 0.9))),
                           "bbox": [float(v) for v in boxes[d]],
                           "segmentation": {"counts": r["counts"].decode("ascii"),
                                            "size": [H, W]}, "time": t}
                    f.write(("," if n else "") + json.dumps(rec))
                    n += 1
        f.write("]")
    return n


_TOOLKIT = """
import os, runpy, sys, time
if inp["pycoco"]:
    sys.path.insert(0, inp["pycoco"])
sys.path.insert(0, inp["copy"])
os.environ["BOP_PATH"] = inp["bop_path"]
scripts = os.path.join(inp["copy"], "scripts")
def run(script, args):
    saved = sys.argv
    sys.argv = [script] + args
    try:
        return runpy.run_path(os.path.join(scripts, script), run_name="__main__")
    finally:
        sys.argv = saved
t0 = time.perf_counter()
run("calc_gt_coco.py", ["--dataset", inp["name"], "--dataset_split", "test",
                        "--bbox_type", "amodal", "--datasets_path", inp["bop_path"]])
out["gt_s"] = time.perf_counter() - t0
t0 = time.perf_counter()
run("eval_bop22_coco.py", ["--result_filenames=" + inp["result"],
                           "--results_path=" + inp["results_path"],
                           "--eval_path=" + inp["eval_path"], "--ann_type=segm",
                           "--bbox_type=amodal"])
out["eval_s"] = time.perf_counter() - t0
"""


def run_toolkit(work: Path, facts: dict, name: str, result: str) -> dict:
    from tests.conformance.bop_pipeline import toolkit_copy
    from tests.conformance.test_coco_toolkit import _pycocotools_as_bop_runs_it
    from tests.conformance.toolkit import get_toolkit

    tk = get_toolkit()
    if isinstance(tk, str):
        raise SystemExit(f"the toolkit cannot run: {tk} (--skip-toolkit to time ours only)")
    copy = toolkit_copy(tk.dir, work, {name: facts})
    pycoco = _pycocotools_as_bop_runs_it(tk, work)
    (work / "eval").mkdir(exist_ok=True)
    t0, c0 = time.perf_counter(), _children_cpu()
    out = tk.call(_TOOLKIT, copy=str(copy), bop_path=str(work / "bop"), name=name,
                  pycoco=pycoco, result=result, results_path=str(work / "results"),
                  eval_path=str(work / "eval"), timeout=7200)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - c0
    stem = result.split(".")[0]
    scores = json.loads((work / "eval" / stem / "scores_bop22_coco_segm.json").read_text())
    return {"gt_s": float(out["gt_s"]), "eval_s": float(out["eval_s"]), "wall_s": wall,
            "cpu_s": cpu, "AP": scores["AP"]}


def _timed(cmd: list[str]) -> tuple[float, float]:
    t0, c0 = time.perf_counter(), _children_cpu()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stderr[-3000:]}")
    return time.perf_counter() - t0, _children_cpu() - c0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=int, default=1000)
    ap.add_argument("--per-image", type=int, default=100)
    ap.add_argument("--work", help="work folder (default: a temporary one)")
    ap.add_argument("--skip-toolkit", action="store_true")
    ap.add_argument("--inputs-only", action="store_true",
                    help="write the tree and the result file, time nothing (light on memory: "
                         "run it outside the heavy lock, then time under it)")
    args = ap.parse_args()
    work = Path(args.work or tempfile.mkdtemp(prefix="bench-coco-"))
    name = "u6dcocobench"
    root = work / "bop" / name
    up0 = _uptime()
    t0 = time.perf_counter()
    if not (root / "test_targets_bop19.json").is_file():
        facts = write_tree(root, args.images)
        (work / "facts.json").write_text(json.dumps(facts))
    facts = json.loads((work / "facts.json").read_text())
    result = f"bench_{name}-test.json"
    res_path = work / "results" / result
    if not res_path.is_file():
        res_path.parent.mkdir(parents=True, exist_ok=True)
        n = write_results(root, res_path, args.per_image)
    else:
        n = len(json.loads(res_path.read_text()))
    print(f"inputs: {n} masks in {args.images} images, {res_path.stat().st_size / 1e6:.0f} MB "
          f"of JSON ({time.perf_counter() - t0:.0f} s to write)", file=sys.stderr)
    if args.inputs_only:
        return
    bundle = work / "bench.u6d"
    bin_ = Path(sys.executable).parent
    bundle.unlink(missing_ok=True)
    build = _timed([str(bin_ / "u6d-bench"), "build", "bop", str(root), "-o", str(bundle),
                    "--with-masks"])
    ours = _timed([str(bin_ / "u6d-eval"), str(res_path), "--bundle", str(bundle), "--coco",
                   "segm", "--out", str(work / "ours")])
    ours_ap = json.loads((work / "ours" / "scores_coco_segm.json").read_text())["AP"]
    tk = None if args.skip_toolkit else run_toolkit(work, facts, name, result)
    print("| step | toolkit wall | ours wall (CPU) |")
    print("|---|---|---|")
    def cell(key: str) -> str:
        return "-" if tk is None else f"{tk[key]:.1f} s"

    print(f"| GT (calc_gt_coco.py / u6d-bench build bop --with-masks) | {cell('gt_s')} | "
          f"{build[0]:.1f} s ({build[1]:.1f} s) |")
    print(f"| scoring {n} masks (eval_bop22_coco.py / u6d-eval --coco segm) | "
          f"{cell('eval_s')} | {ours[0]:.1f} s ({ours[1]:.1f} s) |")
    if tk is not None:
        print(f"\nAP: toolkit {tk['AP']!r}, ours {ours_ap!r} "
              f"({'equal' if tk['AP'] == ours_ap else 'DIFFERENT'}); toolkit process "
              f"{tk['wall_s']:.1f} s wall, {tk['cpu_s']:.1f} s CPU")
    print(f"\n({platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"{platform.platform()}, Python {platform.python_version()}; uptime at the start: "
          f"{up0}; at the end: {_uptime()})")


if __name__ == "__main__":
    main()
