"""The one egress for numbers: what a split's scores may show, coarsened here and only here.

Every figure the server sends that derives from a split's GT (pages, API responses, the
CSV export, charts with their SVG text and coordinates, upload warnings and messages)
is read through a function of this module, never from a submission's stored columns or
JSON. On a split whose GT is hidden (``Split.gt_hidden``, the default):

- AUCs, their bootstrap intervals and means per object are rounded to
  :data:`AUC_DECIMALS` (0.01 %), BOP fractions to :data:`BOP_DECIMALS` (1e-4, 0.01 %);
  differences are taken of the rounded numbers and rounded again; rankings sort by the
  rounded numbers (:mod:`u6d_bench.leaderboard.board`);
- errors (median, mean, per object), accuracy curves, the visibility / distance
  analysis (bin edges, GT counts per bin) and overlays are never sent: the charts that
  draw them answer 404 with :data:`NOT_DRAWN`; the per-object chart is drawn from the
  rounded AUCs, so its coordinates carry nothing finer;
- upload warnings never name a GT fact (which objects an image holds, the GT distance
  range): uploads are validated against the bundle without its GT
  (:func:`u6d_bench.leaderboard.scoring.validate_upload`), and the warnings of older
  rows are filtered here (:func:`warnings`).

A test walks every route of the app's route table and fails if any response changes when
the stored numbers move below this precision or the never-sent numbers move at all
(``tests/leaderboard/test_lb_egress.py``); another fails if the web layer reads a stored
number without this module.
"""

from __future__ import annotations

import json
import math
import re

from u6d_bench.leaderboard import scoring

#: decimals of an AUC-like figure (percent) of a hidden-GT split: 0.01 %
AUC_DECIMALS = 2
#: decimals of a BOP fraction (BOP19 AR, BOP24 AP as the toolkit's 0..1) of a hidden split
BOP_DECIMALS = 4
#: the submission columns of the headline figures (percent): key -> column
COLUMNS = {"iadd": "iadd_auc", "add": "add_auc", "adds": "adds_auc", "acpd": "acpd_auc",
           "bop19": "bop19_ar", "bop24": "bop24_ap"}
#: why a chart of a hidden-GT split is not drawn (the 404's detail)
NOT_DRAWN = ("not drawn on a split whose GT is hidden: its curve, bins and overlays are "
             "the error distribution and GT facts (the rounded AUCs are on the page)")
#: validation findings that are computed from a split's GT (never shown on hidden splits)
GT_WARNING_KINDS = frozenset({"object_not_in_image", "t_units"})
_GT_WARNING_TEXT = re.compile(r"is not in image|GT distances|split's GT|camera distance")


def hidden(split) -> bool:
    """Whether ``split``'s GT is hidden (the default of a registered split)."""
    return bool(getattr(split, "gt_hidden", True))


def shown(gt_hidden: bool, v, decimals: int = AUC_DECIMALS) -> float | None:
    """A figure as a split may show it: rounded to ``decimals`` (0.01 % for an AUC-like
    percentage) where ``gt_hidden``; None for a missing or non-finite value."""
    f = scoring._num(v)
    if f is None:
        return None
    return round(f, decimals) if gt_hidden else f


def auc(split, v) -> float | None:
    """An AUC-like figure (percent) as ``split`` may show it (:func:`shown`)."""
    return shown(hidden(split), v)


def diff(split, a: float | None, b: float | None) -> float | None:
    """``b - a`` of two shown figures (already through :func:`auc`), rounded again on a
    hidden split (the float difference of two rounded numbers has a long tail)."""
    if a is None or b is None:
        return None
    return auc(split, b - a)


def headline(sub) -> dict[str, float | None]:
    """``{"iadd", "add", "adds", "acpd", "bop19", "bop24"}`` (percent) of a submission, as
    its split may show them."""
    return {k: auc(sub.split, getattr(sub, col, None)) for k, col in COLUMNS.items()}


def stored_scores(sub) -> dict:
    """The scores.json dict the worker stored ({} where none); for this module and the
    ranking's computation only: the web layer shows :func:`scores`."""
    try:
        d = json.loads(sub.scores_json) if sub.scores_json else {}
    except ValueError:
        return {}
    return d if isinstance(d, dict) else {}


def has_scores(sub) -> bool:
    """Whether the worker stored scores for the submission."""
    return bool(sub.scores_json)


def scores(sub) -> dict:
    """The scores dict as the submission's split may show it: the stored scores.json
    where the GT is public; :func:`u6d_bench.leaderboard.scoring.coarsen` (AUCs, intervals
    and BOP fractions rounded, counts, names; no errors, no analysis) where it is hidden."""
    d = stored_scores(sub)
    return scoring.coarsen(d) if hidden(sub.split) else d


def curves(sub) -> dict | None:
    """The sampled accuracy curves of a submission, or None (never on a hidden split: a
    curve is the distribution of the errors, not a rounded AUC)."""
    if hidden(sub.split) or not sub.curves_json:
        return None
    try:
        return json.loads(sub.curves_json)
    except ValueError:
        return None


def curves_shown(split) -> bool:
    """Whether the accuracy curves of ``split``'s submissions may be drawn."""
    return not hidden(split)


