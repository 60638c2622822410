"""Named cameras and presets of the synthetic benchmark."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from u6d_bench.datasets.synth.render import Camera
from u6d_bench.errors import U6DError

#: GraspNet-1Billion's colour intrinsics at 1280x720 (fx, fy, cx, cy).
CAMERA_INTRINSICS: dict[str, tuple[float, float, float, float]] = {
    "realsense": (927.17, 927.37, 651.32, 349.62),
    "kinect": (631.55, 631.21, 638.43, 366.50),
}
NATIVE_SIZE = (1280, 720)


@dataclass(frozen=True)
class Preset:
    """How much to generate.

    Parameters
    ----------
    name : str
    scenes, frames : int
        Scenes, and camera views per scene.
    objects : (int, int)
        Inclusive range of objects per scene (capped by the object set's size).
    size : (int, int)
        Image width and height: (1280, 720) is the native camera; (640, 480) is its
        centre 960x720 crop scaled by 2/3 (intrinsics scaled to match).
    layout : str
        "rules": stable poses, footprints apart (no two objects touch); "pile": a pile
        settled by MuJoCo (:mod:`~u6d_bench.datasets.synth.physics`), objects touching,
        leaning on and occluding each other, with "packed" (stable poses, footprints
        touching) as the fallback where MuJoCo is not installed.
    textured : bool
        Procedural textures (stripes, prints, labels, noise; a fifth stay uniform)
        instead of one uniform colour per object.
    """

    name: str
    scenes: int
    frames: int
    objects: tuple[int, int]
    size: tuple[int, int]
    layout: str = "rules"
    textured: bool = False

    def to_dict(self) -> dict:
        return asdict(self)


PRESETS: dict[str, Preset] = {
    "tiny": Preset("tiny", scenes=3, frames=4, objects=(4, 6), size=(640, 480)),
    "small": Preset("small", scenes=10, frames=10, objects=(4, 8), size=(640, 480)),
    "medium": Preset("medium", scenes=30, frames=20, objects=(5, 8), size=(1280, 720)),
    # GraspNet-like tabletop piles (8-12 objects requested; capped at the object set's size).
    "clutter": Preset("clutter", scenes=20, frames=10, objects=(8, 12), size=(1280, 720),
                      layout="pile", textured=True),
    "clutter-tiny": Preset("clutter-tiny", scenes=3, frames=4, objects=(8, 12),
                           size=(640, 480), layout="pile", textured=True),
}


def get_preset(name: str) -> Preset:
    if name not in PRESETS:
        raise U6DError(f"unknown preset {name!r}", hint=f"use one of {', '.join(PRESETS)}.")
    return PRESETS[name]


def camera_for(name: str, size: tuple[int, int]) -> Camera:
    """A named camera at ``size``: native 1280x720, or a centred crop to the target
    aspect ratio scaled to the target size (intrinsics transformed exactly)."""
    if name not in CAMERA_INTRINSICS:
        raise U6DError(
            f"unknown camera {name!r}", hint=f"use one of {', '.join(CAMERA_INTRINSICS)}."
        )
    fx, fy, cx, cy = CAMERA_INTRINSICS[name]
    W0, H0 = NATIVE_SIZE
    W, H = int(size[0]), int(size[1])
    if W < 16 or H < 16:
        raise U6DError(f"image size {W}x{H} is too small", hint="use at least 16x16 pixels.")
    # Largest centred crop with the target aspect ratio, then a uniform scale.
    if W / H <= W0 / H0:
        cw, ch = H0 * W / H, float(H0)
    else:
        cw, ch = float(W0), W0 * H / W
    s = W / cw
    # Pixel centres are at integer coordinates, so the image edge is at -0.5.
    K = np.array(
        [
            [fx * s, 0.0, (cx - (W0 - cw) / 2 + 0.5) * s - 0.5],
            [0.0, fy * s, (cy - (H0 - ch) / 2 + 0.5) * s - 0.5],
            [0.0, 0.0, 1.0],
        ]
    )
    return Camera(K=K, width=W, height=H)
