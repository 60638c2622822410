"""Spool files of uploads in flight, named after the process that owns them.

A web process holds an exclusive ``flock`` on its own owner file ``tmp/up-<token>.owner``
for as long as it lives, and names its spool files ``tmp/up-<token>-*.csv``. The kernel
drops the lock the moment the process dies (crash, ``kill -9``, OOM), so at start-up
:func:`clean_dead` can tell a dead owner's spools (its lock can be taken: delete them at
once) from a live one's (the lock is held: keep them), whatever their age, for every
process sharing the data directory on this host, and on a network file system with
working locks (NFSv4). Files of another naming (older versions) keep the age rule.
"""

from __future__ import annotations

import fcntl
import os
import secrets
import socket
import threading
import time
from pathlib import Path

_OWNERS: dict[str, tuple[int, str, int]] = {}  # tmp dir -> (fd, prefix, pid)
_LOCK = threading.Lock()


def owner_prefix(tmp_dir: Path) -> str:
    """This process's spool-name prefix in ``tmp_dir`` (``up-<token>-``), its owner file
    created and locked on first use (again in a forked child: the pid changed)."""
    key = str(Path(tmp_dir).resolve())
    with _LOCK:
        hit = _OWNERS.get(key)
        if hit is not None and hit[2] == os.getpid():
            return hit[1]
        Path(key).mkdir(parents=True, exist_ok=True)
        token = secrets.token_hex(8)
        final = Path(key) / f"up-{token}.owner"
        # locked under a name no cleaner looks at, then renamed (the lock goes with the
        # inode): a cleaner never sees an owner file that is not locked yet
        tmp = Path(key) / f".up-{token}.owner.new"
        fd = os.open(tmp, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o600)
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        os.write(fd, f"{socket.gethostname()} {os.getpid()} {time.time():.0f}\n".encode())
        os.replace(tmp, final)
        _OWNERS[key] = (fd, f"up-{token}-", os.getpid())
        return f"up-{token}-"


def clean_dead(tmp_dir: Path, max_age_s: float = 24 * 3600) -> int:
    """Delete the spool files of dead processes in ``tmp_dir``; returns how many.

    Parameters
    ----------
    tmp_dir : Path
        The data directory's spool folder.
    max_age_s : float
        Files not named after an owner (older versions, strays) are deleted once older
        than this (seconds since their last change).

    Returns
    -------
    int
        Files removed (spools and owner files).
    """
    tmp_dir = Path(tmp_dir)
    if not tmp_dir.is_dir():
        return 0
    n = 0
    owners = set()
    for owner in tmp_dir.glob("up-*.owner"):
        token = owner.name[len("up-"):-len(".owner")]
        try:
            fd = os.open(owner, os.O_RDWR)
        except FileNotFoundError:
            continue
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                owners.add(token)  # alive: its spools stay
                continue
            for f in tmp_dir.glob(f"up-{token}-*"):
                n += _unlink(f)
            n += _unlink(owner)  # still under its lock: no one else deletes it twice
        finally:
            os.close(fd)
    now = time.time()
    for f in tmp_dir.iterdir():
        name = f.name
        if name.startswith("up-") and not name.endswith(".owner"):
            token = name[len("up-"):].split("-", 1)[0]
            if token not in owners and not (tmp_dir / f"up-{token}.owner").exists():
                n += _unlink(f)  # its owner is gone (cleaned above, or by another)
        elif name.endswith((".csv", ".part")) or name.startswith(".up-"):
            try:
                if now - f.stat().st_mtime > max_age_s:
                    n += _unlink(f)
            except OSError:
                pass
    return n


def _unlink(f: Path) -> int:
    try:
        f.unlink()
        return 1
    except OSError:
        return 0
