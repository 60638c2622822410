"""The BOP toolkit's own scripts against `u6d-eval`, whole process against whole process,
same tree, same predictions, one worker each, at four sizes; and VSD's error calculation
alone.

Sizes (``--sizes``):

- ``tiny``: a synthetic tree with depth (`u6d-bench synth`), 2 images;
- ``lmo``: a tree like LM-O made from the LM-O data (``--lmo``, default
  ``../shared/data/lmo``): its 8 real models (LM-O's eggbox and glue symmetries), the 200
  images' GT of scene 2, generated visibilities and targets, and estimates written the
  way detectors write them (one or two detections per object, missed objects, false
  positives, float32 poses, one time per image); no depth, so BOP19 without VSD on both
  sides;
- ``large``: synthetic, 100 images, 4 estimates per GT instance, VSD on;
- ``xl``: synthetic clutter (8-12 objects per image, discrete and continuous symmetries),
  500 images, 5 estimates per GT instance (>= 20,000 rows), VSD on.

For each size:

- toolkit: ``scripts/eval_bop19_pose.py`` (VSD with its vispy renderer on Mesa's
  software GL, MSSD, MSPD; every error and threshold a subprocess, as it ships) and
  ``scripts/eval_bop24_pose.py``, one after the other (a patched copy of the toolkit that
  knows the tree: tests/conformance/bop_scripts.py); ``eval_calc_errors.py
  --error_type=vsd`` alone;
- ours: ``u6d-eval CSV --bundle B --bop19 --bop24 --out DIR`` as a user runs it (a new
  process: start-up, reading, validation, the default metrics, both BOP protocols, every
  plot, scores.json), its peak memory (max RSS), and ``u6d-eval --version``.

Wall and CPU seconds (user + sys of the child processes: the machine is shared, CPU is
the fairer comparison). The toolkit runs of ``large`` and ``xl`` take up to hours: they
run only with ``--toolkit-large``, or once with ``--toolkit-only`` (saved in the work
folder) and then taken into a later run by ``--reuse-toolkit`` (the table says when the
toolkit ran). Each protocol is also timed alone (``u6d-eval --bop19`` against
``eval_bop19_pose.py``, ``--bop24`` against ``eval_bop24_pose.py``).

    python benchmarks/bench_bop.py [--sizes tiny,lmo,large,xl] [--work DIR] [--lmo DIR]
        [--skip-toolkit] [--toolkit-large] [--toolkit-only] [--reuse-toolkit]

Prints the table (and the ARs / APs of both, which must agree) with ``uptime``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.conformance.bop_scripts import (  # noqa: E402
    patched_toolkit,
    perturbed_results,
    run_bop_script,
)

#: synthetic size -> (preset, scenes, frames, estimates per GT instance)
SIZES = {"tiny": ("tiny", 1, 2, 2), "large": ("small", 10, 10, 4),
         "xl": ("clutter-tiny", 25, 20, 5)}
#: sizes whose toolkit runs need --toolkit-large
SLOW_TOOLKIT = ("large", "xl")
#: LM-O's models_info.json symmetries (eggbox 10, glue 11), mm
LMO_SYMMETRIES = {
    10: [-0.999964, -0.00333777, -0.0077452, 0.232611, 0.00321462, -0.999869, 0.0158593,
         0.694388, -0.00779712, 0.0158338, 0.999844, -0.0792063, 0, 0, 0, 1],
    11: [-0.999633, 0.026679, 0.00479336, -0.262139, -0.0266744, -0.999644, 0.00100504,
         -0.197966, 0.00481847, 0.000876815, 0.999988, 0.0321652, 0, 0, 0, 1],
}


def _uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def _children_cpu() -> float:
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _timed(cmd: list[str], env: dict | None = None, cwd: str | None = None,
           timeout: float | None = None) -> tuple[float, float, int, str]:
    """Wall s, CPU s (user + sys of the child), max RSS (KiB) and stdout of one command."""
    t0, c0 = time.perf_counter(), _children_cpu()
    proc = subprocess.run(["/usr/bin/time", "-f", "%M", *cmd], capture_output=True,
                          text=True, env=env, cwd=cwd, timeout=timeout)
    dt, cpu = time.perf_counter() - t0, _children_cpu() - c0
    if proc.returncode != 0:
        raise RuntimeError(f"{cmd[:3]} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}")
    rss = int(proc.stderr.strip().splitlines()[-1])
    return dt, cpu, rss, proc.stdout


def _u6d_eval(csv: Path, bundle: Path, out: Path, vsd: bool = True,
              protocols: tuple[str, ...] = ("bop19", "bop24"),
              ) -> tuple[float, float, int, dict]:
    """``u6d-eval CSV --bundle B --bop19 --bop24 --out DIR``, plots included
    (``--no-vsd`` for a tree without depth; ``protocols``: one of the two alone)."""
    cmd = [sys.executable, "-c", "from u6d_bench.cli.eval import main; main()", str(csv),
           "--bundle", str(bundle), *(f"--{p}" for p in protocols), "--out", str(out), "-q"]
    cmd += [] if vsd or "bop19" not in protocols else ["--no-vsd"]
    dt, cpu, rss, _ = _timed(cmd, env=_our_env())
    return dt, cpu, rss, json.loads((out / "scores.json").read_text())


def _u6d_version() -> tuple[float, float]:
    cmd = [sys.executable, "-c", "from u6d_bench.cli.eval import main; main()", "--version"]
    dt, cpu, _, _ = _timed(cmd, env=_our_env())
    return dt, cpu


def _our_env() -> dict:
    """u6d-eval's environment: this tree first, and byte code written and read as in an
    installation (pip compiles it; the toolkit's runs drop every PYTHON* variable too):
    without it a session with PYTHONDONTWRITEBYTECODE=1 recompiles ~70 modules per run."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPATH"] = str(REPO)
    return env


