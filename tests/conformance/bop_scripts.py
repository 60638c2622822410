"""Run the toolkit's own evaluation scripts (``eval_bop19_pose.py``, ``eval_bop24_pose.py``)
on a BOP tree it does not know (a synthetic one).

The toolkit hard-codes each dataset's facts in ``bop_toolkit_lib/dataset_params.py``
and the VSD deltas in its scripts, so this makes a patched copy of the toolkit in a
temporary folder (the reference copy is never edited) with an entry for the tree:
object ids, symmetric ids, test scene ids, image size, delta 15 mm. It also links
``models_eval`` to ``models`` (the toolkit evaluates on ``models_eval/``).

Used by the conformance suite and by ``benchmarks/bench_bop.py``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class ScriptRun:
    """Outcome of one script run: its final scores and its wall time (s)."""

    scores: dict
    seconds: float
    log: str


def _tree_facts(tree: Path) -> dict:
    info = json.loads((tree / "models" / "models_info.json").read_text())
    obj_ids = sorted(int(k) for k in info)
    sym = sorted(int(k) for k, v in info.items()
                 if v.get("symmetries_discrete") or v.get("symmetries_continuous"))
    split = tree / "test"
    scenes = sorted(int(p.name) for p in split.iterdir() if p.is_dir() and p.name.isdigit())
    cam = json.loads((tree / "camera.json").read_text())
    return {"obj_ids": obj_ids, "sym": sym, "scenes": scenes,
            "size": (int(cam["width"]), int(cam["height"]))}


def patched_toolkit(toolkit_dir: Path, work: Path, name: str, tree: Path, *,
                    no_vsd: bool = False) -> Path:
    """A copy of the toolkit under ``work`` that knows dataset ``name`` (the tree).

    ``no_vsd``: eval_bop19_pose.py without its VSD entry (a tree without depth), as
    :func:`tests.conformance.bop_pipeline.toolkit_copy` patches it.
    """
    facts = _tree_facts(tree)
    dst = work / "bop_toolkit"
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(toolkit_dir / "bop_toolkit_lib", dst / "bop_toolkit_lib")
    shutil.copytree(toolkit_dir / "scripts", dst / "scripts")
    dp = dst / "bop_toolkit_lib" / "dataset_params.py"
    s = dp.read_text()
    s = s.replace('        "lmo": [1, 5, 6, 8, 9, 10, 11, 12],\n',
                  f'        "lmo": [1, 5, 6, 8, 9, 10, 11, 12],\n        "{name}": '
                  f'{facts["obj_ids"]},\n', 1)
    s = s.replace('        "lmo": [10, 11],\n',
                  f'        "lmo": [10, 11],\n        "{name}": {facts["sym"]},\n', 1)
    s = s.replace('    # Linemod-Occluded (LM-O).\n    elif dataset_name == "lmo":',
                  f'    elif dataset_name == "{name}":\n'
                  f'        p["scene_ids"] = {facts["scenes"]}\n'
                  f'        p["im_size"] = {tuple(facts["size"])}\n\n'
                  '    # Linemod-Occluded (LM-O).\n    elif dataset_name == "lmo":', 1)
    if s.count(f'"{name}"') != 3:
        raise RuntimeError("the toolkit's dataset_params.py changed: cannot patch it")
    dp.write_text(s)
    for script in ("eval_bop19_pose.py", "eval_calc_errors.py", "eval_bop24_pose.py"):
        sp = dst / "scripts" / script
        if sp.exists():
            t = sp.read_text()
            t = re.sub(r'( *)"hope": 15,\n', lambda m: f'{m.group(0)}{m.group(1)}"{name}": 15,\n',
                       t, count=1)
            sp.write_text(t)
    if no_vsd:
        from .bop_pipeline import drop_vsd

        drop_vsd(dst / "scripts" / "eval_bop19_pose.py")
    data = work / "bop_data"
    data.mkdir(exist_ok=True)
    link = data / name
    if link.is_symlink() or link.exists():
        link.unlink()
    link.symlink_to(Path(tree).resolve())
    ev = Path(tree) / "models_eval"
    if not ev.exists():
        ev.symlink_to("models")
    return dst


def run_bop_script(python: str, toolkit: Path, work: Path, script: str, csv: Path,
                   *, renderer: str = "vispy", timeout: float = 3600) -> ScriptRun:
    """Run ``scripts/<script>`` (one worker) on ``csv`` (named METHOD_DATASET-test.csv)."""
    results, ev = work / "results", work / "eval"
    results.mkdir(exist_ok=True)
    ev.mkdir(exist_ok=True)
    shutil.copy(csv, results / csv.name)
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env.update({"EGL_PLATFORM": "surfaceless", "PYTHONPATH": str(toolkit),
                "BOP_PATH": str(work / "bop_data"), "BOP_RESULTS_PATH": str(results),
                "BOP_EVAL_PATH": str(ev), "BOP_NUM_WORKERS": "1",
                "PATH": str(Path(python).parent) + os.pathsep + env.get("PATH", "")})
    args = [python, str(toolkit / "scripts" / script), f"--result_filenames={csv.name}",
            f"--results_path={results}", f"--eval_path={ev}", "--num_workers=1"]
    if script == "eval_bop19_pose.py":
        args.append(f"--renderer_type={renderer}")
    t0 = time.perf_counter()
    proc = subprocess.run(args, capture_output=True, text=True, timeout=timeout, env=env,
                          cwd=str(toolkit))
    dt = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{script} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    method = csv.name[: -len(".csv")]  # the result name: the file stem
    kind = "bop19" if "bop19" in script else "bop24"
    scores = json.loads((ev / method / f"scores_{kind}.json").read_text())
    return ScriptRun(scores=scores, seconds=dt, log=proc.stdout[-2000:] + proc.stderr[-2000:])


def perturbed_results(tree: Path, out: Path, *, per_gt: int = 2, seed: int = 0) -> int:
    """A BOP19 result CSV for a tree: ``per_gt`` estimates of every GT instance, each the
    GT pose perturbed by a small, medium or large error (mixed recalls); returns rows."""
    import numpy as np
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    lines = ["scene_id,im_id,obj_id,score,R,t,time"]
    for sdir in sorted(p for p in (Path(tree) / "test").iterdir() if p.is_dir()):
        gt = json.loads((sdir / "scene_gt.json").read_text())
        s = int(sdir.name)
        for im, insts in sorted(gt.items(), key=lambda kv: int(kv[0])):
            for g in insts:
                R = np.array(g["cam_R_m2c"], dtype=float).reshape(3, 3)
                t = np.array(g["cam_t_m2c"], dtype=float)
                for _ in range(per_gt):
                    sig = float(rng.choice([0.02, 0.1, 0.4]))
                    Re = Rotation.from_rotvec(rng.normal(0, sig, 3)).as_matrix() @ R
                    te = t + rng.normal(0, 40 * sig, 3)
                    lines.append(f"{s},{im},{g['obj_id']},{rng.uniform():.6f},"
                                 f"{' '.join(f'{x:.8f}' for x in Re.ravel())},"
                                 f"{' '.join(f'{x:.5f}' for x in te)},0.5")
    Path(out).write_text("\n".join(lines) + "\n")
    return len(lines) - 1


def toolkit_vsd_errors(eval_dir: Path, result_name: str) -> dict[tuple, list]:
    """The VSD errors eval_calc_errors.py wrote, per (scene_id, im_id, obj_id, est_id,
    gt_id) -> one error per tau (tau ascending); est_id = the estimate's index among its
    (image, object) rows in file order, gt_id = its index in scene_gt.json."""
    out: dict[tuple, dict] = {}
    for d in sorted((Path(eval_dir) / result_name).glob("error=vsd_*_tau=*")):
        tau = float(d.name.rsplit("tau=", 1)[1])
        for f in sorted(d.glob("errors_*.json")):
            for ent in json.loads(f.read_text()):
                for gid, v in ent["errors"].items():
                    key = (ent["scene_id"], ent["im_id"], ent["obj_id"], ent["est_id"], int(gid))
                    out.setdefault(key, {})[tau] = float(v[0])
    return {k: [v[t] for t in sorted(v)] for k, v in out.items()}
