"""File chores shared by every writer: atomic writes, file digests, folder guards, modes.

:func:`atomic_write` / :func:`atomic_writer` replace a file only once its new content is
complete and on disk; :func:`sha256_file` digests a file in bounded memory;
:func:`require_dir` and :func:`make_dir` turn a missing or uncreatable output folder into a
:class:`~u6d_bench.errors.U6DError` that names it and the fix. A leaf module: it imports
nothing from the package but :mod:`u6d_bench.errors`, so every layer may use it.

``tempfile.mkstemp`` creates files 0600 whatever the umask, so an atomic write (temporary
file + ``os.replace``) would leave reports and bundles unreadable to colleagues under
the usual umask 022. :func:`default_file_mode` is what ``open(path, "w")`` would give.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

from u6d_bench.errors import U6DError


def current_umask() -> int:
    """The process umask, read without changing it where Linux allows (thread-safe)."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)  # elsewhere: the only portable way is to set and restore it
    os.umask(mask)
    return mask


def default_file_mode() -> int:
    """``0o666 & ~umask``: the mode of a newly created regular file."""
    return 0o666 & ~current_umask()


def fix_mode(fd: int) -> None:
    """Give the file behind ``fd`` (from ``mkstemp``) the umask's default mode."""
    if hasattr(os, "fchmod"):
        os.fchmod(fd, default_file_mode())


def fsync_path(path: str | Path) -> None:
    """Flush a file's (or a folder's: its entries') data to disk, by path."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextmanager
def atomic_writer(
    path: str | Path, *, perm: int | None = None, fsync: bool = True, fsync_dir: bool = False
) -> Iterator[BinaryIO]:
    """A binary file that replaces ``path`` only when the ``with`` block completes.

    The bytes go to a temporary ``.<name>.*.tmp`` in ``path``'s folder (same file system,
    so ``os.replace`` is atomic); it is fsynced, then renamed over ``path``. If the block
    (or the write, or the rename) raises, the temporary file is removed and ``path`` keeps
    its old content, or stays absent.

    Parameters
    ----------
    path : str or Path
        The file to create or replace; its folder must exist.
    perm : int, optional
        The new file's permission bits; default ``0o666 & ~umask``, what ``open(path, "w")``
        gives (``mkstemp`` alone would make it 0600).
    fsync : bool
        Flush the bytes to disk before the rename (a power cut leaves the old file or the
        new, never an empty one).
    fsync_dir : bool
        Also flush the folder after the rename, so that the new name itself survives a
        power cut.

    Yields
    ------
    BinaryIO
        The temporary file, open for writing bytes.

    Raises
    ------
    OSError
        From creating the temporary file (the folder is missing or not writable), from
        the writes, or from the rename.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        if perm is None:
            fix_mode(fd)  # mkstemp makes 0600: respect the umask like open() does
        else:
            os.chmod(tmp, perm)
        with os.fdopen(fd, "wb") as f:
            yield f
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    if fsync_dir:
        fsync_path(path.parent)


def atomic_write(
    path: str | Path,
    data: bytes | str,
    *,
    encoding: str = "utf-8",
    perm: int | None = None,
    fsync: bool = True,
    fsync_dir: bool = False,
) -> Path:
    """Replace ``path`` with ``data`` atomically (:func:`atomic_writer` in one call).

    Parameters
    ----------
    path : str or Path
        The file to create or replace; its folder must exist.
    data : bytes or str
        The content; text is encoded with ``encoding``, newlines untranslated.
    encoding : str
        For text ``data``.
    perm, fsync, fsync_dir
        As for :func:`atomic_writer`.

    Returns
    -------
    Path
        ``path``.
    """
    blob = data.encode(encoding) if isinstance(data, str) else data
    with atomic_writer(path, perm=perm, fsync=fsync, fsync_dir=fsync_dir) as f:
        f.write(blob)
    return Path(path)


def sha256_file(path: str | Path, *, chunk_bytes: int = 1 << 20) -> str:
    """The SHA-256 hex digest of a file's bytes, read ``chunk_bytes`` (default 1 MiB) at a time."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(chunk_bytes), b""):
            h.update(chunk)
    return h.hexdigest()


def require_dir(folder: str | Path, *, hint: str) -> Path:
    """``folder`` if it is an existing folder, else a :class:`U6DError` naming it and ``hint``.

    The guard before writing a file into ``folder``: "output folder does not exist".
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise U6DError("output folder does not exist", path=folder, hint=hint)
    return folder


def make_dir(folder: str | Path, *, hint: str, what: str = "output folder") -> Path:
    """Create ``folder`` (and its parents) if missing; a :class:`U6DError` if that fails.

    Parameters
    ----------
    folder : str or Path
        The folder to create; an existing one is fine.
    hint : str
        The fix, for the error ("choose another -o.").
    what : str
        What the folder is, for the error: "cannot create the <what> (<reason>)".

    Returns
    -------
    Path
        ``folder``.
    """
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise U6DError(f"cannot create the {what} ({e.strerror})", path=folder,
                       hint=hint) from None
    return folder
