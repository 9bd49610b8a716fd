"""Opening the files a command reads on the user's behalf, refusing what would hang.

Opening a FIFO for reading blocks until some process opens it for writing, and reading
a character device such as ``/dev/zero`` never ends, so a study file, a system file, a
run file or a study index that is one of those would hang the command. Every reader
opens its file through :func:`open_regular`: the path is checked with ``stat`` first (a
device is never opened), then opened with ``O_NONBLOCK`` and checked again with
``fstat`` on the open descriptor, which closes the race with a file swapped in between.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path
from typing import BinaryIO

__all__ = ["NotARegularFile", "FileTooLarge", "open_regular", "read_regular", "read_regular_text",
           "file_kind"]


class NotARegularFile(OSError):
    """A path that is a FIFO, a device, a socket or a folder, where a file was expected.

    ``strerror`` says what it is (``"a FIFO (named pipe), not a regular file"``).
    """


class FileTooLarge(OSError):
    """A file over the size limit of its reader; ``size`` and ``limit`` in bytes."""

    def __init__(self, path: str, size: int, limit: int) -> None:
        super().__init__(errno.EFBIG, f"file is {size} bytes, the limit is {limit}", path)
        self.size, self.limit = size, limit


_KINDS = [
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
    (stat.S_ISDIR, "a folder"),
]


def file_kind(mode: int) -> str | None:
    """What a ``st_mode`` is when it is not a regular file ("a FIFO (named pipe)"), else None."""
    if stat.S_ISREG(mode):
        return None
    for test, name in _KINDS:
        if test(mode):
            return name
    return "not a regular file"


def _refuse(path: str | os.PathLike, mode: int) -> None:
    kind = file_kind(mode)
    if kind is not None:
        raise NotARegularFile(errno.EINVAL, f"{kind}, not a regular file", str(path))


def open_regular(path: str | os.PathLike) -> BinaryIO:
    """Open a regular file for reading in binary mode.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    file object
        Opened ``"rb"``, blocking as usual (a regular file never blocks).

    Raises
    ------
    NotARegularFile
        If ``path`` is a FIFO, a device, a socket or a folder; nothing was read and, for
        anything but a FIFO swapped in after the first check, nothing was opened.
    OSError
        As :func:`open` does (missing file, no permission).
    """
    _refuse(path, os.stat(path).st_mode)
    flags = os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NOCTTY", 0)
    fd = os.open(path, flags)
    try:
        _refuse(path, os.fstat(fd).st_mode)
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_regular(path: str | os.PathLike, limit: int | None = None) -> bytes:
    """The bytes of a regular file (see :func:`open_regular`), at most ``limit`` of them.

    Raises
    ------
    FileTooLarge
        If the file has more than ``limit`` bytes; checked from ``fstat`` before reading
        and again while reading (a file that grows), so at most ``limit + 1`` bytes are read.
    NotARegularFile, OSError
        As :func:`open_regular`.
    """
    with open_regular(path) as f:
        if limit is None:
            return f.read()
        size = os.fstat(f.fileno()).st_size
        if size > limit:
            raise FileTooLarge(str(path), size, limit)
        data = f.read(limit + 1)
        if len(data) > limit:  # it grew since fstat
            raise FileTooLarge(str(path), max(len(data), os.fstat(f.fileno()).st_size), limit)
        return data


def read_regular_text(path: str | os.PathLike, limit: int | None = None) -> str:
    """:func:`read_regular` decoded as UTF-8 (``UnicodeDecodeError`` if it is not)."""
    return read_regular(Path(path), limit).decode("utf-8")