def _our_vsd_seconds(csv: Path, bundle_path: Path) -> tuple[float, int]:
    from u6d_bench.datasets.bundle import load_bundle
    from u6d_bench.datasets.depth_store import open_depth
    from u6d_bench.evaluation.bop import localization, tables_of
    from u6d_bench.evaluation.vsd_inputs import bop19_vsd
    from u6d_bench.results import read_results

    b = load_bundle(bundle_path)
    res = read_results(csv, bundle=b)
    tables = tables_of(b)
    loc = localization(tables, res)
    fn = bop19_vsd(open_depth(b))
    fn(tables, res, loc)  # warm-up: compiled kernels loaded, meshes read
    t0, c0 = time.perf_counter(), time.process_time()
    fn(tables, res, loc)
    return time.perf_counter() - t0, time.process_time() - c0, len(loc.pairs.pair_est)


def _toolkit_vsd_seconds(python, toolkit, work, csv) -> float:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env.update({"EGL_PLATFORM": "surfaceless", "PYTHONPATH": str(toolkit),
                "BOP_PATH": str(work / "bop_data"), "BOP_RESULTS_PATH": str(work / "results"),
                "BOP_EVAL_PATH": str(work / "eval_vsd"), "BOP_NUM_WORKERS": "1"})
    (work / "eval_vsd").mkdir(exist_ok=True)
    name = csv.stem.split("_", 1)[1].rsplit("-", 1)[0]  # the tree's dataset name
    deltas = f"{name}:15"
    cmd = [python, str(toolkit / "scripts" / "eval_calc_errors.py"), "--n_top=-1",
           "--error_type=vsd", f"--result_filenames={csv.name}", "--renderer_type=vispy",
           f"--results_path={work / 'results'}", f"--eval_path={work / 'eval_vsd'}",
           "--targets_filename=test_targets_bop19.json", "--skip_missing=1",
           "--num_workers=1", f"--vsd_deltas={deltas}",
           "--vsd_taus=" + ",".join(str(x) for x in np.arange(0.05, 0.51, 0.05)),
           "--vsd_normalized_by_diameter=True"]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=str(toolkit))
    if proc.returncode != 0:
        raise RuntimeError(f"eval_calc_errors.py failed:\n{proc.stderr[-3000:]}")
    return time.perf_counter() - t0


def _lmo_source() -> Path:
    for cand in (REPO.parent / "shared" / "data" / "lmo",
                 REPO.parents[1] / "shared" / "data" / "lmo"):
        if (cand / "test" / "000002" / "scene_gt.json").is_file():
            return cand
    raise SystemExit("the lmo size needs the LM-O data (models/, test/000002/): pass --lmo DIR")


