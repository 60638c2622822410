"""Bootstrap intervals of the ranked scores and the ties between neighbours in a ranking.

The scoring worker draws one seeded set of image resamples per split
(:func:`u6d_bench.evaluation.bootstrap.resample_images` on the bundle's GT, the same
seed and count for every submission), so the resampled scores of two submissions of a
split are paired: their difference, resample by resample, is the paired bootstrap of
``u6d-eval a.csv b.csv --ci``. The worker stores each submission's ``confidence_intervals``
block in its scores.json and, outside scores.json (never served), the resampled headline
AUCs (:func:`pack_replicates`); the ranking page reads both back here.
"""

from __future__ import annotations

import base64
import json

import numpy as np

from u6d_bench.leaderboard import scoring

#: the worker's bootstrap: resamples, seed (the same for every submission of a split)
RESAMPLES = 1000
SEED = 0
LEVEL = 0.95
#: private key of the scorer's dict that carries the replicates to the worker
REPLICATES_KEY = "_leaderboard_replicates"

#: the BOP headline scores: key -> (label, scores.json block, field (a fraction), column)
BOP = {
    "bop19": ("BOP19 AR", "bop19", "bop19_average_recall", "bop19_ar"),
    "bop24": ("BOP24 AP", "bop24", "bop24_mAP", "bop24_ap"),
}
#: every metric a split may be ranked by (add-split --rank-by)
RANK_BY = ("iadd", "add", "adds", "acpd", *BOP)
#: sorts by the unweighted mean of the per-object AUCs: ``"<metric>_mean"`` -> metric
MEAN_SORTS = {f"{k}_mean": k for k in scoring.HEADLINE}
#: the ``sort`` query parameter of the ranking page and API
SORT_PATTERN = "^(" + "|".join((*RANK_BY, *MEAN_SORTS, "date", "method")) + ")$"
#: submission column of each rankable metric
COLUMN = {"iadd": "iadd_auc", "add": "add_auc", "adds": "adds_auc", "acpd": "acpd_auc",
          **{k: v[3] for k, v in BOP.items()}}


def bop_headline(scores: dict) -> dict[str, float | None]:
    """``{"bop19": AR %, "bop24": mAP %}`` out of a scores dict (None where not computed:
    BOP19's AR needs AR_VSD, i.e. depth in the bundle's BOP tables)."""
    out = {}
    for key, (_, block, field, _) in BOP.items():
        b = scores.get(block) if isinstance(scores, dict) else None
        v = scoring._num(b.get(field)) if isinstance(b, dict) else None
        out[key] = None if v is None else 100.0 * v
    return out


def evaluator_options(rank_by: str | None) -> dict:
    """What the worker passes to the evaluator for a split ranked by ``rank_by``."""
    return {rank_by: True} if rank_by in BOP else {}


def check_rank_by(rank_by: str, bundle) -> str:
    """``rank_by`` if the split can be ranked by it, else a U6DError naming the fix."""
    from u6d_bench.errors import U6DError

    if rank_by not in RANK_BY:
        raise U6DError(f"unknown ranking metric {rank_by!r}",
                       hint="pass --rank-by one of " + ", ".join(RANK_BY))
    if rank_by in BOP:
        from u6d_bench.evaluation.bop import tables_of

        try:
            tables_of(bundle)
        except U6DError as e:
            raise U6DError(f"--rank-by {rank_by}: {e.message}", path=e.path,
                           hint=e.hint) from None
    return rank_by


def columns(split, present) -> list[tuple[str, str, str]]:
    """``[(key, label, submission column)]`` of a ranking: the AUCs, and the BOP scores
    where the split is ranked by one or some submission has it (``present``: those BOP
    keys, :func:`u6d_bench.leaderboard.board.bop_columns`)."""
    # a headline metric registered at run time has no submission column to rank by
    out = [(k, label, COLUMN[k]) for k, (label, _) in scoring.HEADLINE.items() if k in COLUMN]
    for key, (label, _, _, col) in BOP.items():
        if getattr(split, "rank_by", None) == key or key in present:
            out.append((key, label, col))
    return out


def default_sort(split, sort: str | None) -> str:
    """The sort of a ranking page: the one asked for, else the split's ranking metric."""
    return sort or getattr(split, "rank_by", None) or "iadd"


def metric_of(sort: str) -> str:
    """The metric a sort is on (``"iadd_mean"`` -> ``"iadd"``; others unchanged)."""
    return MEAN_SORTS.get(sort, sort)


def rank_sort(split, sort: str) -> str:
    """The sort the rank numbers follow: the page's sort when it is a shown metric (or
    its mean per object), else the split's ranking metric (sorted by date or method)."""
    if sort in RANK_BY or sort in MEAN_SORTS:
        return sort
    return getattr(split, "rank_by", None) or "iadd"


