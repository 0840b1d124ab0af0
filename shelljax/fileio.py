"""The one atomic file writer: a reader sees the old file or the new one, never a part.

:func:`atomic_write` writes to a temporary file in the target's folder (same file
system, so the final ``os.replace`` is atomic), flushes it to disk and renames it over
the target. The temporary file is created with ``os.open(..., 0o666)``, so the kernel
applies the umask exactly as for a plain ``open(path, "w")`` (0644 under the usual
umask 022; ``tempfile.mkstemp`` would give 0600); a file that is replaced keeps its
permission bits, as it would with ``open``. On any failure the temporary file is
removed and the old file is left as it was.
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Callable
from pathlib import Path

__all__ = ["atomic_write"]


def atomic_write(path, data: str | bytes | Callable[[str], object]) -> Path:
    """Write ``data`` to ``path`` atomically and durably; returns the path.

    Args:
        path: the file to (re)place; missing parent folders are created.
        data: text (written as UTF-8), bytes, or a function ``write(tmp)`` that writes
            the content to the temporary file's path ``tmp`` (str) itself, for writers
            that want a file name (matplotlib's ``savefig``, ``PdfPages``).
    Raises:
        whatever writing raises (OSError, or the function's exception); the old file
        at ``path`` is then untouched and no temporary file is left.
    """
    path = Path(path)
    if isinstance(data, str):
        data = data.encode("utf-8")
    elif not (isinstance(data, (bytes, bytearray, memoryview)) or callable(data)):
        raise TypeError(f"data must be str, bytes or a function, got {type(data).__name__}")
    folder = path.parent
    folder.mkdir(parents=True, exist_ok=True)
    try:
        keep_mode = path.stat().st_mode & 0o7777
    except FileNotFoundError:
        keep_mode = None
    fd, tmp = _create_temp(folder, path.name)
    try:
        if callable(data):
            os.close(fd)
            fd = -1
            data(tmp)
            fd = os.open(tmp, os.O_RDONLY)
        else:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view) :]
        os.fsync(fd)
        os.close(fd)
        fd = -1
        if keep_mode is not None:
            os.chmod(tmp, keep_mode)
        os.replace(tmp, path)
    except BaseException:
        if fd >= 0:
            os.close(fd)
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    _sync_folder(folder)
    return path


def _create_temp(folder: Path, name: str) -> tuple[int, str]:
    """(fd, path) of a new, empty, exclusively created file in ``folder``, mode 0666 & ~umask."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
    for _ in range(100):
        tmp = os.path.join(folder, f".{name}.{secrets.token_hex(4)}.tmp")
        try:
            return os.open(tmp, flags, 0o666), tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"could not create a temporary file next to {folder / name}")


def _sync_folder(folder: Path) -> None:
    """Flush the rename to disk (POSIX); a no-op where folders cannot be opened."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
