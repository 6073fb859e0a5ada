"""Output files: checked before any work starts, written atomically (temp file, then rename)."""

from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path

from toolkit import OutputPathError


def check_output_path(path: str | os.PathLike[str], flag: str = "") -> Path:
    """Fail now, not after the work, if ``path`` cannot be written.

    Raises:
        OutputPathError: the path is a directory, its directory is missing or not writable.
    """
    p = Path(path)
    if p.is_dir():
        raise OutputPathError("is a directory, expected a file name", str(p), flag)
    _check_parent(p, flag)
    if p.exists() and not os.access(p, os.W_OK):
        raise OutputPathError("not writable", str(p), flag)
    return p


def _check_parent(p: Path, flag: str) -> None:
    """The directory ``p`` is to be written in exists and can be written."""
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise OutputPathError(f"directory {parent} does not exist", str(p), flag)
    if not os.access(parent, os.W_OK):
        raise OutputPathError("not writable", str(p), flag)


def check_new_directory(path: str | os.PathLike[str], flag: str = "") -> Path:
    """Fail now if the directory ``path`` (to be created, such as a rosbag2) exists or its parent
    cannot be written.

    Raises:
        OutputPathError: it exists, or its parent is missing or not writable.
    """
    p = Path(path)
    if p.exists():
        raise OutputPathError("exists: remove it or choose another name", str(p), flag)
    _check_parent(p, flag)
    return p


def write_atomic(path: str | os.PathLike[str], data: str | bytes, flag: str = "") -> Path:
    """Write ``data`` to a temporary file beside ``path`` and rename it over ``path``, so that an
    interrupted write leaves the old file (or none), never half of the new one. A symbolic link
    is followed (the file it names is replaced, the link kept); a path that is not a regular file
    (``/dev/stdout``, a pipe, a terminal) is written to as it is, since it cannot be replaced."""
    p = check_output_path(path, flag)
    payload = data.encode("utf-8") if isinstance(data, str) else data
    if p.exists() and not stat.S_ISREG(os.stat(p).st_mode):  # os.stat follows links
        with open(p, "wb") as f:
            f.write(payload)
        return p
    p = p.resolve() if p.is_symlink() else p
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent or ".")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(payload)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 would make every result private
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p
