"""`u6d-eval`'s start-up imports only what the run needs: no numba for a job below the
compiled kernels' size, no matplotlib without plots, no numpy for ``--version``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.evaluation.lmo import gt_results
from u6d_bench.results import write_results

REPO = Path(__file__).resolve().parents[2]
#: Runs u6d-eval's main in a fresh interpreter and prints which heavy modules it loaded.
PROBE = """
import json, sys
from u6d_bench.cli.eval import main
try:
    main(sys.argv[1:])
except SystemExit as e:
    code = e.code
heavy = ("numba", "matplotlib", "numpy", "scipy.spatial")
print("MODULES=" + json.dumps({m: m in sys.modules for m in heavy}))
sys.exit(code)
"""


def _loaded(*args) -> dict[str, bool]:
    env = dict(os.environ, PYTHONPATH=str(REPO), U6D_KERNELS="auto")
    proc = subprocess.run([sys.executable, "-c", PROBE, *map(str, args)],
                          capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    line = next(x for x in proc.stdout.splitlines() if x.startswith("MODULES="))
    return json.loads(line[len("MODULES="):])


def test_version_imports_no_numpy():
    assert _loaded("--version") == {"numba": False, "matplotlib": False, "numpy": False,
                                    "scipy.spatial": False}


@pytest.fixture(scope="module")
def ten_rows(tmp_path_factory, lmo_bundle):
    d = tmp_path_factory.mktemp("startup")
    res = gt_results(lmo_bundle)
    write_results(d / "ten.csv", res)
    lines = (d / "ten.csv").read_text().splitlines()[:11]
    (d / "ten.csv").write_text("\n".join(lines) + "\n")
    return d / "ten.csv"


def test_a_ten_row_file_imports_neither_numba_nor_matplotlib_without_plots(
        ten_rows, lmo_bundle, tmp_path):
    got = _loaded(ten_rows, "--bundle", lmo_bundle.path, "--no-plots", "-q",
                  "--out", tmp_path / "o")
    assert got["numba"] is False and got["matplotlib"] is False, got
    assert (tmp_path / "o" / "scores.json").is_file()


def test_plots_import_matplotlib(ten_rows, lmo_bundle, tmp_path):
    got = _loaded(ten_rows, "--bundle", lmo_bundle.path, "-q", "--out", tmp_path / "o")
    assert got["matplotlib"] is True and got["numba"] is False, got
    assert (tmp_path / "o" / "curves.png").stat().st_size > 0
