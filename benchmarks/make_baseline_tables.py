"""Regenerate the measured score tables of docs/baselines.md.

    python benchmarks/make_baseline_tables.py [--dir DIR] [--only synthetic-scores]
    python benchmarks/make_baseline_tables.py --check   # compare, write nothing

Runs `u6d-bench demo` (its default preset, clutter-tiny, seed 0: dbscan-icp on the
synthetic novel-object benchmark, piles settled by MuJoCo: the physics extra is
required, since the packed fallback is another benchmark), then fpfh-ransac and 3dcor
(shipped checkpoint; as is, with ``refine_icp``, and with the dataset's masks) on the
same bundle, scores each like ``u6d-eval`` and rewrites the blocks between ``<!-- BEGIN
generated:NAME -->`` and ``<!-- END generated:NAME -->`` in docs/baselines.md, each with
the command, commit and machine that made it. A method whose extra is not installed is
left out with a note.

The demo's numbers are deterministic (seeded; two runs give bit-identical result files
apart from the ``time`` column), so ``tests/baselines/test_demo.py`` checks that a fresh
demo reproduces the dbscan-icp column. The times per frame are not deterministic and are
not checked.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import re
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "baselines.md"
COMMAND = "python benchmarks/make_baseline_tables.py"

#: block name -> (column label, method, options, masks) in table order
RUNS = {
    "dbscan-icp": ("dbscan-icp", {}, False),
    "fpfh-ransac": ("fpfh-ransac", {}, False),
    "3dcor": ("3dcor", {}, False),
    "3dcor-icp": ("3dcor", {"refine_icp": True}, False),
    "3dcor-masks": ("3dcor", {}, True),
}
BLOCKS = {
    "synthetic-scores": {
        "columns": {"dbscan-icp": "dbscan-icp", "fpfh-ransac": "fpfh-ransac"},
        "metrics": ["ADD", "ADD-S", "IADD", "ACPD"],
        "times": False,
    },
    "3dcor-scores": {
        "columns": {
            "dbscan-icp": "`dbscan-icp`",
            "3dcor": "`3dcor` (shipped, the paper's pipeline)",
            "3dcor-icp": "`3dcor -O refine_icp=true`",
            "3dcor-masks": "`3dcor --masks` (GT masks: an oracle)",
        },
        "metrics": ["ADD", "ADD-S", "IADD"],
        "times": True,
    },
}
MATCH_ROW = "GT instances matched / missing"
TIME_ROW = "median time per frame (the `time` column)"


# ---------------------------------------------------------------------- tables
def cell(scores: dict, metric: str) -> str:
    """``pooled (mean of per-object)`` AUC, 2 decimals, as the tables print it."""
    m = scores["metrics"][metric]
    return f"{m['auc_pooled']:.2f} ({m['auc_mean_per_object']:.2f})"


def match_cell(scores: dict) -> str:
    c = scores["counts"]
    return f"{c['matched']} / {c['missing']}"


def render_table(block: str, scores: dict[str, dict], times: dict[str, float]) -> str:
    """The markdown table of ``block`` from each run's scores.json content."""
    spec = BLOCKS[block]
    cols = [k for k in spec["columns"] if k in scores]
    lines = [
        "| metric | " + " | ".join(spec["columns"][k] for k in cols) + " |",
        "|---|" + "---|" * len(cols),
    ]
    for metric in spec["metrics"]:
        lines.append(f"| {metric} | " + " | ".join(cell(scores[k], metric) for k in cols) + " |")
    lines.append(f"| {MATCH_ROW} | " + " | ".join(match_cell(scores[k]) for k in cols) + " |")
    if spec["times"]:
        lines.append(f"| {TIME_ROW} | " + " | ".join(f"{times[k]:.1f} s" for k in cols) + " |")
    return "\n".join(lines)


def parse_table(text: str) -> dict[str, dict[str, str]]:
    """``{column header: {row label: cell}}`` of the first markdown table in ``text``."""
    rows = [
        [c.strip() for c in line.strip().strip("|").split("|")]
        for line in text.splitlines()
        if line.strip().startswith("|")
    ]
    if len(rows) < 2:
        return {}
    head, body = rows[0], [r for r in rows[2:] if len(r) == len(rows[0])]
    return {h: {r[0]: r[i] for r in body} for i, h in enumerate(head) if i}


def _markers(name: str) -> tuple[str, str]:
    return f"<!-- BEGIN generated:{name} -->", f"<!-- END generated:{name} -->"


def read_block(doc: str, name: str) -> str:
    """The text between the markers of block ``name`` (ValueError if absent)."""
    begin, end = _markers(name)
    m = re.search(re.escape(begin) + r"\n(.*?)" + re.escape(end), doc, flags=re.S)
    if m is None:
        raise ValueError(f"docs/baselines.md has no block {name!r} ({begin} ... {end})")
    return m.group(1)


def disagreements(have_block: str, want_block: str, skip: set[str]) -> list[str]:
    """``col / row: docs X, now Y`` for each cell of ``want_block``'s table that
    ``have_block``'s lacks or differs in; rows and columns named in ``skip`` (times,
    which are not deterministic) are not compared."""
    have, want = parse_table(have_block), parse_table(want_block)
    return [f"{col} / {row}: docs {have.get(col, {}).get(row)}, now {value}"
            for col, rows in want.items() if col not in skip
            for row, value in rows.items()
            if row not in skip and have.get(col, {}).get(row) != value]


