"""Typed ``scores.json``: frozen dataclasses over the dict that :func:`evaluate` builds.

:class:`Scores` is what the Python API returns (``u6d_bench.evaluate``): the same content
as ``scores.json``, with attribute access, ``auc(metric)``, ``per_object(metric)`` and
``to_frame()`` for pandas. ``Scores.from_json(d).to_json() == d`` for every dict that
:func:`~u6d_bench.evaluation.evaluate` writes, key order included, so a ``scores.json``
written from a :class:`Scores` is byte-identical to one written from the dict. A key this
module does not know (from a newer writer) is kept in the ``other`` field of its level and
written back after the known keys.

Values are stored as they come (no conversion), so numbers round-trip exactly.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from u6d_bench.errors import U6DError


def _split(d: Mapping, known: tuple[str, ...], where: str) -> tuple[dict, dict]:
    """The known keys of ``d`` (missing ones refused) and the rest, both in order."""
    if not isinstance(d, Mapping):
        raise U6DError(f"scores: {where} should be a JSON object, got {type(d).__name__}")
    missing = [k for k in known if k not in d]
    if missing:
        raise U6DError(f"scores: {where} lacks {', '.join(missing)}",
                       hint="is this a scores.json written by u6d-eval?")
    return {k: d[k] for k in known}, {k: v for k, v in d.items() if k not in known}


@dataclass(frozen=True)
class Counts:
    """How many GT instances, estimates, matches and extras an evaluation saw.

    Attributes
    ----------
    gt, estimates, matched, missing : int
        GT instances in the split; rows of the result file kept; GT instances with an
        estimate; GT instances without one (scored as ``inf``).
    extra, extra_beyond_top_n, extra_without_gt : int
        Estimates not matched: all of them; those beyond the top-n of a group that has
        GT; those for a (scene, image, object) without GT.
    images_in_split, images_with_estimates : int
        Images of the split; images with at least one estimate.
    other : dict
        Keys this version does not know, kept for the round trip.
    """

    gt: int
    estimates: int
    matched: int
    missing: int
    extra: int
    extra_beyond_top_n: int
    extra_without_gt: int
    images_in_split: int
    images_with_estimates: int
    other: dict = field(default_factory=dict)

    _KEYS = ("gt", "estimates", "matched", "missing", "extra", "extra_beyond_top_n",
             "extra_without_gt", "images_in_split", "images_with_estimates")

    @classmethod
    def from_json(cls, d: Mapping) -> Counts:
        known, other = _split(d, cls._KEYS, "counts")
        return cls(**known, other=other)

    def to_json(self) -> dict:
        return {**{k: getattr(self, k) for k in self._KEYS}, **self.other}


@dataclass(frozen=True)
class ObjectSummary:
    """One object of the split: its counts, symmetry and sizes (``scores.json`` ``per_object``).

    Attributes
    ----------
    obj_id : int
    name : str
    gt, matched, missing, extra : int
        As in :class:`Counts`, for this object.
    symmetry : str
        The symmetry group's name (``C1``, ``C2``, ``Cinf``, ``Dinf``, ...).
    diameter_m, box_diagonal_m : float
        Model diameter and bounding-box diagonal, metres.
    auc_threshold_m : float or None
        The relative AUC's threshold for this object (None in absolute mode).
    other : dict
    """

    obj_id: int
    name: str
    gt: int
    matched: int
    missing: int
    extra: int
    symmetry: str
    diameter_m: float
    box_diagonal_m: float
    auc_threshold_m: float | None = None
    other: dict = field(default_factory=dict)

    _KEYS = ("name", "gt", "matched", "missing", "extra", "symmetry", "diameter_m",
             "box_diagonal_m")

    @classmethod
    def from_json(cls, obj_id: str, d: Mapping) -> ObjectSummary:
        known, other = _split(d, cls._KEYS, f"per_object[{obj_id}]")
        thr = other.pop("auc_threshold_m", None)
        return cls(obj_id=int(obj_id), **known, auc_threshold_m=thr, other=other)

    def to_json(self) -> dict:
        out = {k: getattr(self, k) for k in self._KEYS}
        if self.auc_threshold_m is not None:
            out["auc_threshold_m"] = self.auc_threshold_m
        return {**out, **self.other}


@dataclass(frozen=True)
class ObjectAUC:
    """One object's AUC under one metric (percent) and its GT instance count."""

    obj_id: int
    name: str
    auc: float
    gt: int
    other: dict = field(default_factory=dict)

    @classmethod
    def from_json(cls, obj_id: str, d: Mapping) -> ObjectAUC:
        known, other = _split(d, ("name", "auc", "gt"), f"per-object AUC of {obj_id}")
        return cls(obj_id=int(obj_id), **known, other=other)

    def to_json(self) -> dict:
        return {"name": self.name, "auc": self.auc, "gt": self.gt, **self.other}


