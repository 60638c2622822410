"""The README's Python quick start, run as written (plus its DataFrame and array forms)."""

import numpy as np
import pandas as pd
import pytest

from tests.evaluation.lmo import lmo_objects, lmo_tables
from u6d_bench.datasets.bundle import register_bundle, write_bundle
from u6d_bench.errors import U6DError
from u6d_bench.records import ResultTable
from u6d_bench.results import write_results


@pytest.fixture
def novel(tmp_path, monkeypatch):
    """A registered split "novel" (the real LM-O scene) and a results.csv in the cwd."""
    gt, images = lmo_tables()
    path = write_bundle(tmp_path / "built.u6d", objects=lmo_objects(200), gt=gt,
                        images=images, manifest={"split": "novel", "source": "bop"})
    monkeypatch.setenv("U6D_DATA", str(tmp_path / "data"))
    register_bundle(path)
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    rng = np.random.default_rng(0)
    n = len(gt)
    table = ResultTable(scene_id=gt.scene_id, im_id=gt.im_id, obj_id=gt.obj_id,
                        score=rng.uniform(size=n), R=gt.R,
                        t_m=gt.t_m + rng.normal(0, 0.005, (n, 3)),
                        time_s=np.full(n, 0.5), line=np.zeros(n, np.int64))
    write_results(work / "results.csv", table)
    return table


def test_quick_start_as_written(novel):
    from u6d_bench import evaluate, load_bundle

    scores = evaluate("results.csv", load_bundle("novel"))
    auc, per_object, frame = scores.auc("IADD"), scores.per_object("ADD-S"), scores.to_frame()

    from u6d_bench.evaluation import score_results

    doc = score_results("results.csv", load_bundle("novel"))
    assert scores.to_json() == doc
    assert auc == doc["metrics"]["IADD"]["auc_pooled"] and 0 < auc < 100
    assert isinstance(per_object, pd.DataFrame) and list(per_object.index) == [1, 11]
    assert per_object.loc[11, "auc"] == doc["metrics"]["ADD-S"]["per_object"]["11"]["auc"]
    assert list(frame["name"]) == ["ape", "glue"]
    assert {"ADD AUC", "ADD-S AUC", "IADD AUC", "ACPD AUC"} <= set(frame.columns)


def test_a_dataframe_and_arrays_score_the_same_as_the_file(novel):
    from u6d_bench import evaluate, load_bundle

    bundle = load_bundle("novel")
    want = evaluate("results.csv", bundle, metrics=["ADD", "IADD"]).to_json()
    df = pd.read_csv("results.csv")  # R and t as space-separated strings, t in mm
    got_df = evaluate(df, bundle, metrics=["ADD", "IADD"]).to_json()
    arrays = dict(scene_id=novel.scene_id, im_id=novel.im_id, obj_id=novel.obj_id,
                  score=novel.score, R=novel.R, t_m=novel.t_m, time=novel.time_s)
    got_arr = evaluate(arrays, bundle, metrics=["ADD", "IADD"]).to_json()
    df2 = df.assign(R=list(novel.R), t=list(novel.t_m * 1000.0))  # arrays in the cells
    got_df2 = evaluate(df2, bundle, metrics=["ADD", "IADD"]).to_json()
    for got, source in ((got_df, "<DataFrame>"), (got_arr, "<arrays>"),
                        (got_df2, "<DataFrame>")):
        assert got["results"].pop("path") == source
        got["results"].pop("sha256")
        exp = {**want, "results": {k: v for k, v in want["results"].items()
                                   if k not in ("path", "sha256")}}
        assert got["metrics"] == exp["metrics"] and got["counts"] == exp["counts"]
        assert got["results"] == exp["results"]


def test_bad_rows_and_names_get_clear_errors(novel, tmp_path):
    from u6d_bench import evaluate, load_bundle

    bundle = load_bundle("novel")
    df = pd.read_csv("results.csv")
    df.loc[3, "obj_id"] = 99
    with pytest.raises(U6DError, match=r"<DataFrame> row 3 \(counted from 0\)") as e:
        evaluate(df, bundle)
    assert str(tmp_path) not in str(e.value) and "u6d-results-" not in str(e.value)
    with pytest.raises(U6DError, match="lacks the BOP19 column"):
        evaluate(df.drop(columns="R"), bundle)
    with pytest.raises(U6DError, match="exactly one of t_mm"):
        evaluate({"scene_id": [2], "im_id": [0], "obj_id": [1], "R": np.eye(3)[None]}, bundle)
    with pytest.raises(U6DError, match="cannot score a list"):
        evaluate([1, 2], bundle)
    with pytest.raises(U6DError, match="no bundle registered for split 'nope'"):
        load_bundle("nope")
    assert load_bundle(bundle.path).sha256 == bundle.sha256


def test_import_stays_light():
    import subprocess
    import sys

    code = ("import sys, u6d_bench; heavy = [m for m in ('pandas', 'scipy', 'trimesh', "
            "'u6d_bench.evaluation') if m in sys.modules]; print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"


def test_the_readme_block_runs_verbatim(novel):
    """The README's quick-start code block itself, executed."""
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = readme.split("## Python quick start", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    assert 'evaluate("results.csv", load_bundle("novel"))' in code
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    scores = namespace["scores"]
    assert 0 < scores.auc("IADD") < 100 and len(scores.to_frame()) == 2
