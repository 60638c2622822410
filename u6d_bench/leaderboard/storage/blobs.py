"""Content-addressed file store: a file's name is its SHA-256, never anything a user sent."""

from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path

from u6d_bench.errors import U6DError
from u6d_bench.files import atomic_write, fsync_path

_SHA = re.compile(r"^[0-9a-f]{64}$")


fsync_dir = fsync_path  # the old name


class BlobStore:
    """Files under ``root/sha256/<first 2 hex>/<sha256><suffix>``, written atomically.

    ``put`` fsyncs the file and its directory before returning, so that a file the server
    acknowledged survives a power cut.
    """

    def __init__(self, root: Path, suffix: str = ".csv") -> None:
        self.root = Path(root)
        self.suffix = suffix

    def path(self, sha256: str) -> Path:
        if not _SHA.match(sha256):  # the only way a name reaches the file system
            raise U6DError(f"not a sha256 digest: {sha256[:80]!r}")
        return self.root / "sha256" / sha256[:2] / f"{sha256}{self.suffix}"

    def exists(self, sha256: str) -> bool:
        return self.path(sha256).is_file()

    def put_file(self, src: Path, sha256: str) -> Path:
        """Move ``src`` (already fsynced, same file system) to its content address."""
        dst = self.path(sha256)
        dst.parent.mkdir(parents=True, exist_ok=True)
        if dst.is_file() and dst.stat().st_size == src.stat().st_size:
            src.unlink()
            return dst
        os.replace(src, dst)
        fsync_dir(dst.parent)
        return dst

    def put_bytes(self, data: bytes) -> tuple[str, Path]:
        """Store ``data`` (0600, fsynced with its folder) under its SHA-256; that and its path."""
        sha = hashlib.sha256(data).hexdigest()
        dst = self.path(sha)
        if dst.is_file() and dst.stat().st_size == len(data):
            return sha, dst
        dst.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(dst, data, perm=0o600, fsync_dir=True)
        return sha, dst

    def delete(self, sha256: str) -> None:
        try:
            self.path(sha256).unlink()
        except FileNotFoundError:
            pass
