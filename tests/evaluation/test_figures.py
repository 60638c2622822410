"""Every report figure rendered in every format, and its structure checked: legends never
over the data, coinciding curves said, "n/a" bars low, titles name the method and split,
axis labels name the threshold."""

import dataclasses

import numpy as np
import pytest

from tests.evaluation.lmo import gt_results
from u6d_bench.evaluation import evaluate
from u6d_bench.evaluation.analysis import accuracy_vs_visibility_figure
from u6d_bench.evaluation.figures import (
    FIGURE_FORMATS,
    VISUAL_ATOL,
    coinciding,
    legend_outside,
    legend_width,
    new_figure,
    recall_figure,
)
from u6d_bench.evaluation.report import (
    NA_HEIGHT,
    bop19_figure,
    curves_figure,
    per_object_figure,
    write_comparison,
    write_report,
)
from u6d_bench.symmetry.spec import SymmetrySpec


def _noisy(bundle, sigma_m, seed=0):
    rng = np.random.default_rng(seed)
    r = gt_results(bundle)
    return dataclasses.replace(r, t_m=r.t_m + rng.normal(size=r.t_m.shape) * sigma_m)


@pytest.fixture(scope="module")
def evaluations(lmo_bundle):
    """Two methods on LM-O; the glue made a cylinder so ACPD excludes it (an n/a bar).
    The noise is in translation only, so IADD equals ADD (exactly for "ours", within one
    GT instance for "theirs"): coinciding curves."""
    objs = dict(lmo_bundle.objects)
    objs[11] = dataclasses.replace(objs[11], spec=SymmetrySpec.continuous([0, 0, 1.0]))
    b = dataclasses.replace(lmo_bundle, objects=objs)
    kw = dict(metrics=["ADD", "IADD", "ACPD"], bop19=True, vsd=False)
    return {"ours": evaluate(b, _noisy(b, 0.008, 0), **kw),
            "theirs": evaluate(b, _noisy(b, 0.012, 1), **kw)}


def _draw(fig):
    fig.canvas.draw()
    return fig.canvas.get_renderer()


def _data_boxes(fig, renderer):
    """Window extents of every axes (the data area) of the figure."""
    return [ax.get_window_extent(renderer) for ax in fig.axes]


def _check_legends_clear_of_data(fig):
    renderer = _draw(fig)
    boxes = _data_boxes(fig, renderer)
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    assert legends, "a figure with several curves has a legend"
    # every curve's vertices and every bar's corners, in display coordinates
    points = np.concatenate([np.zeros((0, 2))]
                            + [ln.get_transform().transform(ln.get_xydata())
                               for ax in fig.axes for ln in ax.get_lines()]
                            + [p.get_window_extent(renderer).get_points()
                               for ax in fig.axes for p in ax.patches])
    points = points[np.isfinite(points).all(axis=1)]
    for leg in legends:
        lb = leg.get_window_extent(renderer)
        for box in boxes:  # not over any panel, so over no curve, bar or marker
            assert not lb.overlaps(box), (lb, box)
        inside = ((points[:, 0] >= lb.x0) & (points[:, 0] <= lb.x1)
                  & (points[:, 1] >= lb.y0) & (points[:, 1] <= lb.y1))
        assert not inside.any(), points[inside][:3]


def _check_title(fig, method, split="lmo-test"):
    title = fig._suptitle.get_text()
    assert method in title and split in title, title


def test_curves_legend_outside_coinciding_marked_and_threshold_named(evaluations):
    fig = curves_figure(evaluations, "ours, theirs")
    _check_legends_clear_of_data(fig)
    _check_title(fig, "ours, theirs")
    for ax in fig.axes:
        assert ax.get_xlabel() == "error / (0.5 × box diagonal)"
        assert ax.get_ylabel() and ax.get_title()


def test_recall_marks_coinciding_curves_and_draws_them_dashed(evaluations):
    fig = recall_figure(evaluations, "ours, theirs")
    _check_legends_clear_of_data(fig)
    _check_title(fig, "ours, theirs")
    lines = {ln.get_label(): ln for ln in fig.axes[0].get_lines()
             if not ln.get_label().startswith("_")}
    marked = sorted(lab for lab in lines if "(coincide" in lab)
    assert [lab.split(" (")[0] for lab in marked] == ["ours: IADD", "theirs: IADD"]
    assert "= ours: ADD (coincide)" in marked[0]  # identical
    assert "≈ theirs: ADD (coincide within 0.29)" in marked[1]  # one GT of 341 apart
    for lab in marked:
        assert lines[lab].get_linestyle() != "-"
        assert lines[lab].get_zorder() > 2  # drawn on top of the curve it hides
    ys = [ln.get_ydata() for ln in lines.values()]
    assert len(coinciding(ys, VISUAL_ATOL)) == 2
    assert fig.axes[0].get_xlabel() == "error threshold / object diameter"


def test_a_file_compared_with_itself_is_marked_in_every_panel(evaluations):
    fig = curves_figure({"a": evaluations["ours"], "b": evaluations["ours"]}, "a, b")
    _check_legends_clear_of_data(fig)
    for ax in fig.axes:
        texts = [t.get_text() for t in ax.get_legend().get_texts()]
        assert texts[1].endswith("= a (coincide)"), texts


