"""Content-addressed file store: a file's name is its SHA-256, never anything a user sent."""

from __future__ import annotations

import hashlib
import logging
import os
import re
import time
from pathlib import Path

from u6d_bench.errors import U6DError
from u6d_bench.files import atomic_write, fsync_path

_SHA = re.compile(r"^[0-9a-f]{64}$")
log = logging.getLogger("u6d_bench.leaderboard.integrity")


class BlobCorrupt(U6DError):
    """A stored file whose bytes no longer hash to its name (or that is gone after such a
    finding): it was moved to the quarantine folder and the operator was told (log)."""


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

    @property
    def quarantine_dir(self) -> Path:
        """Where damaged files go (``<root>/quarantine``), kept for the operator."""
        return self.root / "quarantine"

    def verify(self, sha256: str) -> Path:
        """The path of the stored file ``sha256`` after checking that its bytes still hash
        to its name.

        A mismatch (the file was changed in place: disk fault, a hand edit) moves the
        file to :attr:`quarantine_dir` (never deleted; the operator decides), logs an
        error for the operator and raises :class:`BlobCorrupt`; nothing is fetched again
        or repaired silently. Raises :class:`BlobCorrupt` too for a file quarantined
        earlier, and ``U6DError`` for a file that is simply missing.
        """
        dst = self.path(sha256)
        for _ in range(2):  # once more if good bytes replaced it while it was read
            try:
                with open(dst, "rb") as f:
                    before = os.fstat(f.fileno())
                    h = hashlib.sha256()
                    for chunk in iter(lambda f=f: f.read(1 << 20), b""):
                        h.update(chunk)
            except FileNotFoundError:
                if any(self.quarantine_dir.glob(f"{sha256}.*")):
                    raise BlobCorrupt(
                        f"the stored file {sha256[:16]}... was found damaged earlier and is "
                        "in quarantine", hint="delete the submission and upload the file "
                        "again; the operator was told (server log)") from None
                raise U6DError(f"the stored file {sha256[:16]}... is missing",
                               hint="delete the submission and upload the file again") from None
            found = h.hexdigest()
            if found == sha256:
                return dst
            moved = self._quarantine(dst, before, found)
            if moved is None:
                continue  # replaced (or removed) meanwhile: check what is there now
            log.error("INTEGRITY: stored file %s does not match its SHA-256 (the bytes hash "
                      "to %s, %d bytes): moved to %s; every submission of these bytes fails "
                      "until they are uploaded again", sha256, found, before.st_size, moved)
            raise BlobCorrupt(
                f"the stored copy of this file is damaged (its SHA-256 is {found[:16]}..., "
                f"not {sha256[:16]}...): it was quarantined and the operator was told",
                hint="delete this submission and upload the file again")
        raise BlobCorrupt(f"the stored file {sha256[:16]}... keeps changing while it is read",
                          hint="ask the operator to check the server's disk")

    def _quarantine(self, dst: Path, seen: os.stat_result, found: str) -> Path | None:
        """Move ``dst`` aside if it is still the file that was read (same inode)."""
        try:
            now = os.stat(dst)
        except FileNotFoundError:
            return None
        if (now.st_ino, now.st_dev) != (seen.st_ino, seen.st_dev):
            return None
        self.quarantine_dir.mkdir(mode=0o700, parents=True, exist_ok=True)
        moved = self.quarantine_dir / f"{dst.stem}.{time.time():.0f}.{found[:12]}{self.suffix}"
        try:
            os.replace(dst, moved)
        except FileNotFoundError:
            return None
        fsync_dir(dst.parent)
        return moved

    def put_file(self, src: Path, sha256: str) -> Path:
        """Move ``src`` (already fsynced, same file system, hashed to ``sha256`` while it
        was written) to its content address.

        A file already there is reused only after :meth:`verify`; a damaged one is
        quarantined (and logged) and the new, verified bytes take its place.
        """
        dst = self.path(sha256)
        dst.parent.mkdir(parents=True, exist_ok=True)
        if dst.is_file():
            try:
                self.verify(sha256)
            except BlobCorrupt:
                pass  # quarantined and logged; the upload's own bytes replace it
            else:
                src.unlink()
                return dst
        os.replace(src, dst)
        fsync_dir(dst.parent)
        return dst

    def put_bytes(self, data: bytes) -> tuple[str, Path]:
        """Store ``data`` (0600, fsynced with its folder) under its SHA-256; that and its path."""
        sha = hashlib.sha256(data).hexdigest()
        dst = self.path(sha)
        if dst.is_file():
            try:
                return sha, self.verify(sha)
            except BlobCorrupt:
                pass  # quarantined and logged; written again below from the given bytes
        dst.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(dst, data, perm=0o600, fsync_dir=True)
        return sha, dst

    def delete(self, sha256: str) -> None:
        try:
            self.path(sha256).unlink()
        except FileNotFoundError:
            pass
