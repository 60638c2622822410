"""Scoring: match estimates to GT, evaluate metrics per object, AUC, reports.

``evaluate_table(bundle, results)`` -> :class:`Evaluation` (errors table + scores; the
notebook API's ``u6d_bench.evaluate(results, bundle)`` -> :class:`Scores` is the public
entry point, and ``evaluate`` here is the old name of ``evaluate_table``, kept for
existing code);
``score_results(path, bundle)`` -> the ``scores.json`` dict; ``write_report`` writes
scores.json, errors.csv, curves.png and per_object.png; :class:`Scores` is the
``scores.json`` dict typed (``Scores.from_json(ev.scores)``).
"""

from u6d_bench.evaluation.evaluate import (
    DEFAULT_METRICS,
    Evaluation,
    InvalidResultFile,
    evaluate_file,
    evaluate_table,
    score_results,
)
from u6d_bench.evaluation.evaluate import evaluate as evaluate  # the old name of evaluate_table
from u6d_bench.evaluation.report import write_comparison, write_report
from u6d_bench.evaluation.scores import (
    BopScores,
    Counts,
    MetricScore,
    ObjectAUC,
    ObjectSummary,
    Provenance,
    Scores,
)

__all__ = [
    "BopScores",
    "Counts",
    "DEFAULT_METRICS",
    "Evaluation",
    "InvalidResultFile",
    "MetricScore",
    "ObjectAUC",
    "ObjectSummary",
    "Provenance",
    "Scores",
    "evaluate_file",
    "evaluate_table",
    "score_results",
    "write_comparison",
    "write_report",
]
