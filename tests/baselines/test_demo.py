"""`u6d-bench demo` end to end (its default: the clutter-tiny preset, run once), and the
docs' numbers.

docs/baselines.md quotes the demo's dbscan-icp scores in blocks that
benchmarks/make_baseline_tables.py generates. The demo is seeded and deterministic (two
runs give bit-identical result files apart from the `time` column), so a fresh demo must
reproduce them to the printed two decimals. If this test fails after a deliberate change
to a baseline, the synthetic generator or a metric, rerun
`python benchmarks/make_baseline_tables.py` and commit the new docs.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from u6d_bench.cli.bench import main as bench
from u6d_bench.cli.demo import run_demo
from u6d_bench.results import validate_file

REPO = Path(__file__).resolve().parents[2]
#: The demo's piles are settled by MuJoCo (the physics extra); without it the generator
#: falls back to the rule-based layout (separated objects, other scores), so the tests of
#: the piles and of the numbers docs/baselines.md quotes from them are skipped, as the
#: tests of the other extras are.
needs_physics = pytest.mark.skipif(
    importlib.util.find_spec("mujoco") is None,
    reason="needs MuJoCo, the physics extra: pip install -e '.[physics]'",
)


def _tables_module():
    path = REPO / "benchmarks" / "make_baseline_tables.py"
    spec = importlib.util.spec_from_file_location("make_baseline_tables", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    lines = []
    out = tmp_path_factory.mktemp("demo") / "demo"
    res = run_demo(out, plots=True, say=lines.append)  # the defaults: what the docs quote
    return res, lines


def test_demo_runs_every_stage(demo):
    res, lines = demo
    paths = res["paths"]
    for key in ("bundle", "results", "scores", "errors", "curves", "per_object"):
        assert paths[key].is_file(), key
    assert validate_file(paths["results"]).ok
    scores = json.loads(paths["scores"].read_text())
    assert scores == json.loads(json.dumps(res["scores"]))
    add = scores["metrics"]["ADD"]
    assert 0 <= add["auc_pooled"] <= 100
    assert scores["counts"]["gt"] >= 1
    from u6d_bench.evaluation.evaluate import sha256_of

    assert scores["results"]["path"] == str(paths["results"])  # the scored file is recorded
    assert scores["results"]["sha256"] == sha256_of(paths["results"])
    assert "SYNTHETIC benchmark generated on the spot" in res["banner"]
    assert "NOT the paper's numbers" in res["banner"]
    assert any("[4/4]" in line for line in lines)


@needs_physics
def test_the_demo_is_cluttered(demo):
    """The default demo is a pile benchmark: GraspNet-like occlusion (docs/synthetic.md's
    histogram: ~30 % of clutter-tiny's instances under half visible), not tiny's
    separated objects (none)."""
    res, _ = demo
    tree = res["paths"]["bundle"].parent / "synth"
    man = json.loads((tree / "u6d_synth.json").read_text())
    assert man["preset"] == "clutter-tiny" and man["layout"].startswith("pile (mujoco ")
    vis = np.array([e["visib_fract"] for f in sorted(tree.glob("test/*/scene_gt_info.json"))
                    for ims in json.loads(f.read_text()).values() for e in ims])
    assert len(vis) >= 100
    assert (vis < 0.5).mean() >= 0.2


@needs_physics
@pytest.mark.parametrize(
    "block, column", [("synthetic-scores", "dbscan-icp"), ("3dcor-scores", "`dbscan-icp`")]
)
def test_docs_quote_what_the_demo_gives(demo, block, column):
    tables = _tables_module()
    doc = (REPO / "docs" / "baselines.md").read_text(encoding="utf-8")
    quoted = tables.parse_table(tables.read_block(doc, block))[column]
    scores = demo[0]["scores"]
    for metric in tables.BLOCKS[block]["metrics"]:
        assert quoted[metric] == tables.cell(scores, metric), (
            f"docs/baselines.md ({block}) quotes {metric} {quoted[metric]}, the demo gives "
            f"{tables.cell(scores, metric)}: rerun python benchmarks/make_baseline_tables.py"
        )
    assert quoted[tables.MATCH_ROW] == tables.match_cell(scores)


def test_table_rendering_round_trips():
    tables = _tables_module()
    fake = {
        "metrics": {m: {"auc_pooled": 12.346, "auc_mean_per_object": 6.0} for m in "ABC"},
        "counts": {"matched": 3, "missing": 1},
    }
    tables.BLOCKS["t"] = {"columns": {"x": "x", "y": "`y`"}, "metrics": ["A", "C"], "times": 1}
    try:
        text = tables.render_table("t", {"x": fake, "y": fake}, {"x": 1.0, "y": 2.04})
        doc = "intro\n<!-- BEGIN generated:t -->\nold\n<!-- END generated:t -->\nrest\n"
        doc = tables.replace_block(doc, "t", text)
    finally:
        del tables.BLOCKS["t"]
    assert doc.startswith("intro\n<!-- BEGIN generated:t -->\n| metric |")
    assert doc.endswith("<!-- END generated:t -->\nrest\n")
    parsed = tables.parse_table(tables.read_block(doc, "t"))
    assert parsed["`y`"] == {
        "A": "12.35 (6.00)",
        "C": "12.35 (6.00)",
        tables.MATCH_ROW: "3 / 1",
        tables.TIME_ROW: "2.0 s",
    }
    with pytest.raises(ValueError, match="no block 'nope'"):
        tables.read_block(doc, "nope")


def test_demo_is_a_u6d_bench_subcommand():
    res = CliRunner().invoke(bench, ["demo", "--help"])
    assert res.exit_code == 0 and "synthetic" in res.output.lower()
    assert "--out" in res.output and "--workers" in res.output
