"""A minimal u6d-bench estimator: every object at the centroid of the observed surface.

It shows the whole plugin contract and nothing else: subclass ``Estimator``, name it,
list its options with defaults, take the objects once in ``setup``, and return
``Estimate`` records (model -> camera, metres) from ``estimate``. ``u6d-predict`` reads
the images, times each one, and writes the result CSV.
"""

from __future__ import annotations

import numpy as np

from u6d_bench.baselines import Estimator
from u6d_bench.baselines.scene import backproject
from u6d_bench.records import Estimate


class CentroidEstimator(Estimator):
    """Identity rotation; translation = centroid of the depth points (of the mask if any)
    pushed back by ``depth_offset`` x the object's diameter, minus the model's centre."""

    name = "example-centroid"
    extras = ()  # `pip install 'u6d-bench[...]'` extras this method needs
    requires = ()  # importable modules it needs (checked by `u6d-predict --list`)
    defaults = {"depth_offset": 0.25, "max_depth_m": 2.0}

    def setup(self, objects):
        # model-frame centre of each object's evaluation points, and its size
        self.centres = {i: o.points.mean(axis=0) for i, o in objects.items()}
        self.diameters = {i: o.diameter_m for i, o in objects.items()}

    def estimate(self, frame, rgb, depth_m, obj_ids, masks=None):
        out = []
        for obj_id in obj_ids:
            mask = masks.get(obj_id) if masks else None
            pts, _ = backproject(
                depth_m, frame.K, mask=mask, max_depth_m=self.options["max_depth_m"]
            )
            if len(pts) == 0 or obj_id not in self.centres:
                continue  # no estimate: counted as a miss by the evaluator
            c = pts.mean(axis=0)
            c = c + self.options["depth_offset"] * self.diameters[obj_id] * c / np.linalg.norm(c)
            R = np.eye(3)
            out.append(
                Estimate(frame.scene_id, frame.im_id, obj_id, 0.1, R, c - self.centres[obj_id])
            )
        return out
