"""Build every taylor-npc FMU into ``build/fmus/`` with pythonfmu, reusing what is unchanged.

Usage (the command line is :mod:`taylor_npc.cli.fmus`)::

    taylor-npc build-fmus [NAME ...] [--out DIR] [--light] [--quiet]
    taylor-npc build-fmus --native [NAME ...] [--out DIR]   # the C twins (fmi/native.py)
    python build_fmu.py ...                                  # the same, in a source checkout

The adapters are ``fmu_src/`` and ``plants/`` of the repository; a wheel carries the same
files as package data under ``taylor_npc/fmi/adapters/`` (``setup.py`` maps them), so an
installed package builds the same FMUs (:func:`adapter_root`). Builds are
byte-reproducible (:mod:`taylor_npc.fmi.reproducible`: content GUID, fixed zip order and
dates), and every FMU carries a ``documentation/index.html`` generated from its
declaration (:mod:`taylor_npc.fmi.documentation`).

pythonfmu writes each FMU's model description from its adapter (``NpcSlave.to_xml``:
units, output dependencies, InitialUnknowns); :func:`taylor_npc.fmi.runtime.package_fmu`
then replaces pythonfmu's prebuilt export binary and resources with the project's own:
the FMI 2.0 export library compiled here (the glue ``native/src/fmi2.c`` over the Python
bridge ``fmu_src/export/python_bridge.c``), the FMU's Python code in a package named after
its content hash, and (by default) the Python it runs on: libpython, the standard-library modules and the packages (numpy) it imports.
Such a self-contained FMU runs on any Linux x86-64 machine, with or without Python, and
in a Python host of any version (one whose interpreter it cannot join runs it in a child
process, on its own Python).

``--light`` builds FMUs without the bundled Python: they use the build machine's
libpython, standard library and site-packages by absolute path, and run only where
that Python is installed at that path (README, "FMUs on another machine").

Unchanged FMUs are not rebuilt. Each FMU has a key (:func:`fmu_key`,
:func:`native_key`): the SHA-256 of everything its bytes depend on. An FMU in the output
folder whose recorded key (``DIR/.taylor-npc-build/<name>.fmu.json``) is the current
one is up to date; an optional cache folder keeps built FMUs by key, shared by processes
(a file lock per FMU), so that the test suite's fixtures and ``make demo`` copy instead
of building. Since builds are byte-reproducible, a
copy is exactly what a rebuild writes (``tests/fmi/test_fmu_trust.py`` rebuilds and
compares).
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import functools
import hashlib
import importlib.metadata
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, Iterator, List, Optional, Sequence

from . import runtime
from .reproducible import adapter_root

ROOT = adapter_root()  # the repository, or the installed package's adapters/
FMU_SRC = ROOT / "fmu_src"
PLANTS = ROOT / "plants"
PACKAGE = Path(__file__).resolve().parents[1]  # src/taylor_npc (or site-packages/taylor_npc)
CORE = PACKAGE
#: Where ``taylor-npc build-fmus`` writes by default (relative to the working directory,
#: where a system file looks for FMUs: :func:`taylor_npc.cosim.system.find_fmu`);
#: ``build_fmu.py`` writes to the repository's ``build/fmus``.
DEFAULT_DEST = Path("build") / "fmus"
#: The cache folder of ``build-fmus`` when ``--cache`` is not given (``build_fmu.py``
#: defaults to the repository's ``build/fmu-cache``).
CACHE_ENV = "TAYLOR_NPC_FMU_CACHE"

#: Every FMU of the product: model identifier -> adapter script.
ADAPTERS = {
    "ArmController": FMU_SRC / "ArmController.py",
    "UnicycleController": FMU_SRC / "UnicycleController.py",
    "ArmReference": FMU_SRC / "ArmReference.py",
    "UnicycleReference": FMU_SRC / "UnicycleReference.py",
    "TwoLinkArm": PLANTS / "TwoLinkArm.py",
    "Unicycle": PLANTS / "Unicycle.py",
    # Peers (issue 7): same inputs and outputs as the controllers above.
    "ComputedTorqueController": FMU_SRC / "ComputedTorqueController.py",
    "KanayamaController": FMU_SRC / "KanayamaController.py",
    "NmpcController": FMU_SRC / "NmpcController.py",  # runs only with casadi installed
}

#: FMUs whose code path imports casadi (the optional extra ``[peers]``).
NEEDS_CASADI = ("NmpcController",)

#: Adapters a peer adapter subclasses, bundled beside it.
ADAPTER_BASES = {
    "ComputedTorqueController": (FMU_SRC / "ArmController.py",),
    "KanayamaController": (FMU_SRC / "UnicycleController.py",),
    "NmpcController": (FMU_SRC / "ArmController.py",),
}

#: Files every adapter imports, bundled beside it.
COMMON_FILES = (FMU_SRC / "npc_fmu_adapter.py",)

#: The build's own code, by module: the key covers its import closure (whatever files
#: it grows), so a change to the build rebuilds every FMU.
BUILD_MODULES = ("taylor_npc.fmi.build",)
#: Version of the key's layout; bump it to invalidate every cached FMU.
KEY_FORMAT = "npc-fmu-key-1"
#: Where a folder of FMUs records their keys (one JSON file per FMU, with the file's
#: size and modification time, so a replaced FMU is rebuilt).
STAMPS = ".taylor-npc-build"
#: Cached FMUs kept per FMU and variant (the most recently used); older ones are removed.
CACHE_KEEP = 3


class UnknownFmuError(ValueError):
    """A requested FMU name that is not one of :data:`ADAPTERS`."""


class BuildStorageError(OSError):
    """A folder the build writes to (the temporary folder, the cache, the output) is full
    or not writable; the message names the folder."""


def support_files(name: str) -> List[Path]:
    """The top-level modules the adapter of ``name`` imports (bundled beside it)."""
    return [*COMMON_FILES, *ADAPTER_BASES.get(name, ())]


def package_modules(scripts: Sequence[Path]) -> List[str]:
    """Every ``taylor_npc`` module the adapter ``scripts`` import, directly or not.

    The dotted names of the files the FMU bundles (the walker is
    :func:`taylor_npc.fmi.runtime.collect_sources`): imports are read from the source,
    function-level ones included, so the set is what the FMU can ever import, not only
    what one run happens to touch; each package's ``__init__`` on the way is included.

    Parameters
    ----------
    scripts : sequence of pathlib.Path
        The adapter first, then the top-level modules it imports.
    """
    scripts = [Path(s) for s in scripts]
    src = runtime.collect_sources(scripts[0], scripts[1:], CORE)
    prefix = CORE.name + "/"
    names = []
    for rel in src.files:
        if rel.startswith(prefix):
            parts = rel[:-3].split("/")
            names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return sorted(names)


# ----------------------------------------------------------------------------- keys
def _feed(digest, *parts: object) -> None:
    for part in parts:
        data = part if isinstance(part, bytes) else str(part).encode("utf-8")
        digest.update(len(data).to_bytes(8, "little") + data)


def _feed_tree(digest, folder: Path) -> None:
    """Every file below ``folder`` (path and bytes), whatever files it holds."""
    _feed(digest, "tree", folder.name)
    if not folder.is_dir():
        return
    for path in sorted(folder.rglob("*")):
        if path.is_file() and "__pycache__" not in path.parts and path.suffix != ".pyc":
            _feed(digest, path.relative_to(folder).as_posix(), path.read_bytes())


def _tool_version(name: str) -> str:
    found = shutil.which(name)
    if found is None:
        return f"{name}: none"
    proc = subprocess.run([found, "--version"], capture_output=True, text=True)
    return f"{found}: {proc.stdout.splitlines()[0] if proc.stdout else proc.returncode}"


@functools.lru_cache(maxsize=None)
def _environment() -> str:
    """What the build takes from this machine: the Python (its files and paths), every
    installed distribution (numpy is bundled, pythonfmu writes the model description,
    fmpy gives the headers) and the C tools."""
    libpython = Path(sysconfig.get_config_var("LIBDIR") or "/") / \
        (sysconfig.get_config_var("INSTSONAME") or "none")
    stat = libpython.stat() if libpython.is_file() else None
    dists = sorted(f"{d.metadata['Name']}=={d.version}"
                   for d in importlib.metadata.distributions())
    lines = [sys.version, sys.executable, sys.prefix, sys.base_prefix,
             sysconfig.get_config_var("SOABI") or "", json.dumps(sysconfig.get_paths(), sort_keys=True),
             f"{libpython} {stat.st_size if stat else 0} {stat.st_mtime_ns if stat else 0}",
             *dists, _tool_version("gcc"), _tool_version("strip")]
    return "\n".join(lines)


def fmu_key(script: Path, support: Sequence[Path] = (), light: bool = False,
            core: Path = CORE) -> str:
    """The cache key of the pythonfmu FMU built from ``script``: SHA-256 (hex).

    It covers, file by file, the adapter, its support modules and the ``taylor_npc``
    modules the FMU bundles (the import walker's closure), the build's own code (the
    closure of :data:`BUILD_MODULES`), every file the export library is compiled from
    (``fmu_src/export/``, the FMI glue ``native/src/`` and ``native/include/``, the
    glibc header ``native/platform/glibc_2_17.h``), the variant (light or
    self-contained) and the environment: the Python (version, paths, libpython), every
    installed distribution's version and the C tools. Two builds with the same key
    write the same bytes.

    Parameters
    ----------
    script, support, light, core
        As for :func:`build_fmu`.
    """
    src = runtime.collect_sources(Path(script), [Path(p) for p in support], Path(core),
                                  modules=BUILD_MODULES)
    digest = hashlib.sha256()
    _feed(digest, KEY_FORMAT, "light" if light else "bundled")
    for rel in sorted(src.files):
        _feed(digest, rel, src.files[rel].read_bytes())
    for folder in (runtime.EXPORT_DIR, runtime.GLUE_DIR, runtime.FMI_HEADERS):
        _feed_tree(digest, folder)
    for header in runtime.GLIBC_HEADERS:  # force-included into the export library
        _feed(digest, header.name, header.read_bytes())
    _feed(digest, _environment())
    return digest.hexdigest()


def native_key(name: str, platforms: Optional[Sequence[str]] = None) -> str:
    """The cache key of the native twin ``name`` (:func:`fmu_key`'s, for the C build).

    It covers the Python adapter's import closure (the twin's declaration is the
    adapter's), every file of the repository's ``native/`` folder, the build code
    (:mod:`taylor_npc.fmi.native` and its closure), the platforms and their compilers.
    """
    from . import native
    from .toolchains import WIN64_CC

    platforms = tuple(native.default_platforms() if platforms is None else platforms)
    src = runtime.collect_sources(ADAPTERS[name], support_files(name), CORE,
                                  modules=(*BUILD_MODULES, "taylor_npc.fmi.native"))
    digest = hashlib.sha256()
    _feed(digest, KEY_FORMAT, "native", name, *platforms)
    for rel in sorted(src.files):
        _feed(digest, rel, src.files[rel].read_bytes())
    _feed_tree(digest, native.NATIVE)
    _feed(digest, _environment(), _tool_version(WIN64_CC) if "win64" in platforms else "")
    return digest.hexdigest()


# ------------------------------------------------------------------- storage faults
_FULL = (errno.ENOSPC, errno.EDQUOT)


def _is_full_error(exc: BaseException) -> bool:
    """``exc`` (or what caused it) says that a disk is full."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OSError) and exc.errno in _FULL:
            return True
        text = str(exc)
        if "No space left on device" in text or "Disk quota exceeded" in text:
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def _free_bytes(folder: Path) -> int:
    try:
        st = os.statvfs(folder)
    except OSError:
        return 0
    return st.f_bavail * st.f_frsize


#: Room a build needs in the temporary folder, by variant (measured peaks: 134 MB for a
#: self-contained FMU, 1.4 MB for a light one).
TEMPORARY_NEED = {"bundled": 160 << 20, "light": 8 << 20, "native": 8 << 20}


def temporary_folder() -> Path:
    """The folder the build's temporary files go to (``$TMPDIR``, else ``/tmp``)."""
    return Path(tempfile.gettempdir())


@contextlib.contextmanager
def _writing(folder: Path, what: str) -> Iterator[None]:
    """Turn a full or unwritable ``folder`` into a :class:`BuildStorageError` naming it."""
    try:
        yield
    except BuildStorageError:
        raise
    except OSError as exc:
        reason = os.strerror(errno.ENOSPC) if _is_full_error(exc) else (exc.strerror or str(exc))
        raise BuildStorageError(exc.errno or errno.EIO, f"cannot write {what}: {reason}") from exc


@contextlib.contextmanager
def _temporary_space(tmp: Path, variant: str, what: str) -> Iterator[None]:
    """A build step in the temporary folder ``tmp``: if it fails on a full disk, or with
    less room left there than a build needs (a tool that failed for want of space, gcc
    or the tracing run, says so only in its own words), the error is a
    :class:`BuildStorageError` naming the temporary folder, not the file being written.
    Checked here, before ``tmp`` is removed and its space freed."""
    try:
        yield
    except BuildStorageError:
        raise
    except Exception as exc:
        free, need = _free_bytes(tmp), TEMPORARY_NEED[variant]
        if not (_is_full_error(exc) or free < need):
            raise
        raise BuildStorageError(
            errno.ENOSPC, f"the temporary folder {temporary_folder()} is full ({what}: "
            f"{free / 2**20:.1f} MB free, about {need >> 20} MB needed): free space in it "
            f"or set TMPDIR to another folder") from exc


# ---------------------------------------------------------------------- the builds
def _build_in_temporary_folder(script: Path, out_dir: Path, support: Sequence[Path],
                               light: bool, export_library: Optional[Path],
                               core: Path) -> Path:
    """Build ``script``'s FMU into ``out_dir`` (a temporary folder)."""
    from pythonfmu import FmuBuilder

    support = [Path(p) for p in support if Path(p).suffix == ".py"]
    for path in (str(PACKAGE.parent), str(FMU_SRC)):
        if path not in sys.path:
            sys.path.insert(0, path)
    variant = "light" if light else "bundled"
    with tempfile.TemporaryDirectory(prefix="npc_build_") as tmp:
        tmp = Path(tmp)
        with _temporary_space(tmp, variant, f"building {Path(script).stem}"):
            if export_library is None:
                export_library = runtime.compile_export_library(tmp / "npc_export.so")
            built = FmuBuilder.build_FMU(
                script, dest=tmp / "stock", project_files=support,
                canGetAndSetFMUstate=True, canSerializeFMUstate=True)
            target = out_dir / built.name
            runtime.package_fmu(built, target, Path(script), support, Path(core),
                                export_library, light=light)
    return target


def _stamp_path(dest: Path, fmu: str) -> Path:
    return dest / STAMPS / f"{fmu}.json"


def _up_to_date(dest: Path, fmu: str, key: str) -> bool:
    try:
        stamp = json.loads(_stamp_path(dest, fmu).read_text(encoding="utf-8"))
        st = (dest / fmu).stat()
    except (OSError, ValueError):
        return False
    return stamp == {"key": key, "size": st.st_size, "mtime_ns": st.st_mtime_ns}


def _install(source: Path, target: Path, key: str) -> None:
    """Copy ``source`` to ``target`` through ``target.partial`` (removed if the copy
    fails: a full disk leaves no half-written FMU) and record its key."""
    partial = target.with_name(target.name + ".partial")
    with _writing(target.parent, str(target)):
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(source, partial)
            os.replace(partial, target)
        finally:
            partial.unlink(missing_ok=True)
        st = target.stat()
        stamp = _stamp_path(target.parent, target.name)
        stamp.parent.mkdir(exist_ok=True)
        stamp.write_text(json.dumps({"key": key, "size": st.st_size,
                                     "mtime_ns": st.st_mtime_ns}), encoding="utf-8")


class _Lock:
    """An exclusive ``flock`` on ``path`` (released when the process ends, however)."""

    def __init__(self, path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        self.fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)

    def acquire(self, blocking: bool) -> bool:
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            return False
        return True

    def close(self) -> None:
        os.close(self.fd)  # releases the lock


@dataclass
class _Item:
    """One FMU to make: its file name, key, variant and how to build it into a folder."""

    fmu: str
    key: str
    variant: str
    make: Callable[[Path], Path]


def _cache_entry(cache: Path, variant: str, fmu: str, key: str) -> Path:
    return cache / variant / Path(fmu).stem / f"{key}.fmu"


def _prune(folder: Path, keep: Path) -> None:
    """Remove all but the :data:`CACHE_KEEP` most recently used FMUs in ``folder``,
    skipping any another process holds (its lock is taken)."""
    entries = sorted(folder.glob("*.fmu"), key=lambda p: p.stat().st_mtime_ns, reverse=True)
    for old in entries[CACHE_KEEP:]:
        if old == keep:
            continue
        lock = _Lock(old.with_suffix(".lock"))
        try:
            if lock.acquire(blocking=False):
                old.unlink(missing_ok=True)
                old.with_suffix(".lock").unlink(missing_ok=True)
        finally:
            lock.close()


def _obtain(item: _Item, dest: Path, cache: Optional[Path], force: bool) -> str:
    """Make ``dest/item.fmu`` (the caller holds its locks); say how it was made."""
    target = dest / item.fmu
    if not force and _up_to_date(dest, item.fmu, item.key):
        return "up to date"
    if cache is None:
        with tempfile.TemporaryDirectory(prefix="npc_fmu_") as tmp:
            _install(item.make(Path(tmp)), target, item.key)
        return "built"
    entry = _cache_entry(cache, item.variant, item.fmu, item.key)
    how = "from the cache"
    if force or not entry.is_file():
        with tempfile.TemporaryDirectory(prefix="npc_fmu_") as tmp:
            built = item.make(Path(tmp))
            partial = entry.with_name(entry.name + ".partial")
            with _writing(entry.parent, f"the FMU cache {entry.parent}"):
                try:
                    entry.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(built, partial)
                    os.replace(partial, entry)
                finally:
                    partial.unlink(missing_ok=True)
        how = "built"
    _install(entry, target, item.key)
    with contextlib.suppress(OSError):
        os.utime(entry)  # most recently used: kept by _prune
        _prune(entry.parent, entry)
    return how


def _make_all(items: Sequence[_Item], dest: Path, cache: Optional[Path], force: bool,
              progress: Optional[Callable[[str, str], None]]) -> None:
    """Make every item; several processes may make the same ones into the same folders.

    Each FMU is made under two locks, its output file's and (with a cache) its cache
    entry's, taken in that order. An FMU whose lock another process holds is left for
    later, so that two test workers build two FMUs at once instead of one after the
    other; when every one left is held, this waits for the first.
    """
    pending = list(items)
    blocking = False
    while pending:
        made = False
        for item in list(pending):
            locks: List[_Lock] = []
            try:
                with _writing(dest, str(dest)):
                    locks.append(_Lock(dest / STAMPS / f"{item.fmu}.lock"))
                if cache is not None:
                    entry = _cache_entry(cache, item.variant, item.fmu, item.key)
                    with _writing(cache, f"the FMU cache {cache}"):
                        locks.append(_Lock(entry.with_suffix(".lock")))
                if not all(lock.acquire(blocking) for lock in locks):
                    continue
                how = _obtain(item, dest, cache, force)
            finally:
                for lock in reversed(locks):
                    lock.close()
            pending.remove(item)
            made, blocking = True, False
            if progress is not None:
                progress(item.fmu, how)
        if not made:
            blocking = True  # everything left is being made elsewhere: wait for it


class _ExportLibrary:
    """The export library compiled once per :func:`build_all`, when a first FMU needs it."""

    def __init__(self, stack: contextlib.ExitStack):
        self.stack, self.path = stack, None

    def __call__(self) -> Path:
        if self.path is None:
            tmp = Path(self.stack.enter_context(tempfile.TemporaryDirectory(prefix="npc_export_")))
            with _temporary_space(tmp, "light", "compiling the FMI export library"):
                self.path = runtime.compile_export_library(tmp / "npc_export.so")
        return self.path


def build_fmu(script: Path, dest_dir: Path, project_files: Sequence[Path] = (),
              light: bool = False, export_library: Optional[Path] = None,
              core: Path = CORE, cache: Optional[Path] = None) -> Path:
    """Build one FMU from ``script`` (unless ``dest_dir`` holds it up to date).

    Parameters
    ----------
    script : pathlib.Path
        The adapter (a module with one ``Fmi2Slave`` subclass named like the file).
    dest_dir : pathlib.Path
        Where ``<ModelIdentifier>.fmu`` is written.
    project_files : sequence of pathlib.Path
        Top-level modules the adapter imports (the glue, a base adapter); the
        ``taylor_npc`` modules it needs are found from its imports.
    light : bool
        Without the bundled Python (see the module docstring).
    export_library : pathlib.Path, optional
        A compiled export library (``runtime.compile_export_library``); compiled here if not given.
    core : pathlib.Path
        The ``taylor_npc`` package folder whose modules are bundled (a test builds an
        FMU from a changed copy).
    cache : pathlib.Path, optional
        A cache folder (see :func:`build_all`).

    Returns
    -------
    pathlib.Path
        The FMU.

    Raises
    ------
    BuildStorageError
        If the temporary folder, the cache or ``dest_dir`` is full or not writable.
    """
    script, dest_dir = Path(script), Path(dest_dir)
    support = [Path(p) for p in project_files]
    item = _Item(f"{script.stem}.fmu", fmu_key(script, support, light, core),
                 "light" if light else "bundled",
                 lambda out: _build_in_temporary_folder(script, out, support, light,
                                                        export_library, core))
    with _writing(dest_dir, str(dest_dir)):
        (dest_dir / STAMPS).mkdir(parents=True, exist_ok=True)
    _make_all([item], dest_dir, Path(cache) if cache else None, False, None)
    return dest_dir / item.fmu


def _names(names: Optional[Sequence[str]], native: bool) -> List[str]:
    if native:
        from .native import NATIVE_MODELS

        known = list(NATIVE_MODELS)
    else:
        known = list(ADAPTERS)
    names = known if not names else list(dict.fromkeys(names))
    unknown = [n for n in names if n not in known]
    if unknown:
        raise UnknownFmuError(f"unknown {'native ' if native else ''}FMU "
                              f"{', '.join(unknown)}; known: {', '.join(known)}")
    return names


def build_all(dest_dir: Optional[Path] = None, names: Optional[Sequence[str]] = None,
              light: bool = False, native: bool = False, cache: Optional[Path] = None,
              force: bool = False,
              progress: Optional[Callable[[str, str], None]] = None) -> List[Path]:
    """Build the product's FMUs (all, or those in ``names``) into ``dest_dir``.

    An FMU already in ``dest_dir`` with the current key (:func:`fmu_key`) is kept; one
    in ``cache`` under the current key is copied; only the others are built.

    Parameters
    ----------
    dest_dir : pathlib.Path, optional
        Default ``build/fmus`` (``build/fmus/native`` with ``native``).
    names : sequence of str, optional
        Model identifiers; default all (all that have a native twin, with ``native``).
    light : bool
        Without the bundled Python (pythonfmu FMUs only).
    native : bool
        Build the native C twins (:func:`taylor_npc.fmi.native.build_native`) instead
        of the pythonfmu FMUs.
    cache : pathlib.Path, optional
        A folder of built FMUs by key, shared by every process that builds (locked per
        FMU); built FMUs are added to it, and all but the :data:`CACHE_KEEP` most
        recently used per FMU removed.
    force : bool
        Build every FMU, even an up-to-date or cached one.
    progress : callable, optional
        Called as ``progress(file_name, how)`` after each FMU, ``how`` being
        ``"up to date"``, ``"from the cache"`` or ``"built"``.

    Returns
    -------
    list of pathlib.Path
        The FMUs, in the order of ``names``.

    Raises
    ------
    UnknownFmuError
        If a name is not a known FMU (the message lists the known ones).
    BuildStorageError
        If the temporary folder, the cache or ``dest_dir`` is full or not writable.
    """
    names = _names(names, native)
    dest = Path(dest_dir) if dest_dir else (DEFAULT_DEST / "native" if native else DEFAULT_DEST)
    with _writing(dest, str(dest)):
        (dest / STAMPS).mkdir(parents=True, exist_ok=True)
    with contextlib.ExitStack() as stack:
        library = _ExportLibrary(stack)
        items = [_item(name, light, native, library) for name in names]
        _make_all(items, dest, Path(cache) if cache else None, force, progress)
    return [dest / item.fmu for item in items]


def _item(name: str, light: bool, native: bool, library: _ExportLibrary) -> _Item:
    if native:
        def make(out: Path) -> Path:
            from .native import build_native

            with _temporary_space(out, "native", f"building the native {name}"):
                return build_native([name], dest=out)[0]

        return _Item(f"{name}.fmu", native_key(name), "native", make)
    support = support_files(name)
    return _Item(f"{name}.fmu", fmu_key(ADAPTERS[name], support, light),
                 "light" if light else "bundled",
                 lambda out: _build_in_temporary_folder(ADAPTERS[name], out, support, light,
                                                        library(), CORE))


def status(names: Optional[Sequence[str]] = None, dest_dir: Optional[Path] = None,
           light: bool = False, native: bool = False,
           cache: Optional[Path] = None) -> Dict[str, str]:
    """What :func:`build_all` would do per FMU now: ``"up to date"``, ``"in the cache"``
    or ``"to build"`` (by model identifier; another process may change it meanwhile)."""
    names = _names(names, native)
    dest = Path(dest_dir) if dest_dir else (DEFAULT_DEST / "native" if native else DEFAULT_DEST)
    out = {}
    for name in names:
        key = native_key(name) if native else fmu_key(ADAPTERS[name], support_files(name), light)
        variant = "native" if native else "light" if light else "bundled"
        if _up_to_date(dest, f"{name}.fmu", key):
            out[name] = "up to date"
        elif cache is not None and _cache_entry(Path(cache), variant, f"{name}.fmu", key).is_file():
            out[name] = "in the cache"
        else:
            out[name] = "to build"
    return out