def lmo_tree(src: Path, root: Path, seed: int = 0) -> None:
    """A BOP tree like LM-O from ``src`` (its 8 models, scene 2's GT of 200 images).

    Generated where the data has none: models_info.json (diameters from the vertices,
    rounded as BOP's; LM-O's symmetries of eggbox and glue), visibilities (scene_gt_info),
    scene_camera.json and the BOP19 / BOP24 target lists (every instance).
    """
    from u6d_bench.datasets.bop_tables import read_ply_vertices
    from u6d_bench.geometry.mesh import diameter

    if (root / "test_targets_bop24.json").is_file():
        return
    rng = np.random.default_rng(seed)
    (root / "models").mkdir(parents=True, exist_ok=True)
    info = {}
    for ply in sorted((src / "models").glob("obj_*.ply")):
        oid = int(ply.stem.split("_")[1])
        (root / "models" / ply.name).write_bytes(ply.read_bytes())
        v = read_ply_vertices(ply)
        lo, hi = v.min(0), v.max(0)
        info[str(oid)] = {"diameter": round(float(diameter(v)), 6),
                          "min_x": float(lo[0]), "min_y": float(lo[1]), "min_z": float(lo[2]),
                          "size_x": float(hi[0] - lo[0]), "size_y": float(hi[1] - lo[1]),
                          "size_z": float(hi[2] - lo[2])}
        if oid in LMO_SYMMETRIES:
            info[str(oid)]["symmetries_discrete"] = [LMO_SYMMETRIES[oid]]
    (root / "models" / "models_info.json").write_text(json.dumps(info))
    if not (root / "models_eval").exists():
        (root / "models_eval").symlink_to("models")
    cam = json.loads((src / "test" / "000002" / "camera.json").read_text())
    (root / "camera.json").write_text(json.dumps(cam))
    K = [cam["fx"], 0.0, cam["cx"], 0.0, cam["fy"], cam["cy"], 0.0, 0.0, 1.0]
    scene = root / "test" / "000002"
    scene.mkdir(parents=True, exist_ok=True)
    gt = json.loads((src / "test" / "000002" / "scene_gt.json").read_text())
    (scene / "scene_gt.json").write_text(json.dumps(gt))
    gti, scam, t19, t24 = {}, {}, [], []
    for im in sorted(gt, key=int):
        vis = np.clip(rng.beta(2.0, 1.2, len(gt[im])), 0.0, 1.0)
        vis[rng.uniform(size=len(vis)) < 0.05] = rng.uniform(0, 0.1)  # LM-O's occlusions
        gti[im] = [{"visib_fract": float(v), "px_count_visib": int(4000 * v),
                    "px_count_all": 4000, "px_count_valid": 4000} for v in vis]
        scam[im] = {"cam_K": K, "depth_scale": 1.0}
        t24.append({"scene_id": 2, "im_id": int(im)})
        for o in sorted({g["obj_id"] for g in gt[im]}):
            t19.append({"im_id": int(im), "inst_count": 1, "obj_id": o, "scene_id": 2})
    (scene / "scene_gt_info.json").write_text(json.dumps(gti))
    (scene / "scene_camera.json").write_text(json.dumps(scam))
    (root / "test_targets_bop19.json").write_text(json.dumps(t19))
    (root / "test_targets_bop24.json").write_text(json.dumps(t24))


