"""The release: `python -m build` makes an sdist and a wheel, `twine check` passes, and the
WHEEL installed into a fresh venv (not the source tree) runs every command on the data
files it carries: symmetry specs, templates and CSS, Alembic migrations, the 3DCor
checkpoint, the synthetic assets.

Slow (~1 min: build, install, a one-frame synthetic benchmark, a symmetry annotation), so
it runs only with ``U6D_TEST_WHEEL=1`` (``.ci/run`` sets it, once, after the suite):

    U6D_TEST_WHEEL=1 python -m pytest tests/test_wheel.py -q

The fresh venv gets the wheel with ``--no-deps`` and sees the dependencies of the venv
running the test through a ``.pth`` line (no download, so it works offline). A ``.pth``
path is not a site directory, so that venv's own ``.pth`` files, among them an editable
install of the source tree, are not run: ``u6d_bench`` is imported from the wheel, which
the test checks.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VERSION_FILE = ROOT / "pyproject.toml"

pytestmark = [
    pytest.mark.wheel,
    pytest.mark.skipif(os.environ.get("U6D_TEST_WHEEL") != "1",
                       reason="slow: set U6D_TEST_WHEEL=1 (.ci/run does)"),
]

COMMANDS = ["u6d-bench", "u6d-eval", "u6d-validate", "u6d-annotate-symmetry",
            "u6d-leaderboard", "u6d-submit", "u6d-predict", "u6d-train"]


def _project_version() -> str:
    import tomllib

    return tomllib.loads(VERSION_FILE.read_text())["project"]["version"]


def _run(cmd, *, env, cwd, timeout=300) -> str:
    r = subprocess.run([str(c) for c in cmd], env=env, cwd=cwd, capture_output=True,
                       text=True, timeout=timeout)
    assert r.returncode == 0, f"{cmd} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}"
    return r.stdout


def _package_data_files() -> set[str]:
    """Every non-Python file of the package in the source tree (what must ship)."""
    out = set()
    for p in (ROOT / "u6d_bench").rglob("*"):
        if p.is_file() and p.suffix not in (".py", ".pyc") and "__pycache__" not in p.parts:
            out.add(p.relative_to(ROOT).as_posix())
    return out


@pytest.fixture(scope="module")
def scratch():
    """Our own temporary folder: pytest's numbered tmp folders are pruned by concurrent
    pytest runs of the same user, which would delete the venv under a slow test."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="u6d-wheel-test-") as d:
        yield Path(d)


@pytest.fixture(scope="module")
def dist(scratch):
    if importlib.util.find_spec("build") is None:
        pytest.fail("the `build` package is missing: pip install -e '.[release]'")
    out = scratch / "dist"
    # sdist first, then the wheel built from the unpacked sdist (build's default): so
    # the sdist is proven complete too. No isolation: the build backend is this venv's.
    _run([sys.executable, "-m", "build", "--no-isolation", "--outdir", out, ROOT],
         env=os.environ.copy(), cwd=ROOT, timeout=300)
    wheels, sdists = list(out.glob("*.whl")), list(out.glob("*.tar.gz"))
    assert len(wheels) == 1 and len(sdists) == 1, list(out.iterdir())
    return wheels[0], sdists[0]


def test_twine_check_passes(dist):
    if importlib.util.find_spec("twine") is None:
        pytest.fail("the `twine` package is missing: pip install -e '.[release]'")
    out = _run([sys.executable, "-m", "twine", "check", "--strict", *dist],
               env=os.environ.copy(), cwd=ROOT)
    assert out.count("PASSED") == 2, out