@dataclass(frozen=True)
class MetricScore:
    """One metric's scores (``scores.json`` ``metrics[<name>]``).

    Attributes
    ----------
    name : str
        Display name (``ADD-S``); ``key`` is the registry key (``add_s``).
    unit : str
        ``m``, ``px`` or ``deg``; only metrics in metres have an AUC.
    objects_excluded : dict[int, str]
        Objects the metric is not defined for, with the reason.
    gt_evaluated : int
        GT instances scored (those of excluded objects are not).
    median_error, mean_error_matched : float or None
        Over matched instances, in ``unit``.
    auc_kind : str or None
        ``relative`` or ``absolute``; None for a metric without AUC.
    auc_pooled, auc_mean_per_object : float or None
        Percent.
    objects : dict[int, ObjectAUC]
        Per-object AUC (``per_object`` in the JSON).
    note : str or None
        Why there is no AUC, for metrics not in metres.
    """

    name: str
    key: str
    unit: str
    objects_excluded: dict[int, str]
    gt_evaluated: int
    median_error: float | None
    mean_error_matched: float | None
    auc_kind: str | None
    auc_pooled: float | None
    auc_mean_per_object: float | None
    objects: dict[int, ObjectAUC]
    note: str | None = None
    other: dict = field(default_factory=dict)

    _KEYS = ("key", "unit", "objects_excluded", "gt_evaluated", "median_error",
             "mean_error_matched", "auc_kind", "auc_pooled", "auc_mean_per_object",
             "per_object")

    @classmethod
    def from_json(cls, name: str, d: Mapping) -> MetricScore:
        known, other = _split(d, cls._KEYS, f"metrics[{name}]")
        note = other.pop("note", None)
        return cls(
            name=name, key=known["key"], unit=known["unit"],
            objects_excluded={int(o): r for o, r in known["objects_excluded"].items()},
            gt_evaluated=known["gt_evaluated"], median_error=known["median_error"],
            mean_error_matched=known["mean_error_matched"], auc_kind=known["auc_kind"],
            auc_pooled=known["auc_pooled"], auc_mean_per_object=known["auc_mean_per_object"],
            objects={int(o): ObjectAUC.from_json(o, v) for o, v in known["per_object"].items()},
            note=note, other=other,
        )

    def __repr__(self) -> str:
        if self.auc_pooled is not None:
            head = f"AUC {self.auc_pooled:.2f} % ({self.auc_kind})"
        elif self.median_error is not None:
            head = f"median error {self.median_error:.4g} {self.unit}"
        else:
            head = "no matched instance"
        return (f"MetricScore({self.name}: {head}, {self.gt_evaluated} GT, "
                f"{len(self.objects)} objects)")

    def to_json(self) -> dict:
        out = {
            "key": self.key, "unit": self.unit,
            "objects_excluded": {str(o): r for o, r in self.objects_excluded.items()},
            "gt_evaluated": self.gt_evaluated, "median_error": self.median_error,
            "mean_error_matched": self.mean_error_matched, "auc_kind": self.auc_kind,
            "auc_pooled": self.auc_pooled, "auc_mean_per_object": self.auc_mean_per_object,
            "per_object": {str(o): v.to_json() for o, v in self.objects.items()},
        }
        if self.note is not None:
            out["note"] = self.note
        return {**out, **self.other}