def detector_results(tree: Path, out: Path, seed: int = 0) -> int:
    """Estimates as a detector + pose estimator writes them (CNOS + MegaPose style).

    Per GT instance: found with probability 0.85 (a pose error of a few degrees and mm,
    one in ten a gross error), a second, lower-scored detection of it with probability
    0.15; per image about one false positive of another object; float32 poses written
    as float32 prints; the image's run time on every row; scores of the detector.
    """
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    info = json.loads((tree / "models" / "models_info.json").read_text())
    objs = sorted(int(k) for k in info)
    lines = ["scene_id,im_id,obj_id,score,R,t,time"]

    def row(s, im, o, score, R, t, tm):
        f32 = lambda a: " ".join(repr(float(np.float32(x))) for x in np.ravel(a))  # noqa: E731
        lines.append(f"{s},{im},{o},{score:.6f},{f32(R)},{f32(t)},{tm:.4f}")

    for sdir in sorted(p for p in (tree / "test").iterdir() if p.is_dir()):
        s = int(sdir.name)
        gt = json.loads((sdir / "scene_gt.json").read_text())
        for im, insts in sorted(gt.items(), key=lambda kv: int(kv[0])):
            tm = float(rng.uniform(0.8, 2.5))
            for g in insts:
                R = np.array(g["cam_R_m2c"], float).reshape(3, 3)
                t = np.array(g["cam_t_m2c"], float)
                for k, p_det in enumerate((0.85, 0.15)):
                    if rng.uniform() >= p_det:
                        continue
                    gross = rng.uniform() < 0.1
                    deg = rng.uniform(20, 180) if gross else abs(rng.normal(0, 4))
                    axis = rng.normal(size=3)
                    Re = Rotation.from_rotvec(np.radians(deg) * axis / np.linalg.norm(axis)
                                              ).as_matrix() @ R
                    te = t + rng.normal(0, 60 if gross else 6, 3) * [1, 1, 2]
                    score = rng.uniform(0.5, 1.0) * (0.6 if k else 1.0)
                    row(s, int(im), g["obj_id"], score, Re, te, tm)
            for _ in range(int(rng.poisson(1.0))):  # a false positive
                o = int(rng.choice(objs))
                Re = Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix()
                te = [rng.uniform(-250, 250), rng.uniform(-200, 200), rng.uniform(700, 1300)]
                row(s, int(im), o, rng.uniform(0.05, 0.6), Re, np.array(te), tm)
    Path(out).write_text("\n".join(lines) + "\n")
    return len(lines) - 1


def _tree(size: str, work: Path, lmo_src: Path | None) -> tuple[Path, Path, int, str]:
    """(tree, result CSV, rows, dataset name) of a size, made once in ``work``."""
    from u6d_bench.datasets.synth import make_synthetic

    name = f"u6d{size}"
    root = work / name
    csv = work / f"mine_{name}-test.csv"
    if size == "lmo":
        lmo_tree(lmo_src or _lmo_source(), root)
        return root, csv, detector_results(root, csv, seed=3), name
    preset, scenes, frames, per_gt = SIZES[size]
    if not (root / "test_targets_bop19.json").is_file():
        make_synthetic(root, preset=preset, scenes=scenes, frames=frames, seed=11,
                       workers=1)
    t24 = root / "test_targets_bop24.json"
    if not t24.is_file():  # the toolkit's BOP24 script needs it: every image of BOP19's
        t19 = json.loads((root / "test_targets_bop19.json").read_text())
        ims = sorted({(t["scene_id"], t["im_id"]) for t in t19})
        t24.write_text(json.dumps([{"scene_id": s, "im_id": i} for s, i in ims]))
    return root, csv, perturbed_results(root, csv, per_gt=per_gt, seed=2), name


def _toolkit_row(size: str, name: str, root: Path, csv: Path, work: Path, toolkit_dir: Path,
                 python: str, vsd: bool) -> dict:
    """The toolkit's scripts on one size: seconds, CPU seconds, scores, load before/after."""
    tk_work = work / f"tk_{name}"
    tk_work.mkdir(exist_ok=True)
    tk = patched_toolkit(toolkit_dir, tk_work, name, root, no_vsd=not vsd)
    row: dict = {"toolkit_start": _uptime()}
    c0 = _children_cpu()
    r19 = run_bop_script(python, tk, tk_work, "eval_bop19_pose.py", csv, timeout=6 * 3600)
    c1 = _children_cpu()
    r24 = run_bop_script(python, tk, tk_work, "eval_bop24_pose.py", csv, timeout=6 * 3600)
    c2 = _children_cpu()
    row["toolkit_s"] = r19.seconds + r24.seconds
    row["toolkit_cpu_s"] = c2 - c0
    row["toolkit_bop19_s"], row["toolkit_bop24_s"] = r19.seconds, r24.seconds
    row["toolkit_bop19_cpu_s"], row["toolkit_bop24_cpu_s"] = c1 - c0, c2 - c1
    if vsd and size not in SLOW_TOOLKIT:  # eval_bop19_pose.py above already ran VSD
        row["toolkit_vsd_s"] = _toolkit_vsd_seconds(python, tk, tk_work, csv)
        row["toolkit_vsd_cpu_s"] = _children_cpu() - c2
    row["toolkit_scores"] = {**r19.scores, **r24.scores}
    row["toolkit_end"] = _uptime()
    return row


