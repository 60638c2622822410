"""The first-day frictions of issue 25 §6 in the command-line tools: warnings printed,
the missing targets file named (LM-O scene 2, tests/data/evaluation)."""

import numpy as np
from click.testing import CliRunner

from tests.evaluation.lmo import gt_results
from u6d_bench.cli.eval import main as eval_main
from u6d_bench.results import write_results


def test_eval_prints_the_warnings_with_lines_and_fixes(lmo_bundle, tmp_path):
    import dataclasses

    r = gt_results(lmo_bundle, 0.002)
    R = r.R.copy()
    R[:200] = np.transpose(R[:200], (0, 2, 1))  # column-major rows
    path = write_results(tmp_path / "r.csv", dataclasses.replace(r, R=R))
    res = CliRunner().invoke(eval_main, [str(path), "--bundle", str(lmo_bundle.path),
                                         "--metrics", "ADD", "--no-plots", "--out",
                                         str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    assert "u6d-validate lists them)" not in res.output
    assert f"{path}: 342 warnings (scored as written):" in res.output
    assert "(+340 more like it)" in res.output  # the rounding warnings, grouped
    assert "rotations look transposed (column-major)" in res.output
    assert "Fix: write R row-major" in res.output and f"{path}:" in res.output


def test_eval_says_the_targets_file_is_missing(lmo_bundle, tmp_path):
    path = write_results(tmp_path / "r.csv", gt_results(lmo_bundle, 0.002))
    res = CliRunner().invoke(eval_main, [str(path), "--bundle", str(lmo_bundle.path),
                                         "--metrics", "ADD", "--bop19", "--no-vsd",
                                         "--no-plots", "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    n = len(lmo_bundle.gt)
    assert (f"note: BOP19: test_targets_bop19.json is missing from the tree the split was "
            f"built from, so every GT instance ({n} GT instances) was scored") in res.output
    # without --bop19 there is nothing to say
    res = CliRunner().invoke(eval_main, [str(path), "--bundle", str(lmo_bundle.path),
                                         "--metrics", "ADD", "--no-plots", "--out",
                                         str(tmp_path / "out2")])
    assert "test_targets_bop19.json" not in res.output


def test_a_bop_test_split_without_targets_says_so(tmp_path):
    import warnings

    from tests.datasets._dataset_trees import make_bop
    from u6d_bench.datasets import open_dataset
    from u6d_bench.errors import U6DWarning

    root = tmp_path / "lmo"
    make_bop(root)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        open_dataset("bop", root)
    msgs = [str(w.message) for w in seen if issubclass(w.category, U6DWarning)]
    assert any("test_targets_bop19.json is missing" in m and "every GT instance" in m
               for m in msgs), msgs
    (root / "test_targets_bop19.json").write_text("[]")
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        try:
            open_dataset("bop", root)
        except Exception:  # an empty target list may be refused; the warning is the point
            pass
    assert not [w for w in seen if "is missing" in str(w.message)]


def test_validate_without_a_split_names_the_skipped_checks(lmo_bundle, tmp_path):
    from u6d_bench.cli.validate import main as validate_main

    path = write_results(tmp_path / "r.csv", gt_results(lmo_bundle, 0.002))
    res = CliRunner().invoke(validate_main, [str(path)])
    assert res.exit_code == 0 and ": OK:" in res.output
    assert "checks that need the split were skipped" in res.output
    assert "transposed rotations" in res.output and "--split NAME" in res.output
    res = CliRunner().invoke(validate_main, [str(path), "--bundle", str(lmo_bundle.path)])
    assert res.exit_code == 0 and "were skipped" not in res.output
