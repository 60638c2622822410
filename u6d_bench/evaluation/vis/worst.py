"""One worst-case crop with the estimate only (the leaderboard's submission page).

:func:`worst_estimate_crop` ranks the matched GT instances by their IADD error (the
evaluator's own matching, :func:`~u6d_bench.evaluation.evaluate.evaluate`), takes the
``k``-th largest and draws the estimate IADD matched to it as ``u6d-vis --worst`` does,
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


def worst_estimate_crop(bundle, results, k: int, data_root) -> np.ndarray | None:
    """The crop around the estimate of the ``k``-th worst matched instance (by IADD).

    Parameters
    ----------
    bundle : Bundle
        The split; its GT must be public (a hidden-GT split is refused: ranking by error
        would leak the GT).
    results : ResultTable
    k : int
        0 for the worst, 1 for the second worst, ...
    data_root : str or Path
        The dataset folder the bundle was built from (images and meshes).

    Returns
    -------
    (H, W, 3) uint8 array, or None
        None when fewer than ``k + 1`` instances were matched.
    """
    from u6d_bench.evaluation.evaluate import evaluate

    if gt_hidden(bundle):
        raise U6DError("the worst instances are ranked by their GT error, and this split's "
                       "GT is hidden", hint="show images chosen without the GT instead.")
    line = np.asarray(results.line).copy()
    table = dataclasses.replace(results, line=np.arange(1, len(results) + 1))
    err = evaluate(bundle, table, metrics=["IADD"]).errors
    rows = worst_instances(err, "iadd_m", int(k) + 1)
    if len(rows) <= k:
        return None
    g = int(rows[k])
    e = int(err["iadd_line"].to_numpy()[g]) - 1
    s, i = int(bundle.gt.scene_id[g]), int(bundle.gt.im_id[g])
    ds = open_images(bundle, data_root, scenes=[s])
    frames = {(f.scene_id, f.im_id): f for f in ds.frames()}
    ctx = _Context(bundle, table, err, {"IADD": "iadd_m"}, "IADD", MeshCache(ds.objects()),
                   frames, show_gt=False, symmetric=False, results_line=line)
    pic, _ = _picture(ctx, s, i, np.array([e]), np.array([g]), crop=True)
    return pic