def run_size(size: str, work: Path, toolkit_dir: Path | None, python: str | None,
             lmo_src: Path | None = None, *, toolkit_only: bool = False,
             reuse_toolkit: bool = False) -> dict:
    """One size: build the bundle, time u6d-eval (after an untimed warm-up) and the toolkit.

    ``toolkit_only``: the toolkit's run alone, saved in ``work/tk_NAME/toolkit_row.json``;
    ``reuse_toolkit``: take the toolkit's figures from that file when it exists (a run of
    hours made once; the row then says when it was measured).
    """
    import warnings

    from u6d_bench.datasets.base import open_dataset
    from u6d_bench.datasets.build import build_bundle

    root, csv, n_est, name = _tree(size, work, lmo_src)
    bundle_path = work / f"{name}.u6d"
    t0 = time.perf_counter()
    t_build: float | None = None
    if bundle_path.is_file():  # made by an earlier run in this folder (xl: ~2 minutes)
        from u6d_bench.datasets.bundle import load_bundle

        bundle = load_bundle(bundle_path)
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            bundle = build_bundle(open_dataset("bop" if size == "lmo" else "synthetic",
                                               root), bundle_path)
        t_build = time.perf_counter() - t0
    vsd = size != "lmo"
    row = {"size": size, "images": len(bundle.images), "gt": len(bundle.gt),
           "estimates": n_est, "vsd": vsd, "build_s": t_build,
           "bundle_mb": bundle_path.stat().st_size / 1e6}
    tk_saved = work / f"tk_{name}" / "toolkit_row.json"
    if toolkit_only:
        if toolkit_dir is None or python is None:
            raise SystemExit("--toolkit-only needs the toolkit (no --skip-toolkit)")
        tk_row = _toolkit_row(size, name, root, csv, work, toolkit_dir, python, vsd)
        tk_saved.write_text(json.dumps(tk_row))
        return {**row, **tk_row}
    # Warm-up (untimed): an installation's first run compiles the numba kernels once.
    _u6d_eval(csv, bundle_path, work / f"out_{name}", vsd)
    row["ours_start"] = _uptime()
    (row["ours_s"], row["ours_cpu_s"], rss, ours) = _u6d_eval(csv, bundle_path,
                                                              work / f"out_{name}", vsd)
    row["ours_max_rss_gib"] = rss / 2**20
    # Each protocol alone, against its script alone (the default metrics and the plots,
    # which the toolkit does not make, are in both of ours).
    for proto in ("bop19", "bop24"):
        dt, cpu, _, _ = _u6d_eval(csv, bundle_path, work / f"out_{name}_{proto}", vsd,
                                  (proto,))
        row[f"ours_{proto}_s"], row[f"ours_{proto}_cpu_s"] = dt, cpu
    row["version_s"], row["version_cpu_s"] = _u6d_version()
    if vsd:
        row["ours_vsd_s"], row["ours_vsd_cpu_s"], row["vsd_pairs"] = _our_vsd_seconds(
            csv, bundle_path)
    row["ours_scores"] = {k: v for k, v in {**ours["bop19"], **ours["bop24"]}.items()
                          if k.startswith(("bop19_", "bop24_", "bop25_"))}
    if reuse_toolkit and tk_saved.is_file():
        row.update(json.loads(tk_saved.read_text()), toolkit_reused=True)
    elif toolkit_dir is not None and python is not None:
        row.update(_toolkit_row(size, name, root, csv, work, toolkit_dir, python, vsd))
    return row


def _load(uptime: str | None) -> str:
    """The 1-minute load average of an ``uptime`` line."""
    return "" if not uptime else uptime.rsplit("load average:", 1)[-1].split(",")[0].strip()


