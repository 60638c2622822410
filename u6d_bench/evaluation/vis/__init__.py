"""Pose overlays and the ``u6d-vis`` gallery (see ``docs/evaluation.md``, section 7).

``make_gallery(bundle, results, out_dir, ...)`` writes PNGs and a static index.html;
:mod:`~u6d_bench.evaluation.vis.draw` renders and draws;
:mod:`~u6d_bench.evaluation.vis.symmetric` finds the symmetric GT copy IADD chose.
"""

from u6d_bench.evaluation.vis.gallery import Gallery, gt_hidden, make_gallery

__all__ = ["Gallery", "gt_hidden", "make_gallery"]
