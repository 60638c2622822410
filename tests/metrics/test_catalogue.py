"""The metric catalogue: the one description of every metric (registry.py).

Pins what the catalogue replaced (the evaluator's ALIASES / DISPLAY / DEFAULT_METRICS /
FINITE_ONLY, the leaderboard's HEADLINE, the registry's OPTIONS, each metric's call),
checks that the docs table is the generated one and that the docs' worked example runs.
"""

import importlib
import re
import textwrap
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from u6d_bench.errors import U6DError
from u6d_bench.metrics import METRICS, MetricInfo, get_metric, register_metric, unregister_metric
from u6d_bench.metrics import registry as cat
from u6d_bench.symmetry import SymmetrySpec

DOC = Path(__file__).resolve().parents[2] / "docs" / "metrics.md"


def test_docs_table_is_the_generated_one():
    doc = DOC.read_text(encoding="utf-8")
    block = doc.split(cat.BEGIN + "\n", 1)[1].split("\n" + cat.END, 1)[0]
    assert block == cat.catalogue_markdown(), (
        "docs/metrics.md's catalogue table is out of date: run "
        "`python benchmarks/make_metric_table.py`")
    assert cat.replace_docs_table(doc) == doc
    assert "| `iadd` | IADD | m | yes | 1, 2, 3, 4 |" in block


def test_make_metric_table_script_rewrites_the_block(tmp_path):
    import runpy

    doc = tmp_path / "metrics.md"
    doc.write_text(f"intro\n{cat.BEGIN}\nstale\n{cat.END}\nrest\n", encoding="utf-8")
    script = runpy.run_path(str(DOC.parents[1] / "benchmarks" / "make_metric_table.py"))
    assert script["main"]([str(doc)]) == 0
    assert doc.read_text() == f"intro\n{cat.BEGIN}\n{cat.catalogue_markdown()}\n{cat.END}\nrest\n"
    with pytest.raises(U6DError, match="no <!-- BEGIN"):
        cat.replace_docs_table("no markers here")


def test_adding_a_metric_example_in_the_docs_runs(capsys):
    doc = DOC.read_text(encoding="utf-8")
    section = doc.split("## Adding a metric", 1)[1].split("\n## ", 1)[0]
    code = re.search(r"```python\n(.*?)```", section, flags=re.S).group(1)
    try:
        exec(compile(textwrap.dedent(code), "docs/metrics.md", "exec"), {})
        assert "centroid" in METRICS
        assert any(line.startswith("CENTROID ") for line in capsys.readouterr().out.splitlines())
    finally:
        if "centroid" in METRICS:
            unregister_metric("centroid")
    assert "centroid" not in METRICS and "CD" not in cat.ALIASES


def test_the_catalogue_reproduces_the_tables_it_replaced():
    # evaluation/evaluate.py's tables before the catalogue (names on command lines, in
    # scores.json and in URLs: they must not move)
    assert dict(cat.ALIASES) == {
        "ADD": "add", "ADD-S": "add_s", "ADDS": "add_s", "ADI": "add_s", "IADD": "iadd",
        "ACPD": "acpd", "MCPD": "mcpd", "MSSD": "mssd", "MSPD": "mspd", "RE": "re",
        "TE": "te",
        # new: the variants' display names (before, only their keys were read)
        "IADD-SAMPLED30": "iadd_sampled30", "MSSD-EXACT": "mssd_exact",
        "MSPD-EXACT": "mspd_exact"}
    assert dict(cat.DISPLAY) == {
        "add": "ADD", "add_s": "ADD-S", "iadd": "IADD", "acpd": "ACPD", "mcpd": "MCPD",
        "mssd": "MSSD", "mspd": "MSPD", "re": "RE", "te": "TE"}
    assert cat.DEFAULT_METRICS == cat.default_metrics() == ("ADD", "ADD-S", "IADD", "ACPD")
    assert set(cat.FINITE_ONLY) == {"acpd", "mcpd"}
    assert dict(cat.OPTIONS) == {
        "iadd_sampled30": {"continuous_steps": 30}, "mssd": {"mode": "bop"},
        "mssd_exact": {"mode": "exact"}, "mspd": {"mode": "bop"}, "mspd_exact": {"mode": "exact"}}
    assert {k: (i.display, (i.display,)) for k, i in cat.headline_metrics().items()} == {
        "iadd": ("IADD", ("IADD",)), "add": ("ADD", ("ADD",)),
        "adds": ("ADD-S", ("ADD-S",)), "acpd": ("ACPD", ("ACPD",))}
    assert list(cat.headline_metrics()) == ["iadd", "add", "adds", "acpd"]
    assert [cat.display_name(k) for k in ("mssd_exact", "iadd_sampled30", "unknown_x")] == [
        "MSSD-EXACT", "IADD-SAMPLED30", "UNKNOWN-X"]
    # the evaluator keeps its names
    ev = importlib.import_module("u6d_bench.evaluation.evaluate")  # the package shadows it

    assert ev.metric_key is cat.metric_key and ev.display_name is cat.display_name
    assert ev.DEFAULT_METRICS == ("ADD", "ADD-S", "IADD", "ACPD")
    assert "acpd" in ev.FINITE_ONLY and ev.ALIASES["ADI"] == "add_s"


@pytest.mark.parametrize("name,key", [
    ("add_s", "add_s"), ("ADD-S", "add_s"), ("adds", "add_s"), ("ADI", "add_s"),
    ("adi", "add_s"), (" iadd ", "iadd"), ("mssd_exact", "mssd_exact"), ("Te", "te")])
def test_metric_key_reads_every_spelling(name, key):
    assert cat.metric_key(name) == key


