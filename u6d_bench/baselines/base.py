"""The estimator interface every pose method (built-in or a user's plugin) implements.

An estimator is told the objects once (:meth:`Estimator.setup`), then given one frame
at a time (:meth:`Estimator.estimate`) with the ids of the objects to find in it, and
returns pose estimates (model -> camera, metres). ``u6d-predict`` drives it, times each
image, and writes the benchmark's result CSV; an estimator never touches files itself.

Registering a plugin takes two lines in its package's ``pyproject.toml``::

    [project.entry-points."u6d_bench.estimators"]
    my-method = "my_package.module:MyEstimator"

See ``docs/baselines.md`` and ``docs/examples/u6d-example-estimator/``.
"""

from __future__ import annotations

import hashlib
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.records import Estimate, Frame, ObjectModel


class Estimator(ABC):
    """Base class of pose estimators.

    Class attributes
    ----------------
    name : str
        The method's name as ``u6d-predict --method`` spells it (the entry point's name).
    extras : tuple of str
        The ``u6d-bench`` extras (``pip install 'u6d-bench[extra]'``) the method needs.
    requires : tuple of str
        Importable module names the method needs; ``u6d-predict --list`` checks them.

    Parameters
    ----------
    seed : int
        Seed of every random choice. The same seed, objects and frame give the same
        estimates whatever the process, worker or order the frames are run in: derive
        per-frame randomness with :meth:`frame_rng`.
    **options
        Method-specific options (floats, ints, strings, bools). They are recorded in the
        result file's sidecar, so a rerun with other options is refused.
    """

    name: ClassVar[str] = ""
    extras: ClassVar[tuple[str, ...]] = ()
    requires: ClassVar[tuple[str, ...]] = ()
    #: option name -> default value; options not listed here are refused
    defaults: ClassVar[dict[str, Any]] = {}

    def __init__(self, seed: int = 0, **options: Any) -> None:
        self.seed = int(seed)
        unknown = sorted(set(options) - set(self.defaults))
        if unknown:
            known = ", ".join(sorted(self.defaults)) or "none"
            raise U6DError(
                f"method '{self.name}' has no option {', '.join(unknown)}",
                hint=f"its options are: {known}",
            )
        merged = dict(self.defaults)
        for key, value in options.items():
            merged[key] = _coerce(key, value, self.defaults[key], self.name)
        self.options: dict[str, Any] = merged

    @abstractmethod
    def setup(self, objects: Mapping[int, ObjectModel]) -> None:
        """Receive the objects of the benchmark, once, before any frame.

        Parameters
        ----------
        objects : mapping obj_id -> ObjectModel
            Each with evaluation ``points`` (model frame, metres), ``spec``
            (SymmetrySpec), ``diameter_m``, ``box_diagonal_m`` and, where the dataset
            has one, ``mesh_path`` (``ObjectModel.load_mesh()`` gives it in metres).
        """

    @abstractmethod
    def estimate(
        self,
        frame: Frame,
        rgb: np.ndarray | None,
        depth_m: np.ndarray,
        obj_ids: Sequence[int],
        masks: Mapping[int, np.ndarray] | None = None,
    ) -> list[Estimate]:
        """Estimate the poses of ``obj_ids`` in one frame.

        Parameters
        ----------
        frame : Frame
            ids, intrinsics ``K`` (3, 3) in pixels, width, height.
        rgb : (H, W, 3) uint8 or None
        depth_m : (H, W) float32
            Depth in metres, 0 where missing.
        obj_ids : sequence of int
            The objects present in the image (the benchmark's targets).
        masks : mapping obj_id -> (H, W) bool, optional
            Instance masks where the dataset has them and the user asked for them.

        Returns
        -------
        list of Estimate
            At most a few per object; ``score`` higher = more confident. ``time_s`` is
            filled in by the runner.
        """

    def segments(self) -> list:
        """The 2D stage of the last :meth:`estimate` call: one
        :class:`~u6d_bench.baselines.segments.Segment` (object, score, (H, W) mask) per
        estimate, for ``u6d-predict --masks-out``. Default: none (the method has no 2D
        stage, or does not say it)."""
        return list(getattr(self, "_segments", []))

    def frame_rng(self, frame: Frame) -> np.random.Generator:
        """A generator seeded by ``seed`` and the frame's ids (order-independent)."""
        return np.random.default_rng(frame_seed(self.seed, frame.scene_id, frame.im_id))

    def describe(self) -> dict[str, Any]:
        """Name, seed and options: what makes two runs' outputs the same."""
        return {
            "method": self.name,
            "seed": self.seed,
            "options": dict(sorted(self.options.items())),
        }


def frame_seed(seed: int, scene_id: int, im_id: int) -> int:
    """A 63-bit seed from a run seed and a frame's ids (stable across processes)."""
    digest = hashlib.sha256(f"{int(seed)}/{int(scene_id)}/{int(im_id)}".encode()).digest()
    return int.from_bytes(digest[:8], "little") >> 1


def _coerce(key: str, value: Any, default: Any, method: str) -> Any:
    """Give an option the type of its default (CLI values arrive as strings)."""
    kind = type(default)
    try:
        if kind is bool:
            if isinstance(value, str):
                low = value.strip().lower()
                if low not in ("true", "false", "1", "0", "yes", "no"):
                    raise ValueError(value)
                return low in ("true", "1", "yes")
            return bool(value)
        if kind in (int, float, str):
            out = kind(value)
            if kind is int and isinstance(value, float) and out != value:
                raise ValueError(value)
            return out
    except (TypeError, ValueError):
        raise U6DError(
            f"option {key}={value!r} of method '{method}' is not of type {kind.__name__}",
            hint=f"give a {kind.__name__}, e.g. {key}={default!r}",
        ) from None
    return value