def analysis_shown(split) -> bool:
    """Whether the accuracy-vs-visibility/distance analysis may be drawn: its bin edges
    are the split's GT distance quintiles, its counts the GT per bin, and a probe's
    non-empty bin says where its instance lies."""
    return not hidden(split)


def is_gt_warning(p: dict) -> bool:
    """A validation finding that was computed from the split's GT."""
    return (isinstance(p, dict) and (p.get("kind") in GT_WARNING_KINDS
                                     or bool(_GT_WARNING_TEXT.search(str(p.get("message"))))))


def warnings(sub, limit: int = 50) -> list[dict]:
    """The stored validation warnings of a submission as its split may show them (on a
    hidden split, none that was computed from its GT; rows from before the GT-free
    validation are filtered too)."""
    try:
        w = json.loads(sub.warnings_json or "[]")
    except ValueError:
        return []
    w = [p for p in w if isinstance(p, dict)] if isinstance(w, list) else []
    if hidden(sub.split):
        w = [p for p in w if not is_gt_warning(p)]
    return w[:limit]


def time_per_image(sub) -> float | None:
    """The file's mean runtime per image (s): the participant's own number, not the GT's."""
    v = scoring._num(stored_scores(sub).get("mean_time_per_image_s"))
    return None if v is None or v < 0 or not math.isfinite(v) else v


# ------------------------------------------------- the scores dict of a hidden split
def _rounded(v) -> float | None:
    return shown(True, v)


def _bop_blocks():
    from u6d_bench.leaderboard.ranking import BOP

    return BOP.values()


#: what a per-object entry of a hidden-GT split keeps: names, object facts, counts
_OBJECT_KEEP = ("name", "gt", "matched", "missing", "extra", "symmetry", "diameter_m",
                "box_diagonal_m", "auc_threshold_m")
_COUNT_KEYS = ("gt", "estimates", "matched", "missing", "extra", "extra_beyond_top_n",
               "extra_without_gt", "images_in_split", "images_with_estimates")


def coarsen(scores: dict) -> dict:
    """The scores of a split whose GT is hidden, as the API may show them.

    Errors are never given (no median or mean error, no per-object error): a team could
    otherwise place a few one-row probes and trilaterate a GT translation from the exact
    distances. What remains: AUCs rounded to 0.01 (percent), counts, names and options.
    """
    out = {k: scores.get(k) for k in ("format", "format_version", "package_version",
                                      "results", "bundle", "options",
                                      "mean_time_per_image_s") if k in scores}
    counts = scores.get("counts")
    if isinstance(counts, dict):
        out["counts"] = {k: counts[k] for k in _COUNT_KEYS if k in counts}
    per = scores.get("per_object")
    if isinstance(per, dict):
        out["per_object"] = {str(o): {k: v[k] for k in _OBJECT_KEEP if k in v}
                             for o, v in per.items() if isinstance(v, dict)}
    metrics = {}
    for name, e in (scores.get("metrics") or {}).items():
        if not isinstance(e, dict):
            continue
        po = e.get("per_object") if isinstance(e.get("per_object"), dict) else {}
        metrics[name] = {
            "key": e.get("key"), "unit": e.get("unit"), "auc_kind": e.get("auc_kind"),
            "gt_evaluated": e.get("gt_evaluated"),
            "objects_excluded": e.get("objects_excluded", {}),
            "auc_pooled": _rounded(e.get("auc_pooled")),
            "auc_mean_per_object": _rounded(e.get("auc_mean_per_object")),
            "per_object": {str(o): {"name": (v or {}).get("name", ""),
                                    "auc": _rounded((v or {}).get("auc")),
                                    "gt": (v or {}).get("gt")}
                           for o, v in po.items() if isinstance(v, dict)},
        }
    out["metrics"] = metrics
    out.update(coarsen_bop(scores))

    ci = coarsen_intervals(scores.get("confidence_intervals"))
    if ci is not None:
        out["confidence_intervals"] = ci
    out["gt_hidden"] = True
    return out


def coarsen_intervals(block) -> dict | None:
    """A ``confidence_intervals`` block as a hidden-GT split may show it: AUC-like bounds
    (percent) rounded to 0.01, the method; nothing else."""
    if not isinstance(block, dict) or not isinstance(block.get("intervals"), dict):
        return None
    out = {k: block[k] for k in ("method", "unit", "images", "resamples", "seed", "level")
           if k in block}
    out["intervals"] = {
        str(g): {str(f): {k: _rounded(v.get(k)) for k in ("estimate", "low", "high")}
                 for f, v in fields.items() if isinstance(v, dict)}
        for g, fields in block["intervals"].items() if isinstance(fields, dict)}
    return out


def coarsen_bop(scores: dict) -> dict:
    """The BOP headline fractions of a hidden-GT split, rounded to 1e-4 (0.01 %, like the
    AUCs): ``{"bop19": {"bop19_average_recall": f, ...}, "bop24": {...}}``."""
    out = {}
    for _, block, field, _ in _bop_blocks():
        b = scores.get(block) if isinstance(scores, dict) else None
        if not isinstance(b, dict):
            continue
        keep = {}
        for k, v in b.items():
            if str(k).startswith(field) and not isinstance(v, dict | list):
                keep[str(k)] = shown(True, v, BOP_DECIMALS)
        out[block] = keep
    return out
