"""FMU files unpacked once per user and shared by every process that runs them.

A self-contained FMU unpacks to about 60 MB, and a study's pool workers and Dask
workers end without running ``atexit``: one extraction per process (or per run) would
fill ``/tmp`` over a sweep. So each FMU file (by resolved path, mtime and size) is
unpacked once into ``$TMPDIR/taylor-npc-fmus-<uid>/<key>/`` and reused by every later
process. The cache is made to survive what happens to shared temporary space:

- **Atomic and verified.** An FMU is unpacked into ``.tmp-<pid>-<start>-<random>/``,
  then :data:`MARKER` is written into it, last: the size and mtime of every file
  unpacked, and a hash of that list; then the folder is renamed to ``<key>``. A process
  that takes a folder from the cache checks every listed file against the marker (a
  ``stat`` each, no reading): a folder without a valid marker (half deleted, a file
  gone or changed, written by an older version) is unpacked again and replaced.
- **Partial folders removed.** A ``.tmp-*`` folder whose process is gone (``kill -9``
  during an extraction) is deleted by the next process that uses the cache; so is an
  unpacked-aside damaged folder.
- **Stale folders pruned.** A complete folder whose FMU file is gone or was rewritten
  (its key no longer matches the file's path, mtime and size) is deleted by the next
  process that uses the cache once nobody has used it for :data:`_STALE_S` (each process
  touches its folders' markers when it takes them and at most once a minute after);
  without this every rebuild of a self-contained FMU left 60 MB behind for good.
- **Storage faults are storage faults.** A full or read-only ``$TMPDIR`` raises
  :class:`ExtractionError`, an :class:`OSError` naming the cache folder, which the study
  runner reports as the storage fault it is (exit 1, the runs stay pending), never as
  a failed run.

An FMU never writes into its extracted folder.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

from fmpy import extract

from ..common.interrupts import reached
from ..common.processes import is_gone, start_time

__all__ = ["extracted_folder", "cache_root", "verify", "ExtractionError", "MARKER"]

#: The completion marker, written last into an unpacked folder.
MARKER = ".taylor-npc-complete.json"
_TMP, _OLD = ".tmp-", ".old-"

#: A partial folder of the old naming (no pid in its name) is removed once older than
#: this (no extraction takes that long); so is a complete folder whose FMU file is gone
#: or changed and whose marker nobody touched for this long.
_STALE_S = 3600.0
#: How often a process touches the marker of a folder it keeps using.
_TOUCH_S = 60.0

_UNZIPPED: dict[tuple[str, int, int], str] = {}
_CLEANED: set[str] = set()
_TOUCHED: dict[str, float] = {}


class ExtractionError(OSError):
    """The extraction cache could not be written (full or read-only ``$TMPDIR``):
    ``filename`` is the cache folder, ``strerror`` the OS error and the FMU."""


def cache_root() -> Path:
    """``$TMPDIR/taylor-npc-fmus-<uid>`` (``tempfile.gettempdir()``), not created."""
    return Path(tempfile.gettempdir()) / f"taylor-npc-fmus-{os.getuid()}"


class _Incomplete(Exception):
    """An unpacked folder lacks a member of its FMU (something removed it meanwhile)."""


def _manifest(fmu: Path, folder: Path) -> dict[str, list[int]]:
    """Size and mtime of every member of ``fmu`` as unpacked in ``folder``, each checked
    against the archive: the marker then says the extraction is complete, not only what
    happened to be there."""
    import zipfile

    files = {}
    with zipfile.ZipFile(fmu) as zf:
        for info in zf.infolist():
            if info.is_dir():
                continue
            try:
                st = (folder / info.filename).lstat()
            except FileNotFoundError:
                raise _Incomplete(info.filename) from None
            if st.st_size != info.file_size:
                raise _Incomplete(info.filename)
            files[info.filename] = [st.st_size, st.st_mtime_ns]
    return files


def _digest(files: dict[str, list[int]]) -> str:
    return hashlib.sha256(json.dumps(files, sort_keys=True).encode()).hexdigest()


def verify(folder: str | Path) -> bool:
    """True when ``folder`` holds a complete extraction: a valid :data:`MARKER` and every
    file it lists with the size and mtime it records (a ``stat`` per file)."""
    folder = Path(folder)
    try:
        marker = json.loads((folder / MARKER).read_text(encoding="utf-8"))
        files = marker["files"]
        if not isinstance(files, dict) or marker.get("digest") != _digest(files):
            return False
        for rel, (size, mtime_ns) in files.items():
            st = (folder / rel).lstat()
            if st.st_size != size or st.st_mtime_ns != mtime_ns:
                return False
    except (OSError, ValueError, KeyError, TypeError):
        return False
    return True


def _key_digest(path: str, mtime_ns: int, size: int) -> str:
    """The folder name of an FMU file's extraction."""
    return hashlib.sha256(repr((path, mtime_ns, size)).encode()).hexdigest()[:20]


def _touch(folder: Path) -> None:
    """Say that ``folder`` is in use (its marker's mtime), at most every :data:`_TOUCH_S`."""
    now = time.monotonic()
    if now - _TOUCHED.get(str(folder), -_TOUCH_S) < _TOUCH_S:
        return
    _TOUCHED[str(folder)] = now
    try:
        os.utime(folder / MARKER)
    except OSError:  # a read-only cache or a folder another process is replacing
        pass


