"""`u6d-bench demo` end to end, on a one-frame synthetic benchmark."""

from __future__ import annotations

import json

from click.testing import CliRunner

from u6d_bench.cli.bench import main as bench
from u6d_bench.cli.demo import run_demo
from u6d_bench.results import validate_file


def test_demo_runs_every_stage(tmp_path):
    lines = []
    res = run_demo(tmp_path / "demo", scenes=1, frames=1, plots=True, say=lines.append)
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


def test_demo_is_a_u6d_bench_subcommand():
    res = CliRunner().invoke(bench, ["demo", "--help"])
    assert res.exit_code == 0 and "synthetic" in res.output.lower()
    assert "--out" in res.output and "--workers" in res.output