def test_the_wheel_holds_every_data_file(dist):
    wheel, sdist = dist
    version = _project_version()
    assert wheel.name == f"u6d_bench-{version}-py3-none-any.whl"
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = sorted(_package_data_files() - names)
    assert not missing, f"not in the wheel: {missing}"
    # the kinds the issue names, explicitly (so an empty source folder cannot pass)
    for pattern in ("u6d_bench/leaderboard/templates/", "u6d_bench/leaderboard/static/",
                    "u6d_bench/leaderboard/migrations/versions/",
                    "u6d_bench/datasets/synth/assets/"):
        assert any(n.startswith(pattern) for n in names), pattern
    assert "u6d_bench/leaderboard/static/style.css" in names
    assert "u6d_bench/leaderboard/migrations/script.py.mako" in names
    assert "u6d_bench/baselines/cor3d/weights/cor3d_clutter.pt" in names
    assert "u6d_bench/baselines/cor3d/weights/cor3d_synth.pt" in names
    data = f"u6d_bench-{version}.data/data/share/u6d-bench/symmetry_specs/"
    for ds in ("ycbv", "lmo"):
        want = {p.name for p in (ROOT / "symmetry_specs" / ds).glob("*.yaml")}
        got = {n.rsplit("/", 1)[1] for n in names if n.startswith(f"{data}{ds}/")}
        assert want and want <= got, (ds, sorted(want - got))
    assert f"u6d_bench-{version}.dist-info/licenses/LICENSE" in names
    meta = zipfile.ZipFile(wheel).read(f"u6d_bench-{version}.dist-info/METADATA").decode()
    assert "License-Expression: MIT" in meta and "Keywords:" in meta
    # the sdist carries what rebuilding and testing needs
    import tarfile

    members = {m.split("/", 1)[1] for m in tarfile.open(sdist).getnames() if "/" in m}
    for need in ("LICENSE", "CHANGELOG.md", "CITATION.cff", "mkdocs.yml", "pyproject.toml",
                 "symmetry_specs/ycbv/01_002_master_chef_can.yaml", "tests/test_wheel.py"):
        assert need in members, need


