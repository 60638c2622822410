"""The resamples of a split's images for the bootstrap (``--ci-unit``): images, whole
scenes, or circular blocks of consecutive frames within each scene (fixed or chosen from
the data), as count matrices (resamples x images) drawn in blocks with a fixed seed; and
the unit ``sn``, whose intervals are self-normalized over the frames
(:mod:`~u6d_bench.evaluation.self_normalized`).

:mod:`~u6d_bench.evaluation.bootstrap` turns them into intervals and paired tests.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.keys import key_codes

DEFAULT_RESAMPLES = 1000
DEFAULT_SEED = 0


#: Resamples drawn (and evaluated) at a time: bounds memory to BLOCK x images numbers.
BLOCK = 250


@dataclass(frozen=True, eq=False)
class Resampling:
    """Resamples of the split's images shared by every file scored against it.

    The count matrix (how often each image is drawn in each resample) is generated in
    blocks of :data:`BLOCK` resamples from one seeded stream, so memory stays at BLOCK x
    images numbers and the same seed always gives the same resamples. What is drawn
    depends on ``unit`` (:func:`parse_ci_unit`):

    * ``image``: I images with replacement;
    * ``scene``: as many scenes as the split has, with replacement, each with all its
      images (a cluster bootstrap);
    * ``block:N``: within each scene, a circular block bootstrap over its frames (in
      ``im_id`` order): ``ceil(n / N)`` blocks of N consecutive frames with uniformly
      drawn starts, wrapping around the scene's end, cut to the scene's n frames;
    * ``block:auto``: the same with each scene's own length, chosen from the data
      (:func:`resolve_block_lengths`: Politis & White 2004, Patton et al. 2009);
    * ``sn``: self-normalized intervals over the frames in order
      (:mod:`~u6d_bench.evaluation.self_normalized`) for every ratio score; the
      resamples drawn are ``block:auto``'s, for the scores that are not ratios (BOP24's
      mAPs) and the paired tests' share of identical resamples.

    Attributes
    ----------
    image : (G,) int
        Each GT instance's image index 0..I-1.
    n_images : int
    n_resamples : int
    seed : int
    unit : str
        ``image``, ``scene``, ``block:N``, ``block:auto`` or ``sn``.
    scene : (I,) int or None
        Each image's scene index 0..S-1 (images ordered by (scene, im_id)).
    reason : str
        Why this unit (the default's reason, or "asked for").
    lengths : tuple of int or None
        ``block:auto`` and ``sn``: each scene's block length (frames), once resolved.
    """

    image: np.ndarray
    n_images: int
    n_resamples: int
    seed: int
    unit: str = "image"
    scene: np.ndarray | None = None
    reason: str = ""
    lengths: tuple[int, ...] | None = None

    @property
    def block_length(self) -> int | None:
        """N of ``block:N``, else None (``block:auto``: see :attr:`lengths`)."""
        tail = self.unit.split(":")[1] if self.unit.startswith("block:") else ""
        return int(tail) if tail.isdigit() else None

    @property
    def pending(self) -> bool:
        """``block:auto`` (or ``sn``) whose lengths are not chosen yet
        (:func:`resolve_block_lengths`)."""
        return self.unit in ("block:auto", "sn") and self.lengths is None

    @property
    def n_scenes(self) -> int:
        return 1 if self.scene is None or len(self.scene) == 0 else int(self.scene.max()) + 1

    def _scene_images(self) -> list[np.ndarray]:
        """Per scene its image indices in frame order (image codes are sorted by
        (scene, im_id), so a scene's images are consecutive)."""
        scene = np.zeros(self.n_images, np.int64) if self.scene is None else self.scene
        bounds = np.flatnonzero(np.diff(scene)) + 1
        return np.split(np.arange(self.n_images), bounds)

    def blocks(self):
        """Yield the count matrix by blocks of rows: (b, I) float."""
        if self.pending:
            raise U6DError(f"--ci-unit {self.unit}: the block lengths are not chosen yet",
                           hint="call resolve_block_lengths(resampling, evaluation) first.")
        rng = np.random.default_rng(self.seed)
        n = self.n_images
        scenes = self._scene_images() if self.unit != "image" else []
        lengths = (list(self.lengths) if self.lengths is not None
                   else [self.block_length or 1] * len(scenes))
        for start in range(0, self.n_resamples, BLOCK):
            b = min(BLOCK, self.n_resamples - start)
            if self.unit == "image":
                yield _multinomial_counts(rng, b, n).astype(np.float32)
            elif self.unit == "scene":
                per_scene = _multinomial_counts(rng, b, len(scenes))
                yield per_scene[:, self.scene].astype(np.float32)
            else:
                yield _block_counts(rng, b, n, scenes, lengths)

    @property
    def counts(self) -> np.ndarray:
        """The whole (B, I) count matrix (for small splits and tests)."""
        return np.concatenate(list(self.blocks()), axis=0)


def _multinomial_counts(rng, b: int, n: int) -> np.ndarray:
    """(b, n) int: how often each of n units is drawn in b draws of n with replacement."""
    draws = rng.integers(0, n, size=(b, n), dtype=np.int64)
    draws += (np.arange(b, dtype=np.int64) * n)[:, None]
    return np.bincount(draws.ravel(), minlength=b * n).reshape(b, n)


def _block_counts(rng, b: int, n: int, scenes: list[np.ndarray],
                  lengths: list[int]) -> np.ndarray:
    """(b, n) float32 counts of a circular block bootstrap within each scene (each scene's
    block length from ``lengths``)."""
    out = np.zeros((b, n), np.float32)
    rows = np.arange(b, dtype=np.int64)[:, None]
    for frames, length in zip(scenes, lengths):
        m = len(frames)
        L = min(length, m)
        k = -(-m // L)
        starts = rng.integers(0, m, size=(b, k), dtype=np.int64)
        idx = ((starts[:, :, None] + np.arange(L)) % m).reshape(b, k * L)[:, :m]
        flat = (rows * n + frames[idx]).ravel()
        out += np.bincount(flat, minlength=b * n).reshape(b, n).astype(np.float32)
    return out


def image_codes(scene_id: np.ndarray, im_id: np.ndarray) -> tuple[np.ndarray, int]:
    """Per GT instance its image index 0..I-1 (images with GT only, in (scene, im_id)
    order), and I."""
    keys = np.stack([np.asarray(scene_id, np.int64), np.asarray(im_id, np.int64)], 1)
    if len(keys) == 0:
        return np.zeros(0, np.int64), 0
    (code,) = key_codes(keys)
    return code, int(code.max()) + 1


def _scene_of_image(scene_id, image: np.ndarray, n: int) -> np.ndarray:
    """(I,) each image's scene index 0..S-1 (non-decreasing: codes are (scene, im_id)
    ordered)."""
    scene = np.zeros(n, np.int64)
    if n:
        scene[image] = np.unique(np.asarray(scene_id, np.int64),
                                 return_inverse=True)[1].reshape(-1)
    return scene


#: From how many scenes on the default resamples whole scenes (below, with scenes of several
#: frames: self-normalized intervals over the frames, ``sn``).
SCENES_FOR_SCENE_UNIT = 30


def parse_ci_unit(text: str) -> str:
    """``image``, ``scene``, ``block:N`` (N >= 1 frames), ``block:auto`` (also written
    ``block``) or ``sn`` (also ``self-normalized``), normalised; U6DError if not."""
    t = str(text).strip().lower()
    if t in ("image", "scene", "block:auto", "sn"):
        return t
    if t in ("self-normalized", "self-normalised", "self_normalized"):
        return "sn"
    if t == "block":
        return "block:auto"
    if t.startswith("block:"):
        n = t.split(":", 1)[1]
        if n.isdigit() and int(n) >= 1:
            return f"block:{int(n)}"
    raise U6DError(f"--ci-unit {text!r} is not a resampling unit",
                   hint="use image, scene, block:N (N consecutive frames, e.g. block:20), "
                        "block:auto (the length chosen from the data) or sn "
                        "(self-normalized over the frames in order).")


def default_ci_unit(scene_of_image: np.ndarray, kind: str = "") -> tuple[str, str]:
    """The resampling unit for a split's structure and dataset kind, and why.

    Parameters
    ----------
    scene_of_image : (I,) int
        Each image's scene index (images in (scene, im_id) order).
    kind : str
        The bundle's dataset kind (``graspnet``, ``ycbv``, ``bop``, ``synthetic``), "" if
        unknown.

    Returns
    -------
    (unit, reason)
    """
    per_scene = np.bincount(scene_of_image) if len(scene_of_image) else np.zeros(1, int)
    n_scenes = len(per_scene)
    if per_scene.max() <= 1:
        return "image", "every image is its own scene, so images are independent"
    if kind == "graspnet" or n_scenes >= SCENES_FOR_SCENE_UNIT:
        why = ("GraspNet scenes are 256 views of one static layout" if kind == "graspnet"
               else f"{n_scenes} scenes of several frames each")
        return "scene", f"{why}: frames of a scene are not independent, scenes are"
    frames = (f"1 scene of {int(per_scene[0])} frames" if n_scenes == 1 else
              f"{n_scenes} scenes of {int(np.median(per_scene))} frames (median)")
    return "sn", (f"{frames}: video-like sequences whose neighbouring frames are "
                  "correlated, too few scenes to resample whole ones; self-normalized "
                  "intervals keep their coverage where the few blocks of a block bootstrap "
                  "do not (docs/evaluation.md, section 8)")


def resample_images(scene_id, im_id, n_resamples: int = DEFAULT_RESAMPLES,
                    seed: int = DEFAULT_SEED, unit: str = "image",
                    reason: str = "asked for") -> Resampling:
    """Bootstrap resamples of the images that hold GT instances.

    Parameters
    ----------
    scene_id, im_id : (G,) int
        The GT instances' image ids (the bundle's GT table, in its order).
    n_resamples : int
        Number of resamples B (>= 10).
    seed : int
        numpy ``default_rng`` seed: the same seed, split, unit and B give the same resamples.
    unit : str
        ``image``, ``scene``, ``block:N``, ``block:auto`` or ``sn`` (:class:`Resampling`;
        the last two need :func:`resolve_block_lengths` or :func:`with_block_lengths`
        before drawing).
    reason : str
        Why this unit, stored with the intervals.
    """
    if n_resamples < 10:
        raise U6DError(f"{n_resamples} bootstrap resamples are too few",
                       hint="use at least 100 (default 1000).")
    unit = parse_ci_unit(unit)
    image, n = image_codes(scene_id, im_id)
    if n == 0:
        raise U6DError("the split has no GT instances: nothing to resample")
    res = Resampling(image=image, n_images=n, n_resamples=int(n_resamples), seed=int(seed),
                     unit=unit, scene=_scene_of_image(scene_id, image, n),
                     reason=reason)
    if unit == "scene" and res.n_scenes < 2:
        raise U6DError("--ci-unit scene needs at least 2 scenes; the split has 1",
                       hint="use block:N (consecutive frames) for one video sequence.")
    L = res.block_length
    if L is not None and max(len(f) for f in res._scene_images()) <= L:
        raise U6DError(f"--ci-unit {unit}: no scene has more than {L} frames, so the "
                       "blocks would resample nothing",
                       hint="use a shorter block, or --ci-unit scene.")
    return res


def resampling_for(bundle, n_resamples: int = DEFAULT_RESAMPLES, seed: int = DEFAULT_SEED,
                   unit: str | None = None) -> Resampling:
    """The resamples of ``bundle``'s GT images in ``unit``, or in the split's default unit
    (:func:`default_ci_unit`, its reason kept) when ``unit`` is None or ``auto``."""
    gt = bundle.gt
    if unit is None or str(unit).strip().lower() == "auto":
        image, n = image_codes(gt.scene_id, gt.im_id)
        scene = _scene_of_image(gt.scene_id, image, n)
        kind = str((getattr(bundle, "manifest", None) or {}).get("source", ""))
        unit, reason = default_ci_unit(scene, kind)
        reason = f"default: {reason}"
    else:
        reason = "asked for (--ci-unit)"
    return resample_images(gt.scene_id, gt.im_id, n_resamples, seed, unit=unit, reason=reason)


def with_block_lengths(resampling: Resampling, lengths, why: str) -> Resampling:
    """``resampling`` (``block:auto`` or ``sn``) with each scene's block length fixed, ``why`` added
    to its reason."""
    lengths = tuple(int(v) for v in lengths)
    if len(lengths) != len(resampling._scene_images()) or min(lengths, default=1) < 1:
        raise U6DError(f"{len(lengths)} block lengths for {resampling.n_scenes} scenes",
                       hint="give one length (>= 1 frame) per scene.")
    return replace(resampling, lengths=lengths,
                   reason=f"{resampling.reason}; {why}" if resampling.reason else why)


def auto_lengths_why(lengths) -> str:
    """The chosen lengths and the rule, in words (the reason printed with the interval)."""
    v = np.asarray(lengths)
    chosen = (f"{int(v[0])} frames" if len(v) == 1 else
              f"{int(v.min())}-{int(v.max())} frames per scene (median "
              f"{float(np.median(v)):g})")
    return (f"block length {chosen}, chosen from the data: Politis & White (2004) with "
            "Patton, Politis & White (2009)'s circular-bootstrap correction, per scene on "
            "the per-frame series of each pooled score, the correlogram pooled over scenes "
            "(the largest length kept)")