def replace_block(doc: str, name: str, body: str) -> str:
    begin, end = _markers(name)
    read_block(doc, name)  # must exist
    pattern = re.escape(begin) + r"\n.*?" + re.escape(end)
    return re.sub(pattern, lambda _: f"{begin}\n{body.rstrip()}\n{end}", doc, flags=re.S)


# ---------------------------------------------------------------------- provenance
def machine() -> str:
    """One line naming the machine: CPU model, cores, OS, Python and numpy."""
    import numpy as np

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, "
        f"Python {platform.python_version()}, numpy {np.__version__}"
    )


def commit() -> str:
    try:
        sha = subprocess.run(
            ["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(REPO), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown commit"
    return f"commit {sha}" + (" + uncommitted changes" if dirty else "")


def _load() -> str:
    try:
        return "load average " + " / ".join(f"{x:.1f}" for x in os.getloadavg())
    except OSError:
        return "load unknown"


# ---------------------------------------------------------------------- runs
def run_all(work: Path, wanted: list[str], say=print) -> tuple[dict, dict, list[str]]:
    """Run the demo and the other methods; return (scores, median times, notes)."""
    from u6d_bench.baselines.registry import list_estimators
    from u6d_bench.baselines.runner import merge_objects, plan_tasks, run_predictions
    from u6d_bench.datasets.base import open_dataset
    from u6d_bench.datasets.bundle import load_bundle
    from u6d_bench.datasets.synth.physics import engine_version
    from u6d_bench.evaluation import evaluate
    from u6d_bench.results import read_results
    from u6d_bench.workflows.demo import run_demo

    if engine_version() is None:
        raise SystemExit("the demo's piles need MuJoCo: pip install 'u6d-bench[physics]' "
                         "(the packed fallback would give another benchmark's numbers)")
    say(f"u6d-bench demo -o {work} (default preset, seed 0, {engine_version()}) ...")
    demo = run_demo(work, plots=False, say=say)
    bundle = load_bundle(demo["paths"]["bundle"])
    scores = {"dbscan-icp": demo["scores"]}
    times = {"dbscan-icp": _median_time(read_results(demo["paths"]["results"], bundle=bundle))}
    notes = []
    dataset = open_dataset("synthetic", work / "synth")
    objects = merge_objects(bundle.objects, dataset.objects())
    installed = list_estimators()
    for key in wanted:
        if key == "dbscan-icp":
            continue
        method, options, masks = RUNS[key]
        extras, missing = installed[method].status()
        if missing:
            notes.append(f"{key} left out: needs pip install 'u6d-bench[{','.join(extras)}]'")
            say(notes[-1])
            continue
        csv = work / f"{key}.csv"
        say(f"{key}: {method} {options or ''}{' --masks' if masks else ''} -> {csv}")
        run_predictions(
            method,
            objects,
            plan_tasks(bundle, dataset, masks=masks),
            csv,
            seed=0,
            options=options,
            bundle_sha256=bundle.sha256,
            masks=masks,
            overwrite=True,
        )
        results = read_results(csv, bundle=bundle)
        scores[key] = evaluate(bundle, results).scores
        times[key] = _median_time(results)
    return scores, times, notes


def _median_time(results) -> float:
    import numpy as np

    t = np.asarray(results.time_s, dtype=np.float64)
    return float(np.median(t[np.isfinite(t)])) if len(t) else float("nan")


def block_text(name: str, scores: dict, times: dict, stamp: str, notes: list[str]) -> str:
    table = render_table(name, scores, times)
    extra = "".join(f"\n\n({n}.)" for n in notes if n.split()[0] in BLOCKS[name]["columns"])
    return (
        f"{table}\n\n"
        f"(Generated by `{COMMAND}`: {stamp}. The dbscan-icp column is what `u6d-bench demo` "
        "prints; the demo is seeded and deterministic, and `tests/baselines/test_demo.py` "
        f"checks that a fresh demo reproduces it. Times are not deterministic.){extra}\n"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", default="/tmp/u6d-baseline-tables", help="work folder (replaced)")
    ap.add_argument("--only", choices=sorted(BLOCKS), help="regenerate one block")
    ap.add_argument("--check", action="store_true", help="compare with the docs, write nothing")
    args = ap.parse_args(argv)
    blocks = [args.only] if args.only else list(BLOCKS)
    wanted = list(dict.fromkeys(k for b in blocks for k in BLOCKS[b]["columns"]))
    t0 = time.perf_counter()
    load0 = _load()
    scores, times, notes = run_all(Path(args.dir), wanted, say=lambda s: print(s, flush=True))
    stamp = (
        f"{_dt.date.today().isoformat()}, {commit()}, on {machine()}; {load0} at the start, "
        f"{_load()} at the end; {time.perf_counter() - t0:.0f} s"
    )
    doc = DOC.read_text(encoding="utf-8")
    new = doc
    for name in blocks:
        new = replace_block(new, name, block_text(name, scores, times, stamp, notes))
    if args.check:
        bad = [f"{name}: {d}" for name in blocks
               for d in disagreements(read_block(doc, name), read_block(new, name), {TIME_ROW})]
        print("\n".join(bad) if bad else "docs/baselines.md agrees with this run")
        return 1 if bad else 0
    DOC.write_text(new, encoding="utf-8")
    print(f"wrote {len(blocks)} blocks of {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
