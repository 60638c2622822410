"""Whether a bundle knows its GT instances' visibility (BOP ``visib_fract``).

BOP19 evaluates only GT instances with ``visib_fract >= 0.1``; ``visib_fract`` comes from
each scene's ``scene_gt_info.json``. A bundle built from a tree without those files has
NaN there, and scoring it "BOP19-style" would silently count every instance. The build
warns (:func:`visibility_record` goes into the manifest as ``visibility``) and the
evaluator calls :func:`require_visibility` before a ``--bop19`` run.
"""

from __future__ import annotations

import numpy as np

from u6d_bench.errors import U6DError

#: manifest key holding :func:`visibility_record`
MANIFEST_KEY = "visibility"


def visibility_record(visib_fract: np.ndarray, source: str | None = None) -> dict:
    """The manifest's ``visibility`` block.

    Parameters
    ----------
    visib_fract : (G,) float
        Visible fraction of each GT instance, NaN where unknown.
    source : str, optional
        The file it was read from (``scene_gt_info.json``).

    Returns
    -------
    dict
        ``status`` ("known", "partial" or "unknown"; "known" for an empty table),
        ``known_for`` and ``gt_instances`` (counts), ``source``.
    """
    vf = np.asarray(visib_fract, dtype=np.float64).reshape(-1)
    known = int(np.isfinite(vf).sum())
    status = "known" if known == len(vf) else ("unknown" if known == 0 else "partial")
    return {"status": status, "known_for": known, "gt_instances": len(vf), "source": source}


def bundle_visibility(bundle) -> dict:
    """The bundle's ``visibility`` block; for a bundle built before the block existed,
    computed from its GT table."""
    rec = bundle.manifest.get(MANIFEST_KEY)
    if isinstance(rec, dict) and "status" in rec:
        return rec
    return visibility_record(bundle.gt.visib_fract)


def require_visibility(bundle, what: str = "--bop19") -> None:
    """Raise U6DError unless every GT instance of ``bundle`` has a known ``visib_fract``.

    Parameters
    ----------
    bundle : Bundle
    what : str
        The option that needs it, named in the message.
    """
    rec = bundle_visibility(bundle)
    if rec["status"] == "known":
        return
    n, total = rec["gt_instances"] - rec["known_for"], rec["gt_instances"]
    raise U6DError(
        f"{what} needs each GT instance's visible fraction (BOP19 scores only instances "
        f"with visib_fract >= 0.1), but bundle {bundle.split!r} has none for {n} of {total} "
        "GT instances (its dataset tree lacked scene_gt_info.json)",
        path=bundle.path,
        hint="put the dataset's scene_gt_info.json into every scene folder (BOP's test "
        "archive has them) and rebuild the bundle with u6d-bench build, or score without "
        f"{what}.",
    )


#: Bins of visible fraction used everywhere the toolkit reports occlusion.
VISIBILITY_BINS = (0.0, 0.1, 0.3, 0.5, 0.7, 0.9, 1.0)


def visibility_histogram(visib_fract: np.ndarray) -> dict:
    """GT instances per bin of visible fraction.

    Parameters
    ----------
    visib_fract : (G,) float
        Visible fraction of each GT instance in [0, 1]; NaN where unknown.

    Returns
    -------
    dict
        ``bins`` (labels such as ``"0.1-0.3"``; the last bin includes 1.0), ``counts``,
        ``fractions`` (of the instances with a known visibility), ``unknown`` (count) and
        ``share_below_0.5``.
    """
    v = np.asarray(visib_fract, dtype=np.float64)
    known = v[np.isfinite(v)]
    edges = np.array(VISIBILITY_BINS)
    counts = np.histogram(np.clip(known, 0.0, 1.0), bins=edges)[0]
    n = len(known)
    return {
        "bins": [f"{a:g}-{b:g}" for a, b in zip(edges[:-1], edges[1:])],
        "counts": counts.astype(int).tolist(),
        "fractions": (counts / n).round(4).tolist() if n else [0.0] * len(counts),
        "unknown": int(len(v) - n),
        "share_below_0.5": round(float((known < 0.5).mean()), 4) if n else None,
    }
