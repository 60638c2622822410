"""The BOP toolkit's own scripts against `u6d-eval --bop19` / `--bop24`, same tree, same
predictions, one worker each, at two sizes; and VSD's error calculation alone.

For each size: a synthetic BOP tree with depth (`u6d-bench synth`), a result CSV of
perturbed GT poses (small, medium and large errors mixed), a bundle built from the tree
with depth (timed apart), then

- toolkit: ``scripts/eval_bop19_pose.py`` (VSD with its vispy renderer on Mesa's
  software GL, MSSD, MSPD; every error and threshold a subprocess, as it ships), and
  ``scripts/eval_bop24_pose.py``; ``scripts/eval_calc_errors.py --error_type=vsd`` alone
  for the VSD error calculation (a patched copy of the toolkit that knows the tree:
  tests/conformance/bop_scripts.py);
- ours: ``u6d-eval CSV --bundle B --bop19`` and ``--bop24`` as a user runs them (a new
  process: start-up, reading, validation, all metrics, scores.json), and the VSD error
  calculation alone in-process (``evaluation.vsd_inputs.bop19_vsd``, depth read from the
  bundle included).

    nice python benchmarks/bench_bop.py [--sizes tiny,large] [--work DIR] [--skip-toolkit]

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

#: size -> (preset, scenes, frames, estimates per GT instance)
SIZES = {"tiny": ("tiny", 1, 2, 2), "large": ("small", 10, 10, 4)}


def _uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def _children_cpu() -> float:
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _u6d_eval(csv: Path, bundle: Path, flag: str, out: Path) -> tuple[float, dict]:
    cmd = [sys.executable, "-c", "from u6d_bench.cli.eval import main; main()", str(csv),
           "--bundle", str(bundle), flag, "--metrics", "TE", "--no-plots", "--json",
           "--out", str(out)]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    t0, c0 = time.perf_counter(), _children_cpu()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    dt, cpu = time.perf_counter() - t0, _children_cpu() - c0
    if proc.returncode != 0:
        raise RuntimeError(f"u6d-eval failed:\n{proc.stderr[-3000:]}")
    return dt, cpu, json.loads(proc.stdout)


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


def run_size(size: str, work: Path, toolkit_dir: Path | None, python: str | None) -> dict:
    from u6d_bench.datasets.base import open_dataset
    from u6d_bench.datasets.build import build_bundle
    from u6d_bench.datasets.synth import make_synthetic

    preset, scenes, frames, per_gt = SIZES[size]
    name = f"u6d{size}"
    root = work / name
    if not (root / "test_targets_bop19.json").is_file():
        make_synthetic(root, preset=preset, scenes=scenes, frames=frames, seed=11,
                       workers=1)
    t24 = root / "test_targets_bop24.json"
    if not t24.is_file():  # the toolkit's BOP24 script needs it: every image of BOP19's
        t19 = json.loads((root / "test_targets_bop19.json").read_text())
        ims = sorted({(t["scene_id"], t["im_id"]) for t in t19})
        t24.write_text(json.dumps([{"scene_id": s, "im_id": i} for s, i in ims]))
    csv = work / f"mine_{name}-test.csv"
    n_est = perturbed_results(root, csv, per_gt=per_gt, seed=2)
    t0 = time.perf_counter()
    bundle = build_bundle(open_dataset("synthetic", root), work / f"{name}.u6d")
    t_build = time.perf_counter() - t0
    row = {"size": size, "images": len(bundle.images), "gt": len(bundle.gt),
           "estimates": n_est, "build_s": t_build,
           "bundle_mb": (work / f"{name}.u6d").stat().st_size / 1e6}
    # Warm-up (untimed): an installation's first run compiles the numba kernels once.
    _u6d_eval(csv, work / f"{name}.u6d", "--bop19", work / "o19")
    row["ours_bop19_s"], row["ours_bop19_cpu_s"], ours19 = _u6d_eval(
        csv, work / f"{name}.u6d", "--bop19", work / "o19")
    row["ours_bop24_s"], row["ours_bop24_cpu_s"], ours24 = _u6d_eval(
        csv, work / f"{name}.u6d", "--bop24", work / "o24")
    row["ours_vsd_s"], row["ours_vsd_cpu_s"], row["vsd_pairs"] = _our_vsd_seconds(
        csv, work / f"{name}.u6d")
    row["ours_scores"] = {k: v for k, v in {**ours19["bop19"], **ours24["bop24"]}.items()
                          if k.startswith(("bop19_", "bop24_", "bop25_"))}
    if toolkit_dir is not None:
        tk_work = work / f"tk_{name}"
        tk_work.mkdir(exist_ok=True)
        tk = patched_toolkit(toolkit_dir, tk_work, name, root)
        c0 = _children_cpu()
        r19 = run_bop_script(python, tk, tk_work, "eval_bop19_pose.py", csv, timeout=7200)
        c1 = _children_cpu()
        r24 = run_bop_script(python, tk, tk_work, "eval_bop24_pose.py", csv, timeout=7200)
        c2 = _children_cpu()
        row["toolkit_bop19_s"], row["toolkit_bop24_s"] = r19.seconds, r24.seconds
        row["toolkit_bop19_cpu_s"], row["toolkit_bop24_cpu_s"] = c1 - c0, c2 - c1
        row["toolkit_vsd_s"] = _toolkit_vsd_seconds(python, tk, tk_work, csv)
        row["toolkit_vsd_cpu_s"] = _children_cpu() - c2
        row["toolkit_scores"] = {**r19.scores, **r24.scores}
    return row


def table(rows: list[dict]) -> str:
    """Markdown table: wall seconds (CPU seconds) and the toolkit / ours ratios."""
    head = ("| size | images | GT | estimates | VSD pairs | what | toolkit s (CPU) | "
            "u6d-eval s (CPU) | wall x | CPU x |")
    out = [head, "|" + "---|" * 10]
    for r in rows:
        for what, tk, us in (("BOP19 end to end", "toolkit_bop19", "ours_bop19"),
                             ("VSD errors only", "toolkit_vsd", "ours_vsd"),
                             ("BOP24 end to end", "toolkit_bop24", "ours_bop24")):
            if f"{tk}_s" not in r:
                continue
            out.append(
                f"| {r['size']} | {r['images']} | {r['gt']} | {r['estimates']} | "
                f"{r['vsd_pairs']} | {what} | {r[f'{tk}_s']:.1f} ({r.get(f'{tk}_cpu_s', 0):.1f})"
                f" | {r[f'{us}_s']:.2f} ({r.get(f'{us}_cpu_s', 0):.2f}) | "
                f"{r[f'{tk}_s'] / r[f'{us}_s']:.0f}x | "
                f"{r.get(f'{tk}_cpu_s', 0) / max(r.get(f'{us}_cpu_s', 0), 1e-9):.0f}x |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="tiny,large")
    ap.add_argument("--work", type=Path, default=None)
    ap.add_argument("--skip-toolkit", action="store_true")
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="bench-bop-"))
    work.mkdir(parents=True, exist_ok=True)
    toolkit_dir = python = None
    if not args.skip_toolkit:
        toolkit_dir = Path(os.environ.get("BOP_TOOLKIT_DIR",
                                          REPO.parent / "shared" / "reference" / "bop_toolkit"))
        python = os.environ.get("BOP_TOOLKIT_PYTHON", str(REPO / ".venv-bop" / "bin" / "python"))
    print("start:", _uptime(), flush=True)
    rows = []
    for size in args.sizes.split(","):
        row = run_size(size.strip(), work, toolkit_dir, python)
        rows.append(row)
        print(json.dumps(row, indent=1), flush=True)
        print("after", size, ":", _uptime(), flush=True)
    print(table(rows))
    for r in rows:
        if "toolkit_scores" in r:
            for k, v in r["ours_scores"].items():
                t = r["toolkit_scores"].get(k)
                if isinstance(v, float) and isinstance(t, float):
                    print(f"{r['size']} {k}: ours {v:.12f} toolkit {t:.12f} diff {v - t:.2e}")
    print("end:", _uptime())


if __name__ == "__main__":
    main()
