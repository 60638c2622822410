"""File-system details shared by every writer: the permissions a new file should get.

``tempfile.mkstemp`` creates files 0600 whatever the umask, so an atomic write (temporary
file + ``os.replace``) would leave reports and bundles unreadable to colleagues under
the usual umask 022. :func:`default_file_mode` is what ``open(path, "w")`` would give.
"""

from __future__ import annotations

import os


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