def _is_stale(folder: Path) -> bool:
    """A complete extraction whose FMU file is gone or rewritten, unused for a while."""
    marker = folder / MARKER
    try:
        if time.time() - marker.stat().st_mtime <= _STALE_S:
            return False
        fmu = json.loads(marker.read_text(encoding="utf-8"))["fmu"]
    except (OSError, ValueError, KeyError, TypeError):
        return False  # no valid marker: verify() and the next unpack deal with it
    try:
        st = os.stat(fmu)
    except OSError:
        return True
    return _key_digest(str(fmu), st.st_mtime_ns, st.st_size) != folder.name


def _clean(root: Path) -> None:
    """Remove the ``.tmp-*`` and ``.old-*`` folders whose process is gone, and the stale
    complete folders (:func:`_is_stale`)."""
    try:
        entries = list(os.scandir(root))
    except OSError:
        return
    for e in entries:
        if not e.name.startswith((_TMP, _OLD)):
            if e.is_dir(follow_symlinks=False) and _is_stale(Path(e.path)):
                aside = Path(e.path).with_name(f"{_OLD}{os.getpid()}-"
                                               f"{start_time(os.getpid()) or 'x'}-{e.name}")
                try:  # out of the way first: a process looking it up unpacks afresh
                    os.rename(e.path, aside)
                except OSError:
                    continue
                shutil.rmtree(aside, ignore_errors=True)
            continue
        parts = e.name.split("-")  # .tmp-<pid>-<start>-<random>
        try:
            if not parts[2].isdigit():
                raise ValueError(parts[2])
            gone = is_gone(int(parts[1]), parts[2])
        except (IndexError, ValueError):  # the old naming .tmp-<random>, or no /proc
            try:
                gone = time.time() - e.stat(follow_symlinks=False).st_mtime > _STALE_S
            except OSError:
                continue
        if gone:
            shutil.rmtree(e.path, ignore_errors=True)


def _storage_error(exc: OSError, root: Path, fmu: Path) -> ExtractionError:
    return ExtractionError(exc.errno, f"{exc.strerror or exc} (unpacking {fmu.name} into "
                                      "the FMU extraction cache)", str(root))


def _unpack(fmu: Path, root: Path, final: Path) -> None:
    """Unpack ``fmu`` beside ``final``, write the marker, and put it in ``final``'s place."""
    me = f"{os.getpid()}-{start_time(os.getpid()) or 'x'}-"
    tmp = Path(tempfile.mkdtemp(prefix=_TMP + me, dir=root))
    try:
        extract(str(fmu), unzipdir=str(tmp))
        reached("extraction")  # a test's gate: kill -9 here leaves a partial folder
        files = _manifest(fmu, tmp)
        with open(tmp / MARKER, "w", encoding="utf-8") as f:
            json.dump({"fmu": str(fmu), "files": files, "digest": _digest(files)}, f)
            f.flush()
            os.fsync(f.fileno())
        if final.exists():  # damaged: move it aside first (a rename does not replace a folder)
            if verify(final):
                return  # another process repaired it meanwhile
            aside = Path(tempfile.mkdtemp(prefix=_OLD + me, dir=root))
            try:
                os.rename(final, aside / "x")
            except FileNotFoundError:  # another process moved it meanwhile
                pass
            shutil.rmtree(aside, ignore_errors=True)
        try:
            os.rename(tmp, final)
        except OSError:  # another process was first (ENOTEMPTY, EEXIST)
            if not verify(final):
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def extracted_folder(path: str | Path) -> str:
    """The extracted folder of an FMU file, shared by every process of this user.

    Verified against its completion marker the first time a process uses it, and
    unpacked again when damaged (see the module docstring).

    Raises
    ------
    ExtractionError
        When the cache cannot be written; nothing half-written is left behind.
    """
    path = Path(path).resolve()
    st = path.stat()
    key = (str(path), st.st_mtime_ns, st.st_size)
    if key in _UNZIPPED and (Path(_UNZIPPED[key]) / MARKER).is_file():
        _touch(Path(_UNZIPPED[key]))
        return _UNZIPPED[key]
    root = cache_root()
    final = root / _key_digest(*key)
    try:
        root.mkdir(mode=0o700, exist_ok=True)
        if str(root) not in _CLEANED:
            _clean(root)
            _CLEANED.add(str(root))
        for _ in range(3):
            if verify(final):
                break
            try:
                _unpack(path, root, final)
            except _Incomplete:
                continue  # a member vanished while unpacking: unpack again
        else:
            raise ExtractionError(0, f"cannot make a complete extraction of {path.name} "
                                     "(another process keeps replacing it)", str(final))
    except ExtractionError:
        raise
    except OSError as exc:
        if exc.filename is not None and Path(exc.filename) == path:
            raise  # the FMU file itself, not the cache
        raise _storage_error(exc, root, path) from None
    _touch(final)
    _UNZIPPED[key] = str(final)
    return _UNZIPPED[key]
