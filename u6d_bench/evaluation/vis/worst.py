"""One worst-case crop with the estimate only (the leaderboard's submission page).

:func:`worst_estimate_crop` ranks the matched GT instances by their IADD error (the
evaluator's own matching, :func:`~u6d_bench.evaluation.evaluate.evaluate`), takes the
``n`` largest and draws each estimate IADD matched to it as ``u6d-vis --worst`` does,
through the gallery's hide-GT path: no GT outline, no symmetric copy, no error label.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.evaluation.vis.gallery import (
    MeshCache,
    _Context,
    _picture,
    gt_hidden,
    open_images,
    worst_instances,
)


def worst_estimate_crops(bundle, results, n: int, data_root) -> list[np.ndarray]:
    """The crops around the estimates of the ``n`` worst matched instances (by IADD).

    Parameters
    ----------
    bundle : Bundle
        The split; its GT must be public (a hidden-GT split is refused: ranking by error
        would leak the GT).
    results : ResultTable
    n : int
        How many (the worst first).
    data_root : str or Path
        The dataset folder the bundle was built from (images and meshes).

    Returns
    -------
    list of (H, W, 3) uint8 arrays
        Fewer than ``n`` where fewer instances were matched.
    """
    from u6d_bench.evaluation.evaluate import evaluate

    if gt_hidden(bundle):
        raise U6DError("the worst instances are ranked by their GT error, and this split's "
                       "GT is hidden", hint="show images chosen without the GT instead.")
    line = np.asarray(results.line).copy()
    table = dataclasses.replace(results, line=np.arange(1, len(results) + 1))
    err = evaluate(bundle, table, metrics=["IADD"]).errors
    rows = worst_instances(err, "iadd_m", int(n))
    if not len(rows):
        return []
    ds = open_images(bundle, data_root, scenes=sorted({int(s) for s in bundle.gt.scene_id[rows]}))
    frames = {(f.scene_id, f.im_id): f for f in ds.frames()}
    ctx = _Context(bundle, table, err, {"IADD": "iadd_m"}, "IADD", MeshCache(ds.objects()),
                   frames, show_gt=False, symmetric=False, results_line=line)
    lines = err["iadd_line"].to_numpy()
    out = []
    for g in rows.tolist():
        s, i = int(bundle.gt.scene_id[g]), int(bundle.gt.im_id[g])
        pic, _ = _picture(ctx, s, i, np.array([int(lines[g]) - 1]), np.array([g]), crop=True)
        out.append(pic)
    return out