def test_rounding_gaps_are_labelled_identical():
    from u6d_bench.evaluation.figures import coincide_label

    assert coincide_label("IADD", "ADD", 1.4e-14) == "IADD = ADD (coincide)"
    assert coincide_label("IADD", "ADD", 0.0) == "IADD = ADD (coincide)"
    assert coincide_label("IADD", "ADD", 0.29) == "IADD ≈ ADD (coincide within 0.29)"


def test_coinciding_is_exact_or_within_the_tolerance_and_ignores_empty_curves():
    a = np.array([0.0, 1.0, 2.0])
    assert coinciding([a, a + 0.5, a.copy()]) == {2: (0, 0.0)}
    assert coinciding([a, a + 0.3], atol=0.5) == {1: (0, pytest.approx(0.3))}
    assert coinciding([a, a + 0.6], atol=0.5) == {}
    empty = np.full(3, np.nan)
    assert coinciding([empty, empty.copy()]) == {}  # nothing drawn: nothing hidden
    gap = a.copy()
    gap[1] = np.nan
    assert coinciding([a, gap]) == {}  # a point drawn in one curve only


@pytest.mark.parametrize("labels", [["AUC 84.60"], ["ours: IADD (57.5 at 0.1 d) = ours: ADD"],
                                    ["WWWWWWWWWW", "n/a (object excluded)"], ["θ × τ ≈ 1"]])
def test_legend_width_is_never_short_of_the_drawn_legend(labels):
    fig = new_figure(8, 4)
    ax = fig.add_axes((0.1, 0.1, 0.3, 0.8))
    for t in labels:
        ax.plot([0, 1], [0, 1], label=t)
    legend_outside(ax)
    drawn = ax.get_legend().get_window_extent(_draw(fig)).width / fig.dpi
    assert drawn <= legend_width(labels) <= drawn + 0.3


def test_na_bars_are_low_and_legend_outside(evaluations):
    fig = per_object_figure(evaluations["ours"], "ours")
    _check_legends_clear_of_data(fig)
    _check_title(fig, "ours")
    ax = fig.axes[0]
    na = [p for p in ax.patches if p.get_gid() == "n/a"]
    assert len(na) == 1  # the glue's ACPD
    assert na[0].get_height() == NA_HEIGHT <= 5.0
    scores = [p.get_height() for p in ax.patches if p.get_gid() != "n/a"]
    assert max(scores) > 2 * NA_HEIGHT  # real bars are not confused with n/a


def test_visibility_and_bop19_figures(evaluations):
    fig = accuracy_vs_visibility_figure(evaluations["ours"].scores, "ours")
    _check_legends_clear_of_data(fig)
    _check_title(fig, "ours")
    labels = [t.get_text() for t in fig.axes[1].get_legend().get_texts()]
    assert labels[1].startswith("AUC IADD ≈ AUC ADD (coincide within"), labels
    assert fig.axes[0].get_xlabel() == "visible fraction"
    scores = {k: ev.scores for k, ev in evaluations.items()}
    fig = bop19_figure(scores, "ours, theirs")
    _check_legends_clear_of_data(fig)
    _check_title(fig, "ours, theirs")
    assert all("threshold" in ax.get_xlabel() for ax in fig.axes)


@pytest.mark.parametrize("fmt", FIGURE_FORMATS)
def test_every_figure_is_written_in_each_format(evaluations, tmp_path, fmt):
    ev = evaluations["ours"]
    paths = write_report(ev, tmp_path / "one", figure_format=fmt, dpi=60, label="ours")
    figs = {k: p for k, p in paths.items() if k not in ("scores", "errors")}
    assert set(figs) == {"curves", "per_object", "recall", "accuracy_vs_visibility",
                         "bop19_recalls"}
    magic = {"png": b"\x89PNG", "pdf": b"%PDF", "svg": b"<?xml"}[fmt]
    for p in figs.values():
        assert p.suffix == f".{fmt}" and p.read_bytes()[:5].startswith(magic)
    comp = write_comparison(evaluations, tmp_path / "both", figure_format=fmt, dpi=60)
    assert {p.suffix for k, p in comp.items() if k != "comparison"} == {f".{fmt}"}
    if fmt != "png":  # the same run writes the same vector file (no creation date)
        again = write_report(ev, tmp_path / "again", figure_format=fmt, dpi=60, label="ours")
        assert again["curves"].read_bytes() == figs["curves"].read_bytes()


def test_a_rerun_in_another_format_removes_the_old_figures(evaluations, tmp_path):
    write_report(evaluations["ours"], tmp_path, dpi=40)
    removed = []
    write_report(evaluations["ours"], tmp_path, figure_format="svg", removed=removed)
    assert {p.name for p in removed} >= {"curves.png", "per_object.png"}
    assert not list(tmp_path.glob("*.png"))


def test_dpi_sets_the_png_resolution(evaluations, tmp_path):
    from PIL import Image

    lo = write_report(evaluations["ours"], tmp_path / "lo", dpi=50)["recall"]
    hi = write_report(evaluations["ours"], tmp_path / "hi", dpi=150)["recall"]
    w_lo, w_hi = Image.open(lo).size[0], Image.open(hi).size[0]
    assert w_hi == pytest.approx(3 * w_lo, rel=0.05)
