"""A command's output folder (``--out``): made and checked before anything runs.

One line saying what is wrong with it (:class:`OutDirError`), never a
traceback: a path that exists and is not a folder, one under a kernel
pseudo-filesystem (``/proc``, ``/sys``, ``/dev``: nothing there is a place
for logs, and root may even be allowed to write some of it), one that cannot
be made, or a folder we cannot write a file into. The commands check it
before they connect, send or compute anything.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

#: Kernel pseudo-filesystems: never a log folder.
PSEUDO = (Path("/proc"), Path("/sys"), Path("/dev"))


class OutDirError(ValueError):
    """The output folder cannot be used; the text names the option and the path."""


def _under(path: Path, root: Path) -> bool:
    return path == root or root in path.parents


def prepare(path: str | Path, option: str = "--out") -> Path:
    """``path`` as a folder we can write into (made if missing), or OutDirError."""
    p = Path(path)
    where = f"{option} {path}"
    try:
        real = p.resolve()
    except (OSError, RuntimeError) as err:          # a symlink loop
        raise OutDirError(f"{where}: cannot resolve the path: {err}") from None
    for root in PSEUDO:
        if _under(real, root):
            raise OutDirError(f"{where}: is under {root}, a kernel pseudo-filesystem, not a place for logs")
    if p.exists() and not p.is_dir():
        raise OutDirError(f"{where}: exists and is not a directory")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutDirError(f"{where}: cannot create the directory: {err.strerror or err}") from None
    try:
        with tempfile.TemporaryFile(dir=p):
            pass
    except OSError as err:
        raise OutDirError(f"{where}: cannot write into the directory: {err.strerror or err}") from None
    if not os.access(p, os.W_OK | os.X_OK):
        raise OutDirError(f"{where}: the directory is not writable")
    return p