#: The toolkit's figure keys by the names papers use (``Scores.to_frame``, reprs).
_BOP_SHORT = {
    "bop19_average_recall_vsd": "AR_VSD", "bop19_average_recall_mssd": "AR_MSSD",
    "bop19_average_recall_mspd": "AR_MSPD", "bop19_average_recall": "AR",
    "bop24_mAP_mssd": "mAP_MSSD", "bop24_mAP_mssd_mm": "mAP_MSSD_mm",
    "bop24_mAP_mspd": "mAP_MSPD", "bop24_mAP": "mAP", "bop25_mAP": "mAP (BOP25)",
    "bop25_mAP_mm": "mAP_mm (BOP25)",
}


@dataclass(frozen=True)
class BopScores:
    """A BOP protocol's figures (``scores.json`` ``bop19`` or ``bop24``), as the toolkit names them.

    Attributes
    ----------
    protocol : str
        ``bop19`` or ``bop24``.
    script : str
        The toolkit script it equals (``scripts/eval_bop19_pose.py``, ...).
    toolkit_commit : str
        The toolkit commit the conformance suite checks against.
    figures : dict[str, float | None]
        The script's headline numbers, fractions in [0, 1]: BOP19
        ``bop19_average_recall_{vsd,mssd,mspd}``, ``bop19_average_recall``; BOP24
        ``bop24_mAP_mssd``, ``bop24_mAP_mssd_mm``, ``bop24_mAP_mspd``, ``bop24_mAP``,
        ``bop25_mAP``, ``bop25_mAP_mm``.
    per_error : dict
        Per error (``vsd``, ``mssd``, ...): recalls or APs per threshold, match counts,
        ``per_object``.
    other : dict
        Everything else the protocol wrote (times, targets, ``valid_gt``, notes), kept.
    """

    protocol: str
    script: str
    toolkit_commit: str
    figures: dict
    per_error: dict
    other: dict = field(default_factory=dict)

    _HEAD = ("protocol", "script", "toolkit_commit")

    @classmethod
    def from_json(cls, d: Mapping) -> BopScores:
        known, rest = _split(d, cls._HEAD, "bop")
        figures = {k: v for k, v in rest.items()
                   if (k.startswith("bop19_average_recall") or "_mAP" in k)
                   and not k.endswith("_time_per_image")}
        return cls(**known, figures=figures, per_error=dict(rest.get("per_error", {})),
                   other={k: v for k, v in rest.items() if k not in figures})

    def to_json(self) -> dict:
        out = {k: getattr(self, k) for k in self._HEAD}
        out.update(self.figures)
        out.update(self.other)
        return out

    @property
    def average_recall(self) -> float | None:
        """BOP19's AR (the mean of AR_VSD, AR_MSSD and AR_MSPD; None without VSD)."""
        return self.figures.get("bop19_average_recall")

    # The toolkit's headline figures by their short names (fractions in [0, 1]; None
    # where this protocol has no such figure or it was not computed, e.g. AR_VSD
    # without depth, or ar_mssd of a BOP24 entry).
    @property
    def ar_vsd(self) -> float | None:
        """BOP19's AR_VSD (``bop19_average_recall_vsd``; None without depth)."""
        return self.figures.get("bop19_average_recall_vsd")

    @property
    def ar_mssd(self) -> float | None:
        """BOP19's AR_MSSD (``bop19_average_recall_mssd``)."""
        return self.figures.get("bop19_average_recall_mssd")

    @property
    def ar_mspd(self) -> float | None:
        """BOP19's AR_MSPD (``bop19_average_recall_mspd``)."""
        return self.figures.get("bop19_average_recall_mspd")

    @property
    def map_mssd(self) -> float | None:
        """BOP24's mAP_MSSD (``bop24_mAP_mssd``)."""
        return self.figures.get("bop24_mAP_mssd")

    @property
    def map_mspd(self) -> float | None:
        """BOP24's mAP_MSPD (``bop24_mAP_mspd``)."""
        return self.figures.get("bop24_mAP_mspd")

    @property
    def map(self) -> float | None:
        """BOP24's mAP (``bop24_mAP``, the mean of mAP_MSSD and mAP_MSPD)."""
        return self.figures.get("bop24_mAP")

    def per_object(self) -> dict[str, dict[int, float]]:
        """Per error (``vsd``, ``mssd``, ``mspd``, ``mssd_mm``): each object's AR (BOP19) or
        AP (BOP24), fractions, keyed by integer ``obj_id`` (the JSON's keys are strings)."""
        return {e: {int(o): v for o, v in d["per_object"].items()}
                for e, d in self.per_error.items()
                if isinstance(d, Mapping) and isinstance(d.get("per_object"), Mapping)}

    def __repr__(self) -> str:
        figs = ", ".join(f"{_BOP_SHORT.get(k, k)} {v:.4f}" for k, v in self.figures.items()
                         if isinstance(v, (int, float)))
        return f"BopScores({self.protocol}: {figs or 'no figures'})"