def table(rows: list[dict]) -> str:
    """Markdown table: wall seconds (CPU seconds), the toolkit / ours ratios, the load."""
    head = ("| size | images | GT | estimates | VSD | what | toolkit s (CPU) | "
            "u6d-eval s (CPU) | wall x | CPU x | load ours / toolkit |")
    out = [head, "|" + "---|" * 11]
    for r in rows:
        for what, tk, us in (("BOP19 + BOP24, whole process", "toolkit", "ours"),
                             ("BOP19 alone", "toolkit_bop19", "ours_bop19"),
                             ("BOP24 alone", "toolkit_bop24", "ours_bop24"),
                             ("VSD errors only", "toolkit_vsd", "ours_vsd")):
            if f"{us}_s" not in r:
                continue
            t_s, t_c = r.get(f"{tk}_s"), r.get(f"{tk}_cpu_s")
            u_s, u_c = r[f"{us}_s"], r[f"{us}_cpu_s"]
            tk_cell = "not run" if t_s is None else f"{t_s:.1f} ({t_c:.1f})"
            if t_s is not None and r.get("toolkit_reused"):
                tk_cell += f" [run at {r['toolkit_start'].split()[0]}]"
            wx = "" if t_s is None else f"{t_s / u_s:.0f}x"
            cx = "" if t_s is None else f"{t_c / max(u_c, 1e-9):.0f}x"
            load = f"{_load(r.get('ours_start'))} / {_load(r.get('toolkit_start')) or '-'}"
            out.append(f"| {r['size']} | {r['images']} | {r['gt']} | {r['estimates']} | "
                       f"{'on' if r['vsd'] else 'off'} | {what} | {tk_cell} | "
                       f"{u_s:.2f} ({u_c:.2f}) | {wx} | {cx} | {load} |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="tiny,lmo,large,xl")
    ap.add_argument("--work", type=Path, default=None)
    ap.add_argument("--lmo", type=Path, default=None, help="the LM-O data folder")
    ap.add_argument("--skip-toolkit", action="store_true")
    ap.add_argument("--toolkit-large", action="store_true",
                    help="also run the toolkit on the large and xl sizes (hours)")
    ap.add_argument("--toolkit-only", action="store_true",
                    help="run the toolkit alone and save its row in WORK/tk_NAME/")
    ap.add_argument("--reuse-toolkit", action="store_true",
                    help="take the toolkit's figures saved by an earlier --toolkit-only run")
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="bench-bop-"))
    work.mkdir(parents=True, exist_ok=True)
    tk_dir = python = None
    if not args.skip_toolkit:
        tk_dir = Path(os.environ.get("BOP_TOOLKIT_DIR",
                                     REPO.parent / "shared" / "reference" / "bop_toolkit"))
        python = os.environ.get("BOP_TOOLKIT_PYTHON", str(REPO / ".venv-bop" / "bin" / "python"))
    print("start:", _uptime(), flush=True)
    rows = []
    if args.toolkit_only:
        print(json.dumps([run_size(size.strip(), work, tk_dir, python, args.lmo,
                                   toolkit_only=True)
                          for size in args.sizes.split(",")], indent=1))
        return
    for size in (x.strip() for x in args.sizes.split(",")):
        with_tk = tk_dir if (size not in SLOW_TOOLKIT or args.toolkit_large) else None
        row = run_size(size, work, with_tk, python, args.lmo,
                       toolkit_only=args.toolkit_only, reuse_toolkit=args.reuse_toolkit)
        rows.append(row)
        print(json.dumps(row, indent=1), flush=True)
        with open(work / "rows.jsonl", "a") as f:  # a cut-off run keeps its finished sizes
            f.write(json.dumps(row) + "\n")
        print("after", size, ":", _uptime(), flush=True)
    print(table(rows))
    for r in rows:
        print(f"{r['size']}: u6d-eval peak memory {r['ours_max_rss_gib']:.2f} GiB; "
              f"u6d-eval --version {r['version_s']:.2f} s ({r['version_cpu_s']:.2f} s CPU)")
        if "toolkit_scores" in r:
            for k, v in r["ours_scores"].items():
                t = r["toolkit_scores"].get(k)
                if isinstance(v, float) and isinstance(t, float):
                    print(f"{r['size']} {k}: ours {v!r} toolkit {t!r} equal {v == t}")
    print("end:", _uptime())


if __name__ == "__main__":
    main()
