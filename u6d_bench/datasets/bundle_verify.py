"""Opening a bundle and verifying it: the manifest's format and version, every member's
sha256 against the manifest, no unlisted member; the bundle's id.

:func:`~u6d_bench.datasets.bundle.load_bundle` reads through these (with the depth images
VSD needs left to be verified when they are read).
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

from u6d_bench.datasets.bundle_format import (
    FORMAT,
    FORMAT_VERSION,
    MANIFEST,
    PROVENANCE,
    _sha256_bytes,
)
from u6d_bench.errors import U6DError
from u6d_bench.files import sha256_file
from u6d_bench.records import Manifest


def _open_zip(path: Path) -> zipfile.ZipFile:
    if not path.exists():
        raise U6DError(
            "bundle file not found",
            path=path,
            hint="check the path, or build one with `u6d-bench build`.",
        )
    if path.is_dir():
        raise U6DError("is a folder, not a bundle file", path=path)
    try:
        return zipfile.ZipFile(path, "r")
    except (zipfile.BadZipFile, OSError) as e:
        raise U6DError(
            f"not a u6d bundle ({e})",
            path=path,
            hint="the file is truncated or not a bundle: rebuild it with `u6d-bench build`.",
        ) from None


def _read_member(zf: zipfile.ZipFile, name: str, path: Path) -> bytes:
    try:
        return zf.read(name)
    except KeyError:
        raise U6DError(
            f"bundle member {name} is missing",
            path=path,
            hint="the bundle is damaged: rebuild it with `u6d-bench build`.",
        ) from None
    except (zipfile.BadZipFile, OSError, EOFError) as e:  # CRC errors, truncation
        raise U6DError(
            f"bundle member {name} cannot be read ({e})",
            path=path,
            hint="the bundle is damaged: rebuild it or copy it again.",
        ) from None


#: Members read (and verified) only when used: the depth images VSD needs, the 2D ground
#: truth ``u6d-eval --coco`` needs (:mod:`u6d_bench.datasets.masks`).
_LAZY_PREFIX = ("vsd/depth/", "coco/")


def _verify(zf: zipfile.ZipFile, path: Path, *, lazy: bool = False
            ) -> tuple[Manifest, dict[str, bytes], str]:
    """(manifest, the members read, the content id: "" for a bundle written before
    ``provenance.json``, whose id is the file's sha256)."""
    raw = _read_member(zf, MANIFEST, path)
    try:
        man = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise U6DError(
            f"{MANIFEST} is not valid JSON ({e})", path=path, hint="rebuild the bundle."
        ) from None
    if not isinstance(man, dict) or man.get("format") != FORMAT:
        raise U6DError(
            f"not a u6d bundle ({MANIFEST} lacks format: {FORMAT})",
            path=path,
            hint="build bundles with `u6d-bench build`.",
        )
    version = man.get("format_version")
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise U6DError(
            f"bundle format_version {version!r} is newer than this u6d-bench reads "
            f"({FORMAT_VERSION})",
            path=path,
            hint="upgrade u6d-bench (pip install -U u6d-bench).",
        )
    listed = man.get("members")
    if not isinstance(listed, dict):
        raise U6DError(f"{MANIFEST} has no member checksums", path=path, hint="rebuild it.")
    split_out = man.get("provenance_member") == PROVENANCE
    present = set(zf.namelist()) - {MANIFEST} - ({PROVENANCE} if split_out else set())
    extra = sorted(present - set(listed))
    if extra:
        raise U6DError(
            f"bundle holds members the manifest does not list: {extra[:5]}",
            path=path,
            hint="the bundle was modified after it was built: rebuild it with `u6d-bench build`.",
        )
    data = {}
    for name in sorted(listed):
        if lazy and name.startswith(_LAZY_PREFIX):
            if name not in present:
                raise U6DError(f"bundle member {name} is missing", path=path,
                               hint="the bundle is damaged: rebuild it with `u6d-bench build`.")
            continue
        blob = _read_member(zf, name, path)
        if _sha256_bytes(blob) != listed[name]:
            raise U6DError(
                f"checksum of bundle member {name} does not match the manifest",
                path=path,
                hint="the bundle is corrupt or was modified: rebuild it with `u6d-bench build` "
                "or copy it again.",
            )
        data[name] = blob
    prov: dict = {}
    if split_out:
        # not in the checksums (it is outside the id); zip's CRC-32 still catches damage
        blob = _read_member(zf, PROVENANCE, path)
        try:
            prov = json.loads(blob.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise U6DError(f"{PROVENANCE} is not valid JSON ({e})", path=path,
                           hint="rebuild the bundle.") from None
        if not isinstance(prov, dict):
            raise U6DError(f"{PROVENANCE} is not a JSON object", path=path,
                           hint="rebuild the bundle.")
    return Manifest.from_dict(man, prov), data, _sha256_bytes(raw) if split_out else ""


def verify_bundle(path: str | Path) -> dict:
    """Check a bundle's format and every member's sha256; return its manifest.

    Returns
    -------
    dict
        The manifest's content and provenance fields together (the old single manifest's
        shape).

    Raises
    ------
    U6DError
        Naming the file and the first member that fails.
    """
    return inspect_bundle(path)[0].to_dict()


def inspect_bundle(path: str | Path) -> tuple[Manifest, str]:
    """Verify a bundle (every member's sha256) and return its manifest and id.

    Raises
    ------
    U6DError
        As :func:`verify_bundle`.
    """
    path = Path(path)
    with _open_zip(path) as zf:
        man, _, content_id = _verify(zf, path)
    return man, content_id or sha256_file(path)


def bundle_id(path: str | Path) -> str:
    """A bundle's id (:attr:`~u6d_bench.records.Bundle.sha256`), after verifying it.

    The sha256 of its ``manifest.json``, which lists the sha256 of every content member
    and holds no provenance: the same content gives the same id whatever the folder it
    was built from and the file's name. For a bundle written before ``provenance.json``
    existed, the sha256 of the file (its id then).

    Raises
    ------
    U6DError
        As :func:`verify_bundle`.
    """
    return inspect_bundle(path)[1]