@dataclass(frozen=True)
class Provenance:
    """What was scored against what, how, by which version.

    Attributes
    ----------
    format, format_version : str, int
        ``u6d-scores``, 1.
    package_version : str
        The u6d-bench that scored.
    results : dict
        The result file: ``path``, ``sha256``, ``rows``, ``valid_rows``,
        ``dropped_invalid_rows``, ``skip_invalid_rows``, ``warnings``.
    bundle : dict
        The split: ``split``, ``source``, ``source_split``, ``camera``, ``sha256``,
        ``path``, ``format_version``, ``built_with``.
    options : dict
        ``metrics``, ``auc``, ``auc_threshold``, ``auc_factor``, ``max_threshold_m``,
        ``bop19``, ``continuous_steps``, ``matching``.
    """

    format: str
    format_version: int
    package_version: str
    results: dict
    bundle: dict
    options: dict

    _KEYS = ("format", "format_version", "package_version", "results", "bundle", "options")

    @property
    def split(self) -> str | None:
        """The split's name (None if the scores.json has none)."""
        return self.bundle.get("split")

    @property
    def bundle_sha256(self) -> str | None:
        """The sha256 of the bundle scored against (the benchmark's identity; None if the
        scores.json has none)."""
        return self.bundle.get("sha256")

    def to_json(self) -> dict:
        return {k: getattr(self, k) for k in self._KEYS}