def test_unknown_metric_lists_the_catalogue():
    with pytest.raises(U6DError, match="unknown metric 'FOO'") as e:
        cat.metric_key("FOO")
    assert e.value.hint == ("choose from ADD, ADD-S, IADD, ACPD, MCPD, MSSD, MSPD, RE, TE, "
                            "iadd_sampled30, mssd_exact, mspd_exact.")


class _Recorder:
    """Stands in for a metric function and records how it was called."""

    def __init__(self):
        self.calls = []

    def __call__(self, *args, **kw):
        self.calls.append((args, kw))
        return np.zeros(1)


@pytest.mark.parametrize("key", list(cat.METRICS))
@pytest.mark.parametrize("steps", [None, 12])
def test_call_metric_passes_what_each_metric_takes(key, steps):
    """The call the evaluator made per metric before the catalogue (``_call``)."""
    a = {n: object() for n in cat.ARGUMENTS}
    rec = _Recorder()
    info = METRICS[key]
    cat.call_metric(info, rec, a["R_e"], a["t_e"], a["R_g"], a["t_g"], a["points"],
                    a["spec"], a["K"], steps)
    (args, kw), = rec.calls
    if key == "re":
        want = ["R_e", "R_g", "spec"]
    elif key == "te":
        want = ["R_e", "t_e", "R_g", "t_g", "spec"]
    else:
        want = ["R_e", "t_e", "R_g", "t_g", "points"] + (["spec"] if info.needs_spec else []) + (
            ["K"] if info.needs_K else [])
    assert [next(n for n in a if a[n] is x) for x in args] == want
    takes_steps = key in ("acpd", "mcpd", "iadd")
    assert kw == ({"continuous_steps": steps} if takes_steps and steps else {})


def test_call_metric_runs_the_real_functions():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(30, 3)) * 0.05
    from scipy.spatial.transform import Rotation

    R = Rotation.random(4, random_state=1).as_matrix()
    t = rng.normal(size=(4, 3)) * 0.01 + [0, 0, 0.5]
    spec = SymmetrySpec.none()
    K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
    for key, info in METRICS.items():
        _, fn = get_metric(key)
        got = cat.call_metric(info, fn, R, t, R[::-1], t[::-1], pts, spec, K)
        assert got.shape == (4,) and np.all(np.isfinite(got)), key
    _, fn = get_metric("re")
    np.testing.assert_allclose(cat.call_metric(METRICS["re"], fn, R, t, R, t, pts, spec),
                               0.0, atol=1e-6)


def test_supports_and_the_skip_message():
    axis = SymmetrySpec.continuous([0, 0, 1])
    acpd = METRICS["acpd"]
    assert not acpd.supports(3) and acpd.supports(3, 30) and acpd.supports(2)
    assert acpd.unsupported_reason(axis) == (
        "ACPD needs a finite symmetry group; object has C-inf (use IADD, or pass "
        "continuous_steps to sample)")
    assert acpd.unsupported_reason(axis, continuous_steps=30) is None
    for key in ("add", "add_s", "iadd", "mssd", "mspd_exact", "re", "te"):
        assert all(METRICS[key].supports(c) for c in (1, 2, 3, 4)), key
    assert [k for k, i in METRICS.items() if not i.supports(4)] == ["acpd", "mcpd"]


def test_auc_follows_the_unit():
    assert {k for k, i in METRICS.items() if i.auc} == {
        k for k, i in METRICS.items() if i.unit == "m"}
    assert METRICS["mspd"].auc is None and METRICS["re"].auc is None
    assert METRICS["te"].auc == "metres"


@pytest.mark.parametrize("change,message", [
    ({"unit": "mm"}, "unknown unit"),
    ({"name": "Has Space"}, "lower case"),
    ({"args": ("t_e", "R_e")}, "not in the order"),
    ({"needs_K": True}, "disagree with args"),
    ({"cases": (5,)}, "not symmetry cases"),
    ({"other_cases": "skip"}, "must take continuous_steps"),
    ({"unit": "px", "auc": "metres"}, "only metres metrics get an AUC"),
    ({"other_cases": "maybe"}, "other_cases"),
])
def test_metric_info_refuses_inconsistent_entries(change, message):
    with pytest.raises(U6DError, match=message):
        replace(METRICS["add"], **change)


def test_register_refuses_taken_names_and_cleans_up():
    def fn(R_e, t_e, R_g, t_g, points):
        return np.zeros(len(R_e))

    base = MetricInfo("toy_x", "m", False, False, (1, 2, 3, 4), "", "toy")
    with pytest.raises(U6DError, match="already in the catalogue"):
        register_metric(replace(base, name="add"), fn)
    with pytest.raises(U6DError, match="already means 'add_s'"):
        register_metric(replace(base, aliases=("adi",)), fn)
    with pytest.raises(U6DError, match="no function"):
        register_metric(base)
    with pytest.raises(U6DError, match="variant of unknown"):
        register_metric(replace(base, variant_of="nope"), fn)
    assert "toy_x" not in METRICS
    info = register_metric(base, fn)
    try:
        assert info.function.endswith(":test_register_refuses_taken_names_and_cleans_up."
                                      "<locals>.fn")
        assert get_metric("toy_x") == (info, fn) and cat.metric_key("TOY-X") == "toy_x"
        assert cat.DISPLAY["toy_x"] == "TOY-X" and "toy_x" not in cat.FINITE_ONLY
        assert "toy_x" not in cat.headline_metrics()
    finally:
        assert unregister_metric("toy_x") is info
    assert "toy_x" not in METRICS and "TOY-X" not in cat.ALIASES
    with pytest.raises(U6DError, match="unknown metric"):
        unregister_metric("toy_x")
