"""One JSON encoding (report.plain_json) for scores.json and the leaderboard's database.

The references are the two encoders it replaced, copied here as they were: the file's
text and the stored text must not change.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from u6d_bench.evaluation.report import scores_json


def _old_file_default(o):
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o).__name__)


def _old_clean(o):
    if isinstance(o, float) or isinstance(o, np.floating):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, dict):
        return {str(k): _old_clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_old_clean(v) for v in o]
    return o


def _old_scores_json(scores):
    return json.dumps(_old_clean(scores), indent=1, default=_old_file_default,
                      allow_nan=False) + "\n"


def _old_sanitize(v):
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {str(k): _old_sanitize(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_old_sanitize(x) for x in v]
    return v


def _old_db_default(o):
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        f = float(o)
        return f if math.isfinite(f) else None
    if isinstance(o, np.ndarray):
        return _old_sanitize(o.tolist())
    if isinstance(o, Path):
        return o.name
    raise TypeError(type(o).__name__)


def _old_db_text(scores):
    data = _old_sanitize(json.loads(json.dumps(scores, default=_old_db_default)))
    return json.dumps(data, allow_nan=False, default=_old_db_default)


DOC = {
    "format": "u6d-scores", "n": np.int64(3), "f32": np.float32(0.1), "f": np.float64(2.5),
    "inf": math.inf, "nan": float("nan"), "npinf": np.float64(-np.inf), "none": None,
    "flag": True, "tuple": (1, 2.0, "x"), "arr": np.arange(3), "farr": np.array([0.5, 2.0]),
    "path": Path("/srv/data/results.csv"), 7: {"nested": [np.int32(1), {"deep": math.nan}]},
    "metrics": {"ADD": {"auc_pooled": 44.22625, "per_object": {"1": {"auc": None}}}},
}


def test_scores_json_text_is_unchanged():
    assert scores_json(DOC) == _old_scores_json(DOC)


def test_the_database_text_is_unchanged():
    pytest.importorskip("sqlalchemy")
    from u6d_bench.leaderboard.worker import _plain

    with_nan_array = {**DOC, "farr": np.array([np.nan, 1.0])}  # the old file encoder refused
    for doc in (DOC, with_nan_array):
        assert json.dumps(_plain(doc), allow_nan=False) == _old_db_text(doc)
    assert _plain(DOC)["path"] == "results.csv"  # no server path in the database


def test_unknown_types_are_still_refused():
    with pytest.raises(TypeError):
        scores_json({"x": object()})