@dataclass(frozen=True)
class Scores:
    """An evaluation's scores: what ``u6d-eval`` writes to ``scores.json``, typed.

    Attributes
    ----------
    provenance : Provenance
    counts : Counts
    mean_time_per_image_s : float or None
        Mean of the result file's per-image times (None if any is unknown).
    objects : dict[int, ObjectSummary]
        Per object of the split (``per_object`` in the JSON).
    metrics : dict[str, MetricScore]
        Per metric, by display name, in the order evaluated.
    bop19, bop24 : BopScores or None
        Present when ``--bop19`` / ``--bop24`` was asked for.
    other : dict
        Top-level keys this version does not know.

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.datasets.examples import toy_bundle, toy_estimates
    >>> bundle = toy_bundle()  # a 10 cm cube in 2 images
    >>> estimates = toy_estimates()  # image 0 only, 1 cm off
    >>> from u6d_bench.evaluation import Scores, evaluate_table
    >>> doc = evaluate_table(bundle, estimates, metrics=["ADD", "RE"]).scores  # scores.json
    >>> s = Scores.from_json(doc)
    >>> s.to_json() == doc
    True
    >>> s.counts.gt, s.objects[1].name, s.metric("re").unit, round(s.auc("ADD"), 3)
    (2, 'cube', 'deg', 44.226)
    >>> s.per_object("ADD").round(3)  # doctest: +NORMALIZE_WHITESPACE
            name  gt     auc
    obj_id
    1       cube   2  44.226
    """

    provenance: Provenance
    counts: Counts
    mean_time_per_image_s: float | None
    objects: dict[int, ObjectSummary]
    metrics: dict[str, MetricScore]
    bop19: BopScores | None = None
    bop24: BopScores | None = None
    other: dict = field(default_factory=dict)
    #: Top-level key order of the dict this was read from (kept when writing it back).
    key_order: tuple[str, ...] = ()

    _KEYS = Provenance._KEYS + ("counts", "mean_time_per_image_s", "per_object", "metrics")

    def __repr__(self) -> str:
        """A few lines: split, counts, each metric's pooled AUC, the BOP figures (the full
        content is ``to_json()``; per object, ``to_frame()``)."""
        c = self.counts
        split = self.provenance.split
        lines = [f"Scores(split {split!r}: {len(self.objects)} objects, {c.gt} GT, "
                 f"{c.matched} matched, {c.missing} missing, {c.extra} extra"]
        aucs = [f"{n} {m.auc_pooled:.2f}" for n, m in self.metrics.items()
                if m.auc_pooled is not None]
        if aucs:
            lines.append("  AUC % (pooled): " + ", ".join(aucs))
        others = [n for n, m in self.metrics.items() if m.auc_pooled is None]
        if others:
            lines.append("  without AUC: " + ", ".join(others) + " (see .metric(name))")
        for bop in (self.bop19, self.bop24):
            if bop is not None:
                lines.append(f"  {bop!r}")
        return "\n".join(lines) + ")"

    # -- JSON ---------------------------------------------------------------------------

    @classmethod
    def from_json(cls, data: Mapping | str | bytes) -> Scores:
        """From the ``scores.json`` dict (``Evaluation.scores``) or its JSON text."""
        if isinstance(data, (str, bytes)):
            try:
                data = json.loads(data)
            except ValueError as e:
                raise U6DError(f"scores: not JSON ({e})") from None
        known, other = _split(data, cls._KEYS, "scores")
        bop = other.pop("bop19", None)
        bop24 = other.pop("bop24", None)
        return cls(
            provenance=Provenance(**{k: known[k] for k in Provenance._KEYS}),
            counts=Counts.from_json(known["counts"]),
            mean_time_per_image_s=known["mean_time_per_image_s"],
            objects={int(o): ObjectSummary.from_json(o, v)
                     for o, v in known["per_object"].items()},
            metrics={m: MetricScore.from_json(m, v) for m, v in known["metrics"].items()},
            bop19=None if bop is None else BopScores.from_json(bop),
            bop24=None if bop24 is None else BopScores.from_json(bop24),
            other=other,
            key_order=tuple(data),
        )

    def to_json(self) -> dict:
        """The ``scores.json`` dict (equal to the one this was read from)."""
        out = {
            **self.provenance.to_json(),
            "counts": self.counts.to_json(),
            "mean_time_per_image_s": self.mean_time_per_image_s,
            "per_object": {str(o): v.to_json() for o, v in self.objects.items()},
            "metrics": {m: v.to_json() for m, v in self.metrics.items()},
        }
        if self.bop19 is not None:
            out["bop19"] = self.bop19.to_json()
        if self.bop24 is not None:
            out["bop24"] = self.bop24.to_json()
        out.update(self.other)
        first = [k for k in self.key_order if k in out]
        return {**{k: out[k] for k in first}, **out}

    @classmethod
    def read(cls, path: str | Path) -> Scores:
        """Read a ``scores.json`` file."""
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as e:
            raise U6DError(f"cannot read scores ({e.strerror})", path=path) from None
        return cls.from_json(text)

    # -- queries --------------------------------------------------------------------------

    def metric(self, name: str) -> MetricScore:
        """The scores of one metric, by display, command-line or registry name.

        Raises
        ------
        U6DError
            The metric was not evaluated (the message lists those that were).
        """
        if name in self.metrics:
            return self.metrics[name]
        from u6d_bench.metrics.registry import METRICS

        want = name.strip().upper().replace("_", "-")
        for m in self.metrics.values():
            info = METRICS.get(m.key)  # its spellings (ADDS, ADI, ...) from the catalogue
            if want in (m.name.upper(), m.key.upper().replace("_", "-")) or (
                    info is not None and want in info.spellings):
                return m
        raise U6DError(f"metric {name!r} was not evaluated",
                       hint=f"evaluated: {', '.join(self.metrics) or 'none'}; pass "
                            f"metrics=[...] to evaluate() for others.")

    def auc(self, metric: str, *, mean_per_object: bool = False) -> float:
        """A metric's AUC in percent: pooled over all instances, or the mean per object.

        Raises
        ------
        U6DError
            The metric was not evaluated or has no AUC (RE, TE and MSPD are not in metres).
        """
        m = self.metric(metric)
        value = m.auc_mean_per_object if mean_per_object else m.auc_pooled
        if value is None:
            raise U6DError(f"{m.name} has no AUC (its unit is {m.unit})",
                           hint="use its median_error, or an AUC metric (ADD, ADD-S, IADD).")
        return value

    def per_object(self, metric: str):
        """One metric's AUC per object: a pandas DataFrame indexed by ``obj_id``.

        Columns ``name``, ``gt`` (instances) and ``auc`` (percent).
        """
        import pandas as pd

        m = self.metric(metric)
        rows = [{"obj_id": o, "name": v.name, "gt": v.gt, "auc": v.auc}
                for o, v in m.objects.items()]
        return pd.DataFrame(rows, columns=["obj_id", "name", "gt", "auc"]).set_index("obj_id")

    def to_frame(self):
        """One row per object: counts, symmetry and each metric's AUC (percent).

        A pandas DataFrame indexed by ``obj_id`` with columns ``name``, ``gt``,
        ``matched``, ``missing``, ``extra``, ``symmetry``, then one ``<metric> AUC``
        column per metric with an AUC (NaN for an object the metric excludes), then,
        when the BOP protocols ran, each object's BOP19 recalls ``AR_VSD (BOP19)``,
        ``AR_MSSD (BOP19)``, ``AR_MSPD (BOP19)`` and BOP24 APs ``AP_MSSD (BOP24)``, ...,
        all in **percent** like the AUCs (the toolkit's fractions x 100; NaN for an object
        the protocol has no target of). The index is the integer ``obj_id``.
        """
        import pandas as pd

        bop_cols: dict[str, dict[int, float]] = {}
        for bop, label in ((self.bop19, "AR"), (self.bop24, "AP")):
            if bop is None:
                continue
            for err, per in bop.per_object().items():
                bop_cols[f"{label}_{err.upper().replace('_MM', '_mm')} "
                         f"({bop.protocol.upper()})"] = per
        rows = []
        for o, s in self.objects.items():
            row = {"obj_id": o, "name": s.name, "gt": s.gt, "matched": s.matched,
                   "missing": s.missing, "extra": s.extra, "symmetry": s.symmetry}
            for name, m in self.metrics.items():
                if m.auc_kind is not None:
                    a = m.objects.get(o)
                    row[f"{name} AUC"] = float("nan") if a is None else a.auc
            for col, per in bop_cols.items():
                v = per.get(o)
                row[col] = float("nan") if v is None else 100.0 * float(v)
            rows.append(row)
        return pd.DataFrame(rows).set_index("obj_id")

    def summary(self) -> dict[str, float]:
        """Pooled AUC (percent) of every metric that has one, by display name."""
        return {n: m.auc_pooled for n, m in self.metrics.items() if m.auc_pooled is not None}
