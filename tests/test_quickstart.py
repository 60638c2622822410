"""The README's Python quick start, run as written (plus its DataFrame and array forms)."""

import numpy as np
import pandas as pd
import pytest

from tests.evaluation.lmo import lmo_bop_tables, lmo_objects, lmo_tables
from u6d_bench.datasets.bundle import register_bundle, write_bundle
from u6d_bench.errors import U6DError
from u6d_bench.records import ResultTable
from u6d_bench.results import write_results


def _novel(tmp_path, monkeypatch, bop=None):
    gt, images = lmo_tables()
    path = write_bundle(tmp_path / "built.u6d", objects=lmo_objects(200), gt=gt,
                        images=images, manifest={"split": "novel", "source": "bop"},
                        bop=bop)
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


@pytest.fixture
def novel(tmp_path, monkeypatch):
    """A registered split "novel" (the real LM-O scene) and a results.csv in the cwd."""
    return _novel(tmp_path, monkeypatch)


@pytest.fixture
def novel_bop(tmp_path, monkeypatch):
    """The same, with the raw BOP tables (bop19=True / bop24=True can run)."""
    return _novel(tmp_path, monkeypatch, bop=lmo_bop_tables())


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


def _python_blocks(path):
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / path).read_text()
    return re.findall(r"```python\n(.*?)```", text, re.S)


def test_every_quick_start_block_runs_in_order(novel_bop):
    """docs/quickstart.md's code blocks, executed as written one after the other (the
    second used scores.bop19.ar_mssd, which did not exist)."""
    blocks = _python_blocks("docs/quickstart.md")
    assert len(blocks) >= 2
    namespace: dict = {}
    for i, code in enumerate(blocks):
        exec(compile(code, f"docs/quickstart.md block {i + 1}", "exec"), namespace)
    scores = namespace["scores"]
    assert scores.bop19 is not None and 0 < scores.bop19.ar_mssd <= 1
    assert scores.bop19.ar_mssd == scores.bop19.figures["bop19_average_recall_mssd"]
    assert scores.bop19.ar_vsd is None  # no depth in this bundle


def test_every_attribute_the_quick_start_names_exists(novel_bop):
    """Each `name` the quick start says a Scores or its BOP entry has, is there."""
    import re
    from pathlib import Path

    from u6d_bench import evaluate

    text = (Path(__file__).resolve().parents[1] / "docs/quickstart.md").read_text()
    scores = evaluate("results.csv", "novel", bop19=True, bop24=True)
    for name in ("auc", "per_object", "to_frame", "summary", "counts", "objects",
                 "metrics", "bop19", "bop24", "provenance", "to_json", "read"):
        assert f"`{name}" in text or f"{name}(" in text, name
        assert hasattr(scores, name), name
    for name in ("ar_vsd", "ar_mssd", "ar_mspd", "average_recall", "figures", "per_object"):
        assert f"`{name}" in text, name
        assert hasattr(scores.bop19, name), name
    for name in ("map_mssd", "map_mspd", "map"):
        assert f"`{name}`" in text, name
        key = "bop24_" + name.replace("map", "mAP")
        assert getattr(scores.bop24, name) == scores.bop24.figures[key], name
    used = set(re.findall(r"scores\.bop19\.(\w+)", text))
    assert used and all(hasattr(scores.bop19, n) for n in used)


def test_swapped_arguments_are_named_swapped(novel):
    from u6d_bench import evaluate, load_bundle
    from u6d_bench.evaluation import evaluate as old_name
    from u6d_bench.evaluation import evaluate_table
    from u6d_bench.results import read_results

    bundle = load_bundle("novel")
    for args in ((bundle, "results.csv"), (bundle, pd.read_csv("results.csv")),
                 (bundle, novel)):
        with pytest.raises(U6DError, match="arguments are swapped") as e:
            evaluate(*args)
        assert "zip" not in str(e.value)
    with pytest.raises(U6DError, match="second argument should be the split") as e:
        evaluate("results.csv", "results.csv")
    table = read_results("results.csv", bundle=bundle)
    assert old_name is evaluate_table
    with pytest.raises(U6DError, match="arguments are swapped"):
        evaluate_table(table, bundle)
    with pytest.raises(U6DError, match="needs a ResultTable.*got str") as e:
        evaluate_table(bundle, "results.csv")
    assert "u6d_bench.evaluate(results, bundle)" in e.value.hint
    # the right orders still agree
    assert evaluate_table(bundle, table).scores["metrics"] == evaluate(
        "results.csv", bundle).to_json()["metrics"]


def test_reprs_are_short(novel_bop):
    from u6d_bench import evaluate, load_bundle

    bundle = load_bundle("novel")
    text = repr(bundle)
    assert "\n" not in text and len(text) < 300
    assert "'novel'" in text and f"{len(bundle.gt)} GT instances" in text
    assert "200 images in 1 scene" in text and "BOP tables" in text
    scores = evaluate("results.csv", bundle, bop19=True, bop24=True)
    text = repr(scores)
    assert len(text.splitlines()) <= 6 and len(text) < 800
    assert f"IADD {scores.auc('IADD'):.2f}" in text and "AR_MSSD" in text and "mAP" in text
    assert repr(scores.metrics["ADD"]).startswith("MetricScore(ADD: AUC")


def test_to_frame_has_the_bop_per_object_figures(novel_bop):
    from u6d_bench import evaluate

    scores = evaluate("results.csv", "novel", bop19=True, bop24=True)
    frame = scores.to_frame()
    assert list(frame.index) == [1, 11] and frame.index.dtype.kind == "i"
    doc = scores.to_json()
    for col, proto, err in (("AR_MSSD (BOP19)", "bop19", "mssd"),
                            ("AR_MSPD (BOP19)", "bop19", "mspd"),
                            ("AP_MSSD (BOP24)", "bop24", "mssd"),
                            ("AP_MSSD_mm (BOP24)", "bop24", "mssd_mm"),
                            ("AP_MSPD (BOP24)", "bop24", "mspd")):
        per = doc[proto]["per_error"][err]["per_object"]
        assert frame[col].tolist() == [100.0 * per["1"], 100.0 * per["11"]], col
    assert scores.bop19.per_object()["mssd"][11] == doc["bop19"]["per_error"]["mssd"][
        "per_object"]["11"]
    # without the BOP protocols, no such columns
    assert not [c for c in evaluate("results.csv", "novel").to_frame() if "BOP" in c]