@pytest.fixture(scope="module")
def installed(dist, scratch):
    """A fresh venv with the wheel; its bin folder and a clean environment."""
    wheel, _ = dist
    env_dir = scratch / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    py = env_dir / "bin" / "python"
    site = Path(_run([py, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                     env={"PATH": os.environ.get("PATH", "")}, cwd=env_dir).strip())
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    # Install first, into a venv that sees nothing else (pip would otherwise take this
    # venv's editable u6d-bench for "already installed"), then point it at the deps.
    _run([sys.executable, "-m", "pip", "--python", py, "install", "--no-deps", "--no-index",
          "--disable-pip-version-check", "-q", wheel], env=env, cwd=env_dir)
    assert (site / "u6d_bench" / "__init__.py").is_file(), "pip did not install the wheel"
    here = {sysconfig.get_path("purelib"), sysconfig.get_path("platlib")}
    (site / "zz_u6d_test_deps.pth").write_text("\n".join(sorted(here)) + "\n")
    work = scratch / "work"
    work.mkdir()
    env.update(PATH=f"{env_dir / 'bin'}{os.pathsep}{env.get('PATH', '')}",
               U6D_DATA=str(work / "u6d-data"), MPLBACKEND="Agg")
    return env_dir / "bin", env, work


def test_imports_come_from_the_wheel(installed):
    bin_dir, env, work = installed
    out = _run([bin_dir / "python", "-c",
                "import u6d_bench, sys; print(u6d_bench.__file__); print(u6d_bench.__version__);"
                "print(sys.prefix)"], env=env, cwd=work)
    file, version, prefix = out.split()
    assert Path(file).is_relative_to(bin_dir.parent), file
    assert not Path(file).is_relative_to(ROOT), file
    assert version == _project_version()


def test_every_command_prints_the_version(installed):
    bin_dir, env, work = installed
    version = _project_version()
    for cmd in COMMANDS:
        assert (bin_dir / cmd).is_file(), cmd
        out = _run([bin_dir / cmd, "--version"], env=env, cwd=work)
        assert out.strip() == f"{cmd}, version {version}", (cmd, out)
    assert "synthetic" in _run([bin_dir / "u6d-bench", "demo", "--help"], env=env, cwd=work)
    assert "serve" in _run([bin_dir / "u6d-leaderboard", "--help"], env=env, cwd=work)


GT_AS_RESULTS = """
import sys
import numpy as np
from u6d_bench.datasets.bundle import load_bundle
from u6d_bench.records import ResultTable
from u6d_bench.results import write_results
g = load_bundle(sys.argv[1]).gt
n = len(g)
write_results(sys.argv[2], ResultTable(scene_id=g.scene_id, im_id=g.im_id, obj_id=g.obj_id,
    score=np.ones(n), R=g.R, t_m=g.t_m, time_s=np.full(n, 0.1), line=np.zeros(n, np.int64)))
"""


@pytest.fixture(scope="module")
def synth_bundle(installed):
    """The shipped synthetic assets -> a one-frame BOP tree -> a bundle, by the wheel."""
    bin_dir, env, work = installed
    _run([bin_dir / "u6d-bench", "synth", "--preset", "tiny", "--scenes", "1", "--frames", "1",
          "-q", "-o", work / "synth"], env=env, cwd=work)
    _run([bin_dir / "u6d-bench", "build", "synthetic", work / "synth", "-o",
          work / "synth.u6d"], env=env, cwd=work)
    return work / "synth.u6d"


def test_synthetic_benchmark_build_and_eval_from_the_wheel(installed, synth_bundle):
    """u6d-eval on the synthetic example (its scores.json carries the version)."""
    bin_dir, env, work = installed
    _run([bin_dir / "python", "-c", GT_AS_RESULTS, synth_bundle, work / "results.csv"],
         env=env, cwd=work)
    _run([bin_dir / "u6d-eval", work / "results.csv", "--bundle", synth_bundle, "--out",
          work / "report", "--no-plots"], env=env, cwd=work)
    scores = json.loads((work / "report" / "scores.json").read_text())
    assert scores["package_version"] == _project_version()
    assert scores["metrics"]["ADD"]["auc_pooled"] == pytest.approx(100.0)


def test_shipped_specs_mesh_and_checkpoint_are_found_in_the_install(installed):
    bin_dir, env, work = installed
    code = (
        "import sys; from pathlib import Path; import u6d_bench\n"
        "from u6d_bench.datasets.build import read_spec_dir, spec_search_dirs\n"
        "from u6d_bench.baselines.cor3d.estimator import DEFAULT_WEIGHTS\n"
        "d = [p for p in spec_search_dirs('ycbv') if p.is_dir()]\n"
        "print(d[0]); print(len(read_spec_dir(d[0])))\n"
        "print(DEFAULT_WEIGHTS, DEFAULT_WEIGHTS.stat().st_size)\n"
        "print(Path(u6d_bench.__file__).parent / 'datasets/synth/assets/ycb_011_banana.ply')\n")
    lines = _run([bin_dir / "python", "-c", code], env=env, cwd=work).splitlines()
    prefix = bin_dir.parent
    assert Path(lines[0]) == prefix / "share/u6d-bench/symmetry_specs/ycbv", lines[0]
    assert int(lines[1]) == len(list((ROOT / "symmetry_specs/ycbv").glob("*.yaml")))
    weights, size = lines[2].split()
    assert Path(weights).is_relative_to(prefix)
    assert int(size) == (ROOT / "u6d_bench/baselines/cor3d/weights/cor3d_clutter.pt").stat().st_size
    mesh = Path(lines[3])
    assert mesh.is_relative_to(prefix) and mesh.is_file()
    out = _run([bin_dir / "u6d-annotate-symmetry", mesh, "-o", work / "banana.yaml"],
               env=env, cwd=work)
    assert "C1" in out and (work / "banana.yaml").is_file()
    if importlib.util.find_spec("torch") is not None:
        code = ("import torch; from u6d_bench.baselines.cor3d.estimator import DEFAULT_WEIGHTS;"
                "ck = torch.load(DEFAULT_WEIGHTS, map_location='cpu', weights_only=False);"
                "print(type(ck).__name__)")
        assert _run([bin_dir / "python", "-c", code], env=env, cwd=work).strip()


def test_leaderboard_migrations_templates_and_css_from_the_wheel(installed, synth_bundle):
    for mod in ("fastapi", "sqlalchemy", "alembic", "jinja2", "httpx"):
        if importlib.util.find_spec(mod) is None:
            pytest.fail(f"{mod} missing: CI installs .[all] (the leaderboard extra)")
    bin_dir, env, work = installed
    lb = work / "lb"
    db = f"sqlite:///{lb / 'lb.db'}"
    out = _run([bin_dir / "u6d-leaderboard", "add-split", "--data", lb, "--db", db,
                synth_bundle], env=env, cwd=work)  # runs the Alembic migrations
    assert "split" in out
    code = (
        "import sys; from fastapi.testclient import TestClient\n"
        "from u6d_bench.leaderboard.app import create_app\n"
        "from u6d_bench.leaderboard.config import make_settings\n"
        "c = TestClient(create_app(make_settings(sys.argv[1], sys.argv[2])))\n"
        "for url in ('/', '/static/style.css'):\n"
        "    r = c.get(url); print(url, r.status_code, len(r.text))\n")
    lines = _run([bin_dir / "python", "-c", code, lb, db], env=env, cwd=work).splitlines()
    for line in lines:
        url, status, size = line.split()
        assert status == "200" and int(size) > 100, line
