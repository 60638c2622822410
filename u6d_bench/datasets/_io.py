"""Checked readers for the small files loaders parse (JSON, .mat, .npy, text).

Every failure becomes a :class:`~u6d_bench.errors.U6DError` naming the file (and the line
where the format has lines) and what to do about it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from u6d_bench.errors import U6DError
from u6d_bench.geometry.transforms import ROTATION_MAX_DEVIATION

_REDOWNLOAD = "re-download or re-extract that part of the dataset."


def require_dir(path: Path, what: str, hint: str | None = None) -> Path:
    """``path`` if it is a folder, else a U6DError saying what was expected there."""
    if not path.is_dir():
        raise U6DError(
            f"{what} not found" if not path.exists() else f"{what} is not a folder",
            path=path,
            hint=hint or "check the dataset root and its layout (docs/datasets.md).",
        )
    return path


def read_json(path: Path, what: str = "JSON file"):
    """Parse a JSON file; missing or malformed -> U6DError with the line number."""
    if not path.is_file():
        raise U6DError(f"{what} not found", path=path, hint=_REDOWNLOAD)
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except json.JSONDecodeError as e:
        raise U6DError(
            f"{what} is not valid JSON: {e.msg} (column {e.colno})",
            path=path,
            line=e.lineno,
            hint=f"the file is corrupt or truncated: {_REDOWNLOAD}",
        ) from None
    except (OSError, UnicodeDecodeError) as e:
        raise U6DError(f"cannot read {what}: {e}", path=path, hint=_REDOWNLOAD) from None


def read_mat(path: Path, names: tuple[str, ...], required: tuple[str, ...] = ()) -> dict:
    """Read the named variables of a MATLAB .mat file with scipy (others are skipped)."""
    import scipy.io

    if not path.is_file():
        raise U6DError("metadata file not found", path=path, hint=_REDOWNLOAD)
    try:
        data = scipy.io.loadmat(str(path), variable_names=list(names))
    except Exception as e:  # scipy raises ValueError, TypeError, OSError... on broken files
        raise U6DError(
            f"cannot read .mat file ({type(e).__name__}: {e})",
            path=path,
            hint=f"the file is corrupt or truncated: {_REDOWNLOAD}",
        ) from None
    missing = [n for n in required if n not in data]
    if missing:
        raise U6DError(
            f".mat file lacks the variable(s) {missing}",
            path=path,
            hint=f"this is not a dataset metadata file of the expected layout; {_REDOWNLOAD}",
        )
    return data


def read_pose_meta(
    path: Path, *, factor_depth: float, dataset: str, depth_unit: str, redo: str
) -> tuple[np.ndarray, np.ndarray]:
    """Poses and class indexes of a PoseCNN-style ``meta.mat`` (GraspNet, YCB-Video);
    :func:`read_pose_meta_k` also returns its ``intrinsic_matrix``."""
    poses, cls, _ = read_pose_meta_k(
        path, factor_depth=factor_depth, dataset=dataset, depth_unit=depth_unit, redo=redo
    )
    return poses, cls


def read_pose_meta_k(
    path: Path, *, factor_depth: float, dataset: str, depth_unit: str, redo: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Poses, class indexes and intrinsics of a PoseCNN-style ``meta.mat``.

    Parameters
    ----------
    path : Path
        The ``.mat`` file.
    factor_depth : float
        The dataset's depth factor; a file with another one is refused.
    dataset, depth_unit, redo : str
        For messages: the dataset's name, its depth unit, what to re-extract.

    Returns
    -------
    poses : (3, 4, N) float64
        Object -> camera, metres, as stored.
    cls : (N,) array
        The stored 1-based class indexes, in the same order.
    K : (3, 3) float64 or None
        ``intrinsic_matrix`` (pixels), None where the file has none or not 3x3.
    """
    d = read_mat(path, ("poses", "cls_indexes", "factor_depth", "intrinsic_matrix"),
                 ("poses", "cls_indexes"))
    poses = np.asarray(d["poses"], dtype=np.float64)
    cls = np.asarray(d["cls_indexes"]).reshape(-1)
    if poses.ndim == 2 and poses.shape == (3, 4):
        poses = poses[:, :, None]
    if poses.ndim != 3 or poses.shape[:2] != (3, 4) or poses.shape[2] != len(cls):
        raise U6DError(
            f"'poses' has shape {poses.shape}; expected (3, 4, {len(cls)}) to match "
            "'cls_indexes'",
            path=path,
            hint=f"the file is corrupt; re-extract the {redo}.",
        )
    if "factor_depth" in d:
        f = float(np.asarray(d["factor_depth"]).reshape(-1)[0])
        if abs(f - factor_depth) > 1e-6:
            raise U6DError(
                f"factor_depth is {f:g}; {dataset}'s is {factor_depth:g} ({depth_unit})",
                path=path,
                hint=f"this does not look like a {dataset} meta file.",
            )
    K = None
    if "intrinsic_matrix" in d:
        k = np.asarray(d["intrinsic_matrix"], dtype=np.float64)
        K = k if k.shape == (3, 3) and np.isfinite(k).all() else None
    return poses, cls, K


