"""u6d_bench.files: atomic writes leave the old file or the new one, digests, folder guards."""

from __future__ import annotations

import hashlib
import os
import stat

import pytest

from u6d_bench import files
from u6d_bench.errors import U6DError
from u6d_bench.files import atomic_write, atomic_writer, make_dir, require_dir, sha256_file


def _leftovers(folder, name):
    return [p.name for p in folder.iterdir() if p.name.startswith(f".{name}.")]


def test_atomic_write_bytes_and_text(tmp_path):
    p = tmp_path / "a.bin"
    assert atomic_write(p, b"\x00\x01\n") == p
    assert p.read_bytes() == b"\x00\x01\n"
    atomic_write(p, "é\nz\n")  # text: utf-8, newlines untranslated
    assert p.read_bytes() == "é\nz\n".encode()
    atomic_write(p, "x", encoding="latin-1")
    assert p.read_bytes() == b"x"
    assert not _leftovers(tmp_path, "a.bin")


def test_failing_writer_keeps_the_old_content_and_no_partial_file(tmp_path):
    p = tmp_path / "scores.json"
    p.write_bytes(b"old")

    class Boom(RuntimeError):
        pass

    with pytest.raises(Boom):
        with atomic_writer(p) as f:
            f.write(b"half of the new")
            raise Boom  # the writer dies mid-way
    assert p.read_bytes() == b"old"
    assert not _leftovers(tmp_path, "scores.json")


def test_failing_writer_leaves_no_file_where_there_was_none(tmp_path):
    p = tmp_path / "new.csv"
    with pytest.raises(KeyboardInterrupt):
        with atomic_writer(p) as f:
            f.write(b"x")
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_failing_rename_keeps_the_old_content(tmp_path, monkeypatch):
    p = tmp_path / "r.csv"
    p.write_bytes(b"old")

    def replace(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(files.os, "replace", replace)
    with pytest.raises(OSError, match="No space left"):
        atomic_write(p, b"new")
    assert p.read_bytes() == b"old"
    assert not _leftovers(tmp_path, "r.csv")


def test_failing_fsync_keeps_the_old_content(tmp_path, monkeypatch):
    p = tmp_path / "f.csv"
    p.write_bytes(b"old")

    def fsync(fd):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(files.os, "fsync", fsync)
    with pytest.raises(OSError, match="Input/output"):
        atomic_write(p, b"new")
    assert p.read_bytes() == b"old"
    assert not _leftovers(tmp_path, "f.csv")


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600)])
def test_new_file_mode_follows_the_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        atomic_write(tmp_path / "u", b"x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "u").stat().st_mode) == mode


def test_explicit_perm_wins_over_the_umask(tmp_path):
    old = os.umask(0o077)
    try:
        atomic_write(tmp_path / "b.u6d", b"x", perm=0o644)
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "b.u6d").stat().st_mode) == 0o644


def test_missing_folder_raises_oserror_and_writes_nothing(tmp_path):
    with pytest.raises(FileNotFoundError):
        atomic_write(tmp_path / "nope" / "x", b"x")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("size", [0, 1, (1 << 20) - 1, 1 << 20, 3 * (1 << 20) + 17])
def test_sha256_file_equals_hashlib(tmp_path, size):
    data = os.urandom(size)
    p = tmp_path / "blob"
    p.write_bytes(data)
    assert sha256_file(p) == hashlib.sha256(data).hexdigest()
    assert sha256_file(str(p), chunk_bytes=4096) == hashlib.sha256(data).hexdigest()


def test_sha256_file_of_an_empty_file(tmp_path):
    (tmp_path / "e").touch()
    assert sha256_file(tmp_path / "e") == (
        "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"
    )


def test_old_names_are_the_helpers():
    import importlib

    from u6d_bench.baselines import runner
    from u6d_bench.datasets import bundle

    pytest.importorskip("sqlalchemy", reason="pip install 'u6d-bench[leaderboard]'")
    from u6d_bench.leaderboard.storage import blobs

    evaluate = importlib.import_module("u6d_bench.evaluation.evaluate")  # the package's
    # ``evaluate`` attribute is the function of that name

    assert bundle.sha256_file is sha256_file
    assert evaluate.sha256_of is sha256_file
    assert blobs.fsync_dir is files.fsync_path
    assert runner._fsync is files.fsync_path


def test_require_dir_names_the_folder_and_the_fix(tmp_path):
    assert require_dir(tmp_path, hint="h") == tmp_path
    missing = tmp_path / "out"
    with pytest.raises(U6DError) as e:
        require_dir(missing, hint="create it first.")
    assert e.value.path == str(missing)
    assert str(e.value) == f"{missing}: output folder does not exist Fix: create it first."
    (tmp_path / "file").touch()
    with pytest.raises(U6DError, match="output folder does not exist"):
        require_dir(tmp_path / "file", hint="h")


def test_make_dir_creates_parents_and_names_the_folder_and_the_fix(tmp_path):
    deep = tmp_path / "a" / "b"
    assert make_dir(deep, hint="h") == deep
    assert deep.is_dir()
    make_dir(deep, hint="h")  # existing: fine
    blocker = tmp_path / "f"
    blocker.touch()
    with pytest.raises(U6DError) as e:
        make_dir(blocker / "sub", what="data directory", hint="set U6D_DATA to a writable folder.")
    assert e.value.path == str(blocker / "sub")
    assert e.value.message.startswith("cannot create the data directory (")
    assert e.value.hint == "set U6D_DATA to a writable folder."
    assert str(e.value).startswith(f"{blocker / 'sub'}: cannot create the data directory (")


def test_blob_store_put_bytes(tmp_path):
    pytest.importorskip("sqlalchemy", reason="pip install 'u6d-bench[leaderboard]'")
    from u6d_bench.leaderboard.storage.blobs import BlobStore

    store = BlobStore(tmp_path / "blobs")
    sha, path = store.put_bytes(b"a,b\n")
    assert sha == hashlib.sha256(b"a,b\n").hexdigest()
    assert path == store.path(sha) and path.read_bytes() == b"a,b\n"
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert store.put_bytes(b"a,b\n") == (sha, path)  # already there
    assert [p.name for p in path.parent.iterdir()] == [path.name]
