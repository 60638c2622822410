"""Tiny example data for docstrings and notebooks (as ``skimage.data``): built in memory.

``toy_bundle()`` is a split of one 10 cm cube (two corner points as its evaluation
points) seen in two images of scene 0, 0.5 m and 0.6 m in front of the camera;
``toy_estimates()`` has one estimate, for image 0, 1 cm off. Scored with ADD: one
instance 10 mm off, one missing.
"""

from __future__ import annotations

import numpy as np

from u6d_bench.records import Bundle, GTTable, ImageTable, ObjectModel, ResultTable


def toy_bundle():
    """A two-image, one-object split (:class:`~u6d_bench.records.Bundle`)."""
    corners = np.array([[0.05, 0.05, 0.05], [-0.05, -0.05, -0.05]])  # metres
    cube = ObjectModel(obj_id=1, name="cube", points=corners, diameter_m=0.1732,
                       box_diagonal_m=0.1732)
    ids, one = np.array([0, 1]), np.ones(2, dtype=int)
    gt = GTTable(scene_id=0 * one, im_id=ids, obj_id=one, R=np.stack([np.eye(3)] * 2),
                 t_m=np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 0.6]]), visib_fract=np.ones(2))
    images = ImageTable(scene_id=0 * one, im_id=ids, K=np.stack([np.eye(3)] * 2),
                        width=640 * one, height=480 * one)
    return Bundle(manifest={"split": "toy"}, objects={1: cube}, gt=gt, images=images)


def toy_estimates() -> ResultTable:
    """One estimate of :func:`toy_bundle`'s cube, in image 0, 1 cm off along x."""
    return ResultTable(
        scene_id=np.array([0]), im_id=np.array([0]), obj_id=np.array([1]),
        score=np.array([1.0]), R=np.eye(3)[None], t_m=np.array([[0.01, 0.0, 0.5]]),
        time_s=np.array([0.1]), line=np.array([2]))