def read_npy(path: Path, shape: tuple[int, ...] | None = None, what: str = "array") -> np.ndarray:
    """Load a .npy file (no pickles), optionally checking its shape."""
    try:
        a = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise U6DError(f"{what} not found", path=path, hint=_REDOWNLOAD) from None
    except (ValueError, OSError, EOFError) as e:
        raise U6DError(f"cannot read {what} ({e})", path=path, hint=_REDOWNLOAD) from None
    if shape is not None and a.shape != shape:
        raise U6DError(f"{what} has shape {a.shape}, expected {shape}", path=path)
    if not np.isfinite(a).all():
        raise U6DError(f"{what} contains NaN or inf", path=path, hint=_REDOWNLOAD)
    return np.asarray(a, dtype=np.float64)


def read_lines(path: Path, what: str = "list file") -> list[tuple[int, str]]:
    """Non-empty lines of a text file as (1-based line number, stripped text)."""
    if not path.is_file():
        raise U6DError(f"{what} not found", path=path, hint=_REDOWNLOAD)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise U6DError(f"cannot read {what}: {e}", path=path) from None
    return [(i + 1, s.strip()) for i, s in enumerate(text.splitlines()) if s.strip()]


def png_size(path: Path) -> tuple[int, int] | None:
    """(width, height) from a PNG's header (24 bytes; no image decoding), None if unknown."""
    try:
        with open(path, "rb") as f:
            head = f.read(24)
    except OSError:
        return None
    if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        return None
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


#: GT rotations off by more than this (max |R^T R - I|) are rejected, not repaired; LM-O's
#: own annotations reach 0.0094. The rule (shared with the result validator) is
#: :func:`u6d_bench.geometry.transforms.read_rotation_rule`.
ROTATION_REPAIR_TOL = ROTATION_MAX_DEVIATION
#: below this a rotation is kept exactly as the file gives it (float32 storage is ~1e-7)
ROTATION_EXACT_TOL = 1e-6


def as_rotations(
    R, *, path: Path, obj_ids, what: str = "rotation"
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3, 3) float64 rotations and their orthonormality errors max |R^T R - I|, (N,).

    Errors up to :data:`ROTATION_REPAIR_TOL` are repaired (nearest rotation, SVD); beyond
    that, or with det <= 0 or non-finite entries (the shared rule,
    :func:`~u6d_bench.geometry.transforms.read_rotation_rule`): U6DError naming the file
    and object.
    """
    from u6d_bench.geometry.transforms import orthonormalize, read_rotation_rule

    R = np.asarray(R, dtype=np.float64)
    if R.ndim != 3 or R.shape[1:] != (3, 3):
        raise U6DError(f"{what} must be 3x3 matrices, got shape {R.shape}", path=path)
    finite = np.isfinite(R).all(axis=(1, 2))
    err = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    bad = ~finite | read_rotation_rule(err, det)[0]
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise U6DError(
            f"{what} is not a rotation matrix (orthonormality error {err[k]:.2g}, det {det[k]:.3f})"
            if finite[k]
            else f"{what} contains NaN or inf",
            path=path,
            obj=int(obj_ids[k]),
            hint="the pose is corrupt; re-download the file.",
        )
    fix = err > ROTATION_EXACT_TOL
    if fix.any():
        R = R.copy()
        R[fix] = orthonormalize(R[fix])
    return R, err
