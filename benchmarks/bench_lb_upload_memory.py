"""Peak RSS of the leaderboard's work on one upload (issue 23, H4): spool, then validate.

Each case runs in a fresh process and does what the server does with an upload's file:
``scoring.spool_upload`` (gunzip to a temporary CSV, bounded by the gzip ratio) then
``scoring.validate_upload`` against a split's bundle (the first 100 findings of each
severity kept, the validation deadline of the default settings). It prints the peak RSS
above the process's RSS before the work (``VmHWM``, reset then, minus the RSS then), and for the
well-formed files the bytes of RSS per CSV byte between two sizes (the slope), from
which the worst case within the default limits (a 1,000 MB CSV: 5 x the 200 MB upload
limit) is extrapolated.

    python benchmarks/bench_lb_upload_memory.py [--csv-mb 50 150] [--bad-lines 8000000]
                                                [--header-columns 2000000] [--slow-mb 200]

Cases: ``rows`` (well-formed rows, --csv-mb of CSV, gzipped), ``h4`` (a header and
--bad-lines lines of one token each, gzipped: the issue's 15 KB file held 5.9 GB),
``m3`` (a header of --header-columns columns), ``slow`` (a plain CSV, --slow-mb of it, of
lines ``1,1,1,1,1,1,1``: each a line-by-line check, too repetitive to be let through
gzipped; validation stops at its deadline).
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HEADER = "scene_id,im_id,obj_id,score,R,t,time\n"


def make_bundle(path: Path) -> Path:
    """A split of 3 objects in 50 images of 10 scenes (the checks look ids up in it)."""
    from u6d_bench.datasets.bundle import write_bundle
    from u6d_bench.geometry.mesh import box_diagonal, diameter
    from u6d_bench.geometry.transforms import random_rotations
    from u6d_bench.records import GTTable, ImageTable, ObjectModel
    from u6d_bench.symmetry.spec import SymmetrySpec

    rng = np.random.default_rng(0)
    objects = {}
    for oid in (1, 2, 3):
        v = rng.normal(size=(500, 3))
        pts = v / np.linalg.norm(v, axis=1, keepdims=True) * 0.04
        objects[oid] = ObjectModel(obj_id=oid, name=f"o{oid}", spec=SymmetrySpec.none(),
                                   points=pts, diameter_m=diameter(pts),
                                   box_diagonal_m=box_diagonal(pts))
    imgs = [(s, i) for s in range(1, 11) for i in range(5)]
    keys = [(s, i, o) for s, i in imgs for o in (1, 2, 3)]
    n = len(keys)
    gt = GTTable(scene_id=np.array([k[0] for k in keys]), im_id=np.array([k[1] for k in keys]),
                 obj_id=np.array([k[2] for k in keys]), R=random_rotations(n, rng),
                 t_m=np.column_stack([rng.uniform(-.1, .1, n), rng.uniform(-.1, .1, n),
                                      rng.uniform(.5, .9, n)]), visib_fract=np.ones(n))
    K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
    images = ImageTable(scene_id=np.array([k[0] for k in imgs]),
                        im_id=np.array([k[1] for k in imgs]),
                        K=np.repeat(K[None], len(imgs), 0), width=np.full(len(imgs), 640),
                        height=np.full(len(imgs), 480))
    return write_bundle(path, objects=objects, gt=gt, images=images,
                        manifest={"split": "bench", "source": "synthetic", "camera": "x"})


def rows_csv_gz(path: Path, csv_mb: float) -> int:
    """Well-formed rows (rotations with 9 digits, t with 6) until ``csv_mb`` MB of CSV,
    gzipped in blocks; returns the CSV bytes."""
    from u6d_bench.geometry.transforms import random_rotations

    rng = np.random.default_rng(1)
    target, n = int(csv_mb * 1e6), 0
    with gzip.open(path, "wb", compresslevel=1) as f:
        f.write(HEADER.encode())
        n += len(HEADER)
        while n < target:
            m = 20000
            R = random_rotations(m, rng).reshape(m, 9)
            t = rng.uniform(-100, 100, (m, 3)) + [0, 0, 700]
            s, i = rng.integers(1, 11, m), rng.integers(0, 5, m)
            o = rng.integers(1, 4, m)
            block = "".join(
                f"{s[k]},{i[k]},{o[k]},0.9,{' '.join(f'{x:.9f}' for x in R[k])},"
                f"{t[k, 0]:.6f} {t[k, 1]:.6f} {t[k, 2]:.6f},0.1\n" for k in range(m)).encode()
            f.write(block)
            n += len(block)
    return n


def rss_now() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def peak_rss() -> int:
    """This process's peak RSS (``VmHWM``, bytes). Not ``ru_maxrss``: Linux carries that
    over ``execve`` from the forked parent, whose files were in memory."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError("no VmHWM in /proc/self/status")


def reset_peak() -> None:
    """Start ``VmHWM`` again from the current RSS (Linux: ``clear_refs`` 5)."""
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")


