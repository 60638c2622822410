"""The local registry of bundles behind ``--split NAME``: ``<data dir>/bundles/<split>.u6d``.

The data directory is ``$U6D_DATA``, default ``~/.u6d``. A bundle is registered by
copying it there (after verifying it) under its split name; ``u6d-eval --split NAME``
and ``u6d-predict --split NAME`` find it by that name.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from u6d_bench.datasets.bundle import SUFFIX, _check_name, verify_bundle
from u6d_bench.errors import U6DError
from u6d_bench.files import atomic_writer, make_dir


def default_data_dir() -> Path:
    """``$U6D_DATA`` if set, else ``~/.u6d``."""
    env = os.environ.get("U6D_DATA")
    return Path(env).expanduser() if env else Path("~/.u6d").expanduser()


def _bundles_dir(data_dir: str | Path | None) -> Path:
    return (Path(data_dir).expanduser() if data_dir is not None else default_data_dir()) / "bundles"


def list_bundles(data_dir: str | Path | None = None) -> dict[str, Path]:
    """Registered bundles: split name -> path (empty if none)."""
    d = _bundles_dir(data_dir)
    if not d.is_dir():
        return {}
    return {p.stem: p for p in sorted(d.glob(f"*{SUFFIX}")) if p.is_file()}


def register_bundle(
    path: str | Path, data_dir: str | Path | None = None, *, name: str | None = None
) -> Path:
    """Verify a bundle and copy it to ``<data dir>/bundles/<split>.u6d`` (atomically).

    Parameters
    ----------
    path : str or Path
        The bundle to register.
    data_dir : str or Path, optional
        Default :func:`default_data_dir`.
    name : str, optional
        Register under this name instead of the manifest's ``split``.

    Returns
    -------
    Path
        The registered copy.
    """
    path = Path(path)
    man = verify_bundle(path)
    name = _check_name(name if name is not None else str(man.get("split", "")))
    dest_dir = _bundles_dir(data_dir)
    make_dir(dest_dir, what="data directory", hint="set U6D_DATA to a writable folder.")
    dest = dest_dir / f"{name}{SUFFIX}"
    if dest.exists() and dest.resolve() == path.resolve():
        return dest
    with atomic_writer(dest, perm=0o644) as f, open(path, "rb") as src:
        shutil.copyfileobj(src, f)
    return dest


def find_bundle(split: str, data_dir: str | Path | None = None) -> Path:
    """The registered bundle for ``split``.

    Raises
    ------
    U6DError
        Listing the registered splits and how to add one.
    """
    known = list_bundles(data_dir)
    if split in known:
        return known[split]
    where = _bundles_dir(data_dir)
    listed = ", ".join(sorted(known)) if known else "none"
    raise U6DError(
        f"no bundle registered for split {split!r} in {where} (registered: {listed})",
        hint="build one with `u6d-bench build ... -o X.u6d` and `u6d-bench register X.u6d`, "
        "set U6D_DATA to the data directory that holds it, or pass --bundle PATH.",
    )


#: At most this many registered bundles are opened to find a file's split.
MAX_SUGGEST_BUNDLES = 20


def splits_holding(image_keys, exclude=None, data_dir: str | Path | None = None) -> list[str]:
    """Registered splits that hold some of these images, most rows first.

    Parameters
    ----------
    image_keys : (n, 2) int
        (scene_id, im_id) of a result file's rows.
    exclude : Bundle, optional
        Leave out this split (the one the file was checked against).
    data_dir : str or Path, optional
        Default :func:`default_data_dir`.

    Returns
    -------
    list[str]
        Split names; a bundle that cannot be read is skipped.
    """
    import numpy as np

    from u6d_bench.datasets.bundle import load_bundle
    from u6d_bench.keys import key_codes

    keys = np.asarray(image_keys, dtype=np.int64).reshape(-1, 2)
    if not len(keys):
        return []
    skip = getattr(exclude, "split", None)
    found = []
    for name, path in list(list_bundles(data_dir).items())[:MAX_SUGGEST_BUNDLES]:
        if name == skip:
            continue
        try:
            b = load_bundle(path)
        except (U6DError, OSError, ValueError):
            continue
        img = np.stack([b.images.scene_id, b.images.im_id], 1).astype(np.int64)
        a, c = key_codes(keys, img)
        hits = int(np.isin(a, c).sum())
        if hits:
            found.append((-hits, name))
    return [n for _, n in sorted(found)]
