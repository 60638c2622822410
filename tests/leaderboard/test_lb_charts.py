"""The leaderboard's charts: every one drawn on a real LM-O evaluation, one submission
and two, with its legends clear of the data (the check of the report figures,
tests/evaluation/test_figures.py), and in both formats."""

from __future__ import annotations

import inspect

import pytest

from tests.evaluation.test_figures import _check_legends_clear_of_data, _noisy
from u6d_bench.evaluation import evaluate_table
from u6d_bench.leaderboard import charts, scoring


@pytest.fixture(scope="module")
def two(lmo_bundle):
    out = []
    for label, sigma, seed in (("ours", 0.006, 0), ("theirs", 0.012, 1)):
        ev = evaluate_table(lmo_bundle, _noisy(lmo_bundle, sigma, seed))
        out.append((label, ev.scores, scoring.curves_from_aucs(ev.aucs)))
    return out


def _figures(two):
    """Every chart of the module, with one and with two submissions where it takes more."""
    one = two[:1]
    return {
        "curves_figure": [charts.curves_figure(one), charts.curves_figure(two)],
        "per_object_figure": [charts.per_object_figure([(lab, s) for lab, s, _ in two])],
        "visibility_figure": [charts.visibility_figure(two[0][1])],
    }


def test_every_chart_keeps_its_legends_off_the_data(two):
    figures = _figures(two)
    # a new chart must be added here: every *_figure of the module is drawn
    assert set(figures) == {n for n, f in inspect.getmembers(charts, inspect.isfunction)
                            if n.endswith("_figure") and not n.startswith("_")
                            and f.__module__ == charts.__name__}
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    for figs in figures.values():
        for fig in figs:
            FigureCanvasAgg(fig)  # as _render draws it
            _check_legends_clear_of_data(fig)


@pytest.mark.parametrize("fmt, magic", [("svg", b"<svg"), ("png", b"\x89PNG")])
def test_charts_render(two, fmt, magic):
    for data in (charts.curves_chart(two, fmt=fmt),
                 charts.per_object_chart([(lab, s) for lab, s, _ in two], fmt=fmt),
                 charts.visibility_chart(two[0][1], fmt=fmt)):
        assert magic in data[:400]