def child(upload: str, bundle_path: str) -> None:
    """One case in this (fresh) process: print JSON with the peak RSS above the start."""
    from u6d_bench.leaderboard import scoring
    from u6d_bench.leaderboard.config import DEFAULT_MAX_UPLOAD_BYTES, Settings

    st = Settings(data_dir=Path(tempfile.gettempdir()))
    bundle = scoring.load_bundle(Path(bundle_path))
    import pandas  # noqa: F401 - imported before the baseline, as in a running server

    tmp = Path(tempfile.mkdtemp(prefix="u6d-bench-spool-"))
    before = rss_now()
    reset_peak()  # what imports and loading the bundle peaked at is not counted
    t0 = time.perf_counter()
    with open(upload, "rb") as f:
        try:
            up = scoring.spool_upload(f, tmp, max_bytes=DEFAULT_MAX_UPLOAD_BYTES,
                                      max_csv_bytes=5 * DEFAULT_MAX_UPLOAD_BYTES,
                                      max_ratio=st.max_gzip_ratio,
                                      deadline=time.monotonic() + st.upload_timeout_s)
        except scoring.UploadTooLarge as e:
            shutil.rmtree(tmp)
            print(json.dumps({"refused": str(e), "peak_mb": 0}))
            return
    v = scoring.validate_upload(up.path, bundle,
                                deadline=time.monotonic() + st.validation_timeout_s)
    wall = time.perf_counter() - t0
    peak = peak_rss()
    shutil.rmtree(tmp)  # the spool and this process's owner file (storage.spool)
    print(json.dumps({"csv_bytes": up.size_bytes, "peak_mb": (peak - before) / 1e6,
                      "wall_s": wall, "ok": v.ok, "errors_kept": len(v.errors),
                      "n_errors": v.n_errors, "rows": v.n_rows,
                      "deadline": any("time limit" in e["message"] for e in v.errors),
                      "first": v.errors[0]["message"][:90] if v.errors else ""}))


def run_case(name: str, upload: Path, bundle: Path) -> dict:
    out = subprocess.run([sys.executable, __file__, "--child", str(upload), str(bundle)],
                         capture_output=True, text=True, check=True)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    res["case"] = name
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--csv-mb", type=float, nargs="+", default=[50.0, 150.0])
    ap.add_argument("--bad-lines", type=int, default=8_000_000)
    ap.add_argument("--header-columns", type=int, default=2_000_000)
    ap.add_argument("--slow-mb", type=float, default=190.0)
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        return child(*a.child)
    print(f"load average {os.getloadavg()[0]:.1f} {os.getloadavg()[1]:.1f}; "
          f"{os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        bundle = make_bundle(d / "bench.u6d")
        cases = []
        for mb in a.csv_mb:
            if mb > 0:
                rows_csv_gz(d / f"rows-{mb:g}.csv.gz", mb)
                cases.append(("rows", d / f"rows-{mb:g}.csv.gz"))
        if a.bad_lines > 0:
            (d / "h4.csv.gz").write_bytes(gzip.compress((HEADER + "1\n" * a.bad_lines)
                                                        .encode(), 9))
            cases.append(("h4", d / "h4.csv.gz"))
        if a.header_columns > 0:
            wide = ",".join(f"c{i}" for i in range(a.header_columns)) + "\n"
            (d / "m3.csv.gz").write_bytes(gzip.compress(wide.encode(), 9))
            cases.append(("m3", d / "m3.csv.gz"))
        if a.slow_mb > 0:
            line = "1,1,1,1,1,1,1\n"
            (d / "slow.csv").write_text(HEADER + line * int(a.slow_mb * 1e6 / len(line)))
            cases.append(("slow", d / "slow.csv"))
        rows_seen = []
        for name, f in cases:
            r = run_case(name, f, bundle)
            line = (f"{name:5s} upload {f.stat().st_size / 1e6:8.2f} MB  "
                    f"csv {r.get('csv_bytes', 0) / 1e6:8.1f} MB  "
                    f"peak RSS +{r['peak_mb']:7.0f} MB  {r.get('wall_s', 0):6.1f} s  "
                    f"kept {r.get('errors_kept')} of {r.get('n_errors')} errors")
            print(line)
            if r.get("deadline"):
                print("      validation stopped at its deadline (said in the errors)")
            if r.get("first"):
                print(f"      first: {r['first']}")
            if name == "rows" and r.get("csv_bytes"):
                rows_seen.append((r["csv_bytes"] / 1e6, r["peak_mb"]))
                print(f"      {r['peak_mb'] / rows_seen[-1][0]:.2f} bytes of RSS per CSV "
                      "byte at this size")
        if len(rows_seen) >= 2:
            (c1, p1), (c2, p2) = rows_seen[0], rows_seen[-1]
            slope = (p2 - p1) / (c2 - c1)
            print(f"rows: {slope:.2f} bytes of RSS per CSV byte between {c1:.0f} and "
                  f"{c2:.0f} MB; a 1000 MB CSV (the default limit): about "
                  f"{p2 + slope * (1000 - c2):.0f} MB")


if __name__ == "__main__":
    main()
