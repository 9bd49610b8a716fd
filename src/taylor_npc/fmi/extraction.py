"""FMU files unpacked once per user and shared by every process that runs them."""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from pathlib import Path

from fmpy import extract

__all__ = ["extracted_folder"]


_UNZIPPED: dict[tuple[str, int, int], str] = {}


def extracted_folder(path: str | Path) -> str:
    """The extracted folder of an FMU file, shared by every process of this user.

    A self-contained FMU unpacks to about 60 MB, and a study's pool workers and Dask
    workers end without running ``atexit``: one extraction per process (or per run)
    would fill ``/tmp`` over a sweep. So each FMU file (by resolved path, mtime and
    size) is unpacked once into ``$TMPDIR/taylor-npc-fmus-<uid>/<key>/``, atomically
    (into a temporary folder, then renamed), and reused by every later process; an
    FMU never writes into its extracted folder.
    """
    path = Path(path).resolve()
    st = path.stat()
    key = (str(path), st.st_mtime_ns, st.st_size)
    if key not in _UNZIPPED:
        digest = hashlib.sha256(repr(key).encode()).hexdigest()[:20]
        root = Path(tempfile.gettempdir()) / f"taylor-npc-fmus-{os.getuid()}"
        root.mkdir(mode=0o700, exist_ok=True)
        final = root / digest
        for _ in range(2):
            if (final / "modelDescription.xml").is_file():
                break
            shutil.rmtree(final, ignore_errors=True)  # a folder left half-deleted
            tmp = tempfile.mkdtemp(prefix=".tmp-", dir=root)
            extract(str(path), unzipdir=tmp)
            try:
                os.rename(tmp, final)
            except OSError:  # another process was first
                shutil.rmtree(tmp, ignore_errors=True)
        else:
            raise OSError(f"cannot extract {path} into {final}")
        _UNZIPPED[key] = str(final)
    return _UNZIPPED[key]