def bootstrap(ev, bundle, n_resamples: int = RESAMPLES, seed: int = SEED) -> tuple[dict, dict]:
    """``(confidence_intervals block, packed replicates)`` of one evaluation.

    Parameters
    ----------
    ev : Evaluation
        ``evaluate_file``'s result for the submission.
    bundle : Bundle
        The split it was scored against (its GT images are resampled).
    """
    from u6d_bench.evaluation.bootstrap import (
        confidence_intervals,
        replicates,
        resample_images,
    )

    res = resample_images(bundle.gt.scene_id, bundle.gt.im_id, n_resamples, seed)
    reps = replicates(ev, res)
    block = confidence_intervals(ev, res, LEVEL, reps=reps)
    return block, pack_replicates(reps[1], res)


def pack_replicates(rep: dict, resampling) -> dict:
    """The resampled pooled AUCs of the headline metrics, as base64 float32 (JSON-safe)."""
    out = {"resamples": int(resampling.n_resamples), "seed": int(resampling.seed),
           "images": int(resampling.n_images), "auc_pooled": {}}
    for key, (_, names) in scoring.HEADLINE.items():
        for name in names:
            v = rep.get((name, "auc_pooled"))
            if v is not None:
                a = np.asarray(v, dtype="<f4")
                out["auc_pooled"][key] = base64.b64encode(a.tobytes()).decode("ascii")
                break
    return out


def unpack_replicates(text: str | dict | None, key: str) -> tuple[tuple, np.ndarray] | None:
    """``(resampling identity, (B,) resampled pooled AUC %)`` of a headline metric, or None
    (``text``: the stored JSON, or it decoded)."""
    if not text:
        return None
    try:
        d = text if isinstance(text, dict) else json.loads(text)
        raw = base64.b64decode(d["auc_pooled"][key], validate=True)
        ident = (int(d["resamples"]), int(d["seed"]), int(d["images"]))
    except (ValueError, KeyError, TypeError):
        return None
    a = np.frombuffer(raw, dtype="<f4").astype(np.float64)
    return (ident, a) if len(a) == ident[0] else None


def interval(scores: dict, key: str, *, hidden: bool) -> tuple[float, float] | None:
    """The 95 % interval (percent) of a headline metric's pooled AUC in a scores dict, as
    a split may show it (:func:`u6d_bench.leaderboard.egress.shown`: rounded to 0.01 like
    the AUCs when the split's GT is hidden)."""
    from u6d_bench.leaderboard import egress

    block = scores.get("confidence_intervals") if isinstance(scores, dict) else None
    ints = block.get("intervals") if isinstance(block, dict) else None
    if not isinstance(ints, dict):
        return None
    for name in scoring.HEADLINE[key][1] if key in scoring.HEADLINE else (key,):
        e = (ints.get(name) or {}).get("auc_pooled") if isinstance(ints.get(name), dict) else None
        if isinstance(e, dict):
            lo, hi = scoring._num(e.get("low")), scoring._num(e.get("high"))
            if lo is None or hi is None:
                return None
            return egress.shown(hidden, lo), egress.shown(hidden, hi)
    return None


def tied(a: np.ndarray, b: np.ndarray, level: float = LEVEL) -> bool:
    """True if the paired bootstrap interval of ``a - b`` contains 0 (not significant)."""
    d = a - b
    d = d[np.isfinite(d)]
    if len(d) == 0:
        return False
    lo, hi = np.percentile(d, [100 * (1 - level) / 2, 100 * (1 + level) / 2])
    return bool(lo <= 0.0 <= hi)


def tie_flags(reps: list) -> list[bool]:
    """For ranked entries best first, each one's tie mark: its paired difference to the
    entry just above (on the same resampling: same seed, count and images) is not
    significant at 95 %. ``reps``: :func:`unpack_replicates` of each entry (None: none)."""
    out = []
    above = None
    for mine in reps:
        out.append(mine is not None and above is not None and mine[0] == above[0]
                   and tied(mine[1], above[1]))
        above = mine
    return out


def api_marks(marks: dict[int, dict], sub_id: int) -> dict:
    """``{"ci": [low, high] or None, "tie": bool}`` of one entry, for the JSON API."""
    m = marks.get(sub_id) or {}
    return {"ci": None if m.get("ci") is None else list(m["ci"]), "tie": bool(m.get("tie"))}


def time_per_image(scores: dict) -> float | None:
    """The file's mean runtime per image, s (the CSV's ``time`` column; scores.json's
    ``mean_time_per_image_s``), or None where the file gave none (time -1)."""
    v = scoring._num(scores.get("mean_time_per_image_s")) if isinstance(scores, dict) else None
    return None if v is None or v < 0 else v
