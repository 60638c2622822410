"""`u6d-eval` end to end: outputs, refusal of invalid files, comparison mode, --json."""

import json

import pytest
from click.testing import CliRunner

from tests.evaluation.lmo import gt_results
from u6d_bench.cli.eval import main
from u6d_bench.evaluation import score_results
from u6d_bench.results import write_results


@pytest.fixture(scope="module")
def files(tmp_path_factory, lmo_bundle):
    d = tmp_path_factory.mktemp("cli")
    write_results(d / "good.csv", gt_results(lmo_bundle))
    write_results(d / "shifted.csv.gz", gt_results(lmo_bundle, 0.004))
    lines = (d / "good.csv").read_text().splitlines()
    lines[5] = lines[5].replace(",", ",,", 1)
    (d / "bad.csv").write_text("\n".join(lines) + "\n")
    return d


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_writes_every_output_and_a_table(files, lmo_bundle):
    r = run(files / "good.csv", "--bundle", lmo_bundle.path)
    assert r.exit_code == 0, r.output
    out = files / "good_eval"
    for name in ("scores.json", "errors.csv", "curves.png", "per_object.png"):
        assert (out / name).stat().st_size > 0
    assert "ADD-S" in r.output and "100.00" in r.output and "good_eval" in r.output
    s = json.loads((out / "scores.json").read_text())
    assert s["options"]["metrics"] == ["ADD", "ADD-S", "IADD", "ACPD"]
    from u6d_bench.evaluation.report import scores_json

    assert s == json.loads(scores_json(score_results(files / "good.csv", lmo_bundle)))
    header = (out / "errors.csv").read_text().splitlines()[0].split(",")
    assert header[:4] == ["scene_id", "im_id", "obj_id", "obj_name"]
    assert "add_mm" in header and "add_line" in header and "add_m" not in header


def test_invalid_file_is_refused_unless_rows_are_skipped(files, lmo_bundle):
    r = run(files / "bad.csv", "--bundle", lmo_bundle.path, "-q")
    assert r.exit_code == 1
    assert "bad.csv:6:" in r.output and "not scored" in r.output
    assert "--skip-invalid-rows" in r.output
    r = run(files / "bad.csv", "--bundle", lmo_bundle.path, "--skip-invalid-rows", "--json",
            "--no-plots", "--out", files / "skipped")
    assert r.exit_code == 0, r.output
    assert "dropped 1 invalid rows of 341" in r.output
    s = json.loads((files / "skipped" / "scores.json").read_text())
    assert s["results"]["dropped_invalid_rows"] == 1 and s["counts"]["missing"] == 1


def test_comparison_of_two_files(files, lmo_bundle):
    out = files / "cmp"
    r = run(files / "good.csv", files / "shifted.csv.gz", "--bundle", lmo_bundle.path,
            "--out", out, "--auc", "absolute", "--max-threshold", "0.1",
            "--metrics", "ADD,TE")
    assert r.exit_code == 0, r.output
    doc = json.loads((out / "comparison.json").read_text())
    assert set(doc) == {"good", "shifted"}
    a, b = doc["good"]["metrics"]["ADD"], doc["shifted"]["metrics"]["ADD"]
    assert a["auc_pooled"] == pytest.approx(100) and b["auc_pooled"] < a["auc_pooled"]
    assert (out / "comparison_curves.png").exists() and (out / "good" / "scores.json").exists()
    assert "good" in r.output and "shifted" in r.output


def test_json_and_quiet(files, lmo_bundle):
    r = run(files / "good.csv", "--bundle", lmo_bundle.path, "--json", "--no-plots",
            "--metrics", "ADD")
    assert r.exit_code == 0
    assert json.loads(r.stdout)["metrics"]["ADD"]["auc_pooled"] == pytest.approx(100)
    r = run(files / "good.csv", "--bundle", lmo_bundle.path, "-q", "--no-plots",
            "--metrics", "ADD")
    assert r.exit_code == 0 and r.output == ""


def test_user_errors_are_one_line(files, lmo_bundle):
    r = run(files / "good.csv")
    assert r.exit_code == 2 and "no split given" in r.output
    r = run(files / "good.csv", "--bundle", lmo_bundle.path, "--metrics", "ADD,FOO")
    assert r.exit_code == 2 and "unknown metric 'FOO'" in r.output
    r = run(files / "good.csv", "--split", "no-such-split")
    assert r.exit_code == 2 and "Traceback" not in r.output


def test_split_name_finds_the_registered_bundle(files, lmo_bundle, tmp_path, monkeypatch):
    from u6d_bench.cli.validate import main as validate_main
    from u6d_bench.datasets.bundle import register_bundle

    register_bundle(lmo_bundle.path, data_dir=tmp_path)
    monkeypatch.setenv("U6D_DATA", str(tmp_path))
    r = run(files / "good.csv", "--split", "lmo-test", "--no-plots", "--metrics", "ADD",
            "--out", tmp_path / "o")
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "o" / "scores.json").read_text())
    assert s["bundle"]["split"] == "lmo-test" and s["bundle"]["sha256"] == lmo_bundle.sha256
    r = CliRunner().invoke(validate_main, [str(files / "bad.csv"), "--split", "lmo-test"])
    assert r.exit_code == 1 and "bad.csv:6:" in r.output


def test_large_jobs_without_numba_get_a_note(files, lmo_bundle, monkeypatch, tmp_path):
    from u6d_bench.cli import eval as eval_cli
    from u6d_bench.geometry import jit

    monkeypatch.setattr(eval_cli, "LARGE_JOB_ROWS", 1)
    monkeypatch.setattr(jit, "_numba_ok", False)
    monkeypatch.delenv(jit.ENV_VAR, raising=False)
    args = (files / "good.csv", "--bundle", lmo_bundle.path, "--no-plots", "--metrics", "ADD",
            "--out", tmp_path)
    r = run(*args)
    assert r.exit_code == 0 and 'u6d-bench[fast]' in r.output
    monkeypatch.setenv(jit.ENV_VAR, "numpy")  # chosen on purpose: no note
    assert "u6d-bench[fast]" not in run(*args).output


def test_bop_modes_print_and_store_the_toolkits_figures(files, lmo_bundle, tmp_path):
    r = run(files / "good.csv", files / "shifted.csv.gz", "--bundle", lmo_bundle.path,
            "--metrics", "ADD", "--bop19", "--no-vsd", "--bop24", "--no-plots", "--out",
            tmp_path / "o")  # this LM-O bundle has no depth: AR_VSD is left out
    assert r.exit_code == 0, r.output
    for label in ("AR_MSSD (BOP19)", "AR_MSPD (BOP19)", "mAP (BOP24)", "mAP_mm (BOP25)"):
        assert label in r.output
    s = json.loads((tmp_path / "o" / "comparison.json").read_text())
    good = s[next(k for k in s if "good" in k)]
    assert good["bop19"]["protocol"] == "bop19" and len(good["bop19"]["toolkit_commit"]) == 40
    assert good["bop19"]["bop19_average_recall_mssd"] == 1.0
    assert good["bop24"]["bop24_mAP"] == 1.0 and good["options"]["bop24"] is True
