"""Output paths the operating system can hold, checked before anything is written.

A component longer than the file system's ``NAME_MAX`` (255 bytes on Linux) or a path
longer than ``PATH_MAX`` (4096 bytes) fails with ``ENAMETOOLONG`` at the first write;
for a study that is after the output folder was prepared, or after the first run.
:func:`path_problem` finds both from the path alone, so a command refuses such an
``--out`` as the usage error it is.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["path_problem", "short_path"]


def short_path(path: str | os.PathLike[str], keep: int = 120) -> str:
    """``path`` for a one-line message: its head and tail when longer than ``keep``."""
    text = str(path)
    if len(text) <= keep:
        return text
    return f"{text[:keep * 2 // 3]}...{text[-(keep // 3):]} ({len(os.fsencode(text))} bytes)"


def _limit(path: Path, name: str, default: int) -> int:
    """``pathconf`` of the nearest existing folder above ``path`` (``default`` if none)."""
    for p in (path, *path.parents):
        try:
            if p.is_dir():
                return int(os.pathconf(p, name))
        except (OSError, ValueError):
            continue
    return default


def path_problem(path: str | os.PathLike[str], deepest: int = 0) -> str | None:
    """Why ``path`` cannot be written, judged from its length alone; None if it can.

    Parameters
    ----------
    path : path-like
        A file or folder to write (need not exist).
    deepest : int
        Bytes of the longest relative path the command writes under ``path`` (the run
        files of a study: ``runs/.tmp-<id>.mcap.XXXXXXXX``), so that the limit is met
        by the deepest file and not only by the folder.
    """
    absolute = Path(os.path.abspath(path))
    name_max = _limit(absolute, "PC_NAME_MAX", 255)
    for part in absolute.parts[1:]:
        n = len(os.fsencode(part))
        if n > name_max:
            return (f"a name of {n} bytes ({short_path(part, 40)}) is longer than the "
                    f"{name_max} bytes the file system allows (NAME_MAX)")
    path_max = _limit(absolute, "PC_PATH_MAX", 4096)
    n = len(os.fsencode(str(absolute))) + (1 + deepest if deepest else 0)
    if n >= path_max:
        what = "with the files written under it, the path is" if deepest else "the path is"
        return (f"{what} {n} bytes long; the system allows fewer than {path_max} "
                "(PATH_MAX)")
    return None
