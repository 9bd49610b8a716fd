"""What goes into a taylor-npc FMU besides its adapter: the runtime bundle.

:func:`package_fmu` turns the FMU that pythonfmu wrote (model description, adapter) into
the FMU the product ships:

``binaries/linux64/<id>.so``
    the project's own FMI 2.0 export library: the glue ``native/src/fmi2.c`` (every FMI
    rule, shared with the native twins) over the Python FMUs' model interface
    ``fmu_src/export/python_model.c`` (the bridge ``python_bridge.c`` in process, or
    ``out_of_process.c`` where the host's interpreter cannot run the FMU), compiled by
    :func:`compile_export_library` with this Python's headers; it links against no
    libpython, finds every C-API function with ``dlsym`` and needs glibc 2.17;
``binaries/linux64/npc_fmu_child``
    the launcher of the out-of-process mode: the bridge in a process of its own,
    started by the export library through the dynamic loader;
``binaries/linux64/libpython3.X.so.1.0``
    this Python's libpython, stripped (self-contained build only);
``resources/npc_fmu/runtime.cfg`` and ``boot.py``
    how the C library starts or joins an interpreter and imports the FMU's code, and
    (self-contained build) ``glibc=``, the oldest glibc every bundled binary runs on
    (:func:`glibc_floor`), which ``fmi2Instantiate`` checks before it loads any;
``resources/npc_fmu/declaration.cfg``
    the variable table the glue checks every call against, generated from the model
    description (:mod:`taylor_npc.fmi.declaration`);
``resources/npc_fmu_<hash>/``
    the FMU's Python code in one package named after the hash of its files: the
    adapter, the shared glue, the part of ``taylor_npc`` the adapter imports (static
    closure over its imports) and the pythonfmu runtime classes. Imports of these
    modules are rewritten to that package, so two FMUs built from different code never
    share a module;
``resources/python/``
    (self-contained build only) the standard-library modules the FMU imports, compiled
    into ``lib/python3X.zip``, the extension modules of ``lib-dynload`` it loads, and the
    third-party packages it imports (numpy) in ``site-packages``. Which modules: those
    loaded by a run of the FMU in a subprocess (instantiate, initialise, 50 steps, FMU
    state round trip), plus the ``encodings`` package, plus the static closure's
    standard-library imports. A package in :data:`EXTERNAL` (casadi, 277 MB) is not
    bundled; the FMU imports only that package from the build machine's folder.

The light variant (``light=True``) carries no Python: ``runtime.cfg`` points at the build
machine's libpython, standard library and site-packages by absolute path. It runs only
on a machine with that Python at that path; elsewhere ``fmi2Instantiate`` says so.
"""
from __future__ import annotations

import ast
import atexit
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, Iterable, List, Optional, Sequence, Set, Tuple
from .declaration import cfg_text, read_declaration
from .reproducible import adapter_root, adapter_summary, finish_fmu

#: Third-party packages an FMU imports from the build machine instead of bundling them.
EXTERNAL = frozenset({"casadi"})
#: Bundle format; part of every package hash.
FORMAT = "npc-fmu-runtime-1"
#: Fixed zip timestamp (reproducible archives).
ZIP_DATE = (1980, 1, 1, 0, 0, 0)
#: Folders and suffixes of a third-party package that an FMU never loads.
PRUNE_DIRS = frozenset({"tests", "__pycache__", "include", "f2py", "_pyinstaller", "distutils",
                        "testing", "doc", "docs", "typing"})
PRUNE_SUFFIXES = (".pyi", ".pyc", ".h", ".c", ".pxd", ".pyx", ".cpp", ".a", ".f", ".f90")
#: The pythonfmu modules an FMU runs on (its builder and CLI are build-time only).
PYTHONFMU_RUNTIME = ("_version", "default_experiment", "enums", "fmi2slave", "logmsg",
                     "variables")
#: Communication steps of the tracing run (the issue's C-host run: 50 steps of 1 ms).
TRACE_STEPS, TRACE_DT = 50, 1e-3

EXPORT_DIR = adapter_root() / "fmu_src" / "export"  # the repository's, or the wheel's
#: The FMI 2.0 glue (every FMI rule, shared with the native twins) and its headers.
GLUE_DIR = adapter_root() / "native" / "src"
FMI_HEADERS = adapter_root() / "native" / "include"
#: Force-included into the export library and the launcher: they need no symbol version
#: above GLIBC_2.17, so that on an older machine the FMU loads and says what it needs.
GLIBC_HEADERS = (adapter_root() / "native" / "platform" / "glibc_2_17.h",
                 EXPORT_DIR / "glibc_2_17_dl.h")
#: The export library's sources in ``fmu_src/export`` beside the glue's ``fmi2.c``.
EXPORT_SOURCES = ("python_model.c", "python_bridge.c", "out_of_process.c")
#: The launcher of the out-of-process mode (``binaries/linux64/npc_fmu_child``) and its
#: sources: the in-process bridge behind the protocol of ``oop_protocol.h``.
CHILD_LAUNCHER = "npc_fmu_child"
CHILD_SOURCES = ("child_main.c", "python_bridge.c")


class BundleError(RuntimeError):
    """The FMU cannot be bundled; the message says what and why."""


# ----------------------------------------------------------------------- the Python
@dataclass(frozen=True)
class BuildPython:
    """The interpreter the FMUs are built for (the one running the build)."""

    version: str
    soabi: str
    abiflags: str
    libpython: Path
    prefix: Path
    stdlib: Path
    dynload: Path
    site: Tuple[Path, ...]
    include: Path

    @classmethod
    def current(cls) -> "BuildPython":
        # Debian's python3 is linked statically but ships the same build as a shared
        # library (package libpython3.X): what matters is that the file exists.
        libpython = Path(sysconfig.get_config_var("LIBDIR") or "/") / \
            (sysconfig.get_config_var("INSTSONAME") or "libpython-not-configured")
        if not libpython.is_file():
            raise BundleError(
                f"this Python has no shared libpython ({libpython} does not exist): an FMU "
                f"cannot embed it; build with a Python that has one (pyenv: "
                f"PYTHON_CONFIGURE_OPTS=--enable-shared; Debian: apt-get install "
                f"libpython{sys.version_info[0]}.{sys.version_info[1]})")
        paths = sysconfig.get_paths()
        site: List[Path] = []
        for key in ("purelib", "platlib"):
            if Path(paths[key]) not in site:
                site.append(Path(paths[key]))
        stdlib = Path(paths["stdlib"])
        return cls(version="%d.%d" % sys.version_info[:2],
                   soabi=sysconfig.get_config_var("SOABI") or "", abiflags=sys.abiflags,
                   libpython=libpython.resolve(), prefix=Path(sys.base_prefix),
                   stdlib=stdlib, dynload=Path(sysconfig.get_config_var("DESTSHARED")),
                   site=tuple(site), include=Path(paths["include"]))


def _tool(name: str) -> str:
    found = shutil.which(name)
    if found is None:
        raise BundleError(f"{name} not found: the FMU build needs gcc and binutils (strip) "
                          f"from the system (Debian: apt-get install gcc binutils)")
    return found


def _compile(sources: Sequence[Path], out: Path, python: BuildPython, glue: Path,
             shared: bool) -> Path:
    out.parent.mkdir(parents=True, exist_ok=True)
    forced = [arg for header in GLIBC_HEADERS for arg in ("-include", str(header))]
    subprocess.run(
        [_tool("gcc"), *(["-shared", "-fPIC"] if shared else []), "-O2", "-std=c11", "-Wall",
         "-Wextra", "-Werror", "-Wno-format-truncation", "-fvisibility=hidden", *forced,
         f"-I{python.include}", f"-I{glue}", f"-I{FMI_HEADERS}", *map(str, sources),
         "-o", str(out), "-Wl,--no-as-needed", "-l:libdl.so.2", "-lm", "-Wl,--no-undefined",
         *(["-Wl,-Bsymbolic"] if shared else []), "-Wl,--build-id=none"],
        check=True)
    return out


def compile_export_library(out: Path, python: Optional[BuildPython] = None,
                           glue: Path = GLUE_DIR, bridge: Path = EXPORT_DIR) -> Path:
    """Compile the export library into ``out`` (a shared library), and the launcher of
    the out-of-process mode beside it (``out.parent / CHILD_LAUNCHER``).

    The library is the FMI 2.0 glue ``native/src/fmi2.c`` (the one the native twins
    compile) over the Python FMUs' model interface ``fmu_src/export/python_model.c``: the
    bridge ``python_bridge.c`` in process, or ``out_of_process.c`` forwarding each call to
    the launcher (``child_main.c`` over the same bridge) where the host's interpreter
    cannot run the FMU. ``--no-undefined`` proves that neither references a libpython
    symbol: they load in any host and report a missing Python themselves. Both need no
    glibc symbol above 2.17 (:data:`GLIBC_HEADERS`). ``glue`` and ``bridge`` name other
    source folders (a test builds from a changed copy).
    """
    python = python or BuildPython.current()
    launcher = out.parent / CHILD_LAUNCHER
    key = _export_key(python, Path(glue), Path(bridge))
    if key in _EXPORT_BUILT:  # the same sources, headers, compiler and flags: the same bytes
        out.parent.mkdir(parents=True, exist_ok=True)
        for path, data in zip((out, launcher), _EXPORT_BUILT[key]):
            path.write_bytes(data)
            path.chmod(0o755)
        return out
    _compile([Path(glue) / "fmi2.c", *(Path(bridge) / s for s in EXPORT_SOURCES)], out,
             python, Path(glue), shared=True)
    _compile([Path(bridge) / s for s in CHILD_SOURCES], launcher, python,
             Path(glue), shared=False)
    _EXPORT_BUILT[key] = (out.read_bytes(), launcher.read_bytes())
    return out


#: The export library and launcher compiled by this process, by :func:`_export_key`:
#: every Python FMU of a build compiles the same two binaries (their model is read from
#: ``declaration.cfg`` at run time), 2 s of gcc each time.
_EXPORT_BUILT: Dict[str, Tuple[bytes, bytes]] = {}


def _export_key(python: BuildPython, glue: Path, bridge: Path) -> str:
    """SHA-256 of what the export library's bytes depend on: every file of the source
    and header folders ``_compile`` reads from, the forced glibc headers, the Python
    headers' folder and version, and gcc's version."""
    h = hashlib.sha256()
    folders = (glue, bridge, FMI_HEADERS, *(p.parent for p in GLIBC_HEADERS))
    for folder in sorted(set(folders)):
        for path in sorted(p for p in folder.rglob("*") if p.is_file()):
            h.update(f"{path}\0{path.stat().st_size}\0".encode())
            h.update(path.read_bytes())
    gcc = subprocess.run([_tool("gcc"), "--version"], capture_output=True, text=True).stdout
    h.update(f"{python.include}\0{python.version}\0{gcc}".encode())
    return h.hexdigest()


#: A symbol version of glibc as ``objdump -T`` prints it: ``(GLIBC_2.35)``.
_GLIBC_VERSION = re.compile(r"\(GLIBC_(\d+)\.(\d+)(?:\.\d+)?\)")


def glibc_floor(binaries: Iterable[Path]) -> Tuple[Tuple[int, int], Optional[Path]]:
    """The oldest glibc every one of ``binaries`` runs on, and the binary that needs it.

    Read from the symbol versions the binaries reference (``objdump -T``); ``(2, 2)`` and
    ``None`` if none references a versioned glibc symbol.
    """
    floor: Tuple[int, int] = (2, 2)
    needs: Optional[Path] = None
    for binary in sorted(binaries):
        out = subprocess.run([_tool("objdump"), "-T", str(binary)], capture_output=True,
                             text=True, check=True).stdout
        for major, minor in _GLIBC_VERSION.findall(out):
            if (int(major), int(minor)) > floor:
                floor, needs = (int(major), int(minor)), binary
    return floor, needs


# ------------------------------------------------------------------ the FMU's code
@dataclass
class Sources:
    """The Python files of one FMU: top-level modules and the core package."""

    adapter: Path                 # the adapter script (its stem is the slave module)
    support: Tuple[Path, ...]     # top-level modules it imports (glue, base adapters)
    core: Path                    # the taylor_npc package folder
    files: Dict[str, Path] = field(default_factory=dict)  # bundle-relative path -> file
    stdlib: Set[str] = field(default_factory=set)      # static stdlib imports
    third_party: Set[str] = field(default_factory=set)


def _imports(tree: ast.AST) -> Iterable[Tuple[int, str, Tuple[str, ...]]]:
    """(level, module, names) of every import in ``tree``, at any depth."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield 0, alias.name, ()
        elif isinstance(node, ast.ImportFrom):
            yield node.level, node.module or "", tuple(a.name for a in node.names)


_IMPORTS_CACHE: Dict[Tuple[str, int, int], Tuple[Tuple[int, str, Tuple[str, ...]], ...]] = {}


def _file_imports(path: Path) -> Tuple[Tuple[int, str, Tuple[str, ...]], ...]:
    """:func:`_imports` of the file ``path``, parsed once per content (by size and
    modification time): the build cache's keys walk the same files for every FMU."""
    st = path.stat()
    key = (str(path), st.st_mtime_ns, st.st_size)
    if key not in _IMPORTS_CACHE:
        _IMPORTS_CACHE[key] = tuple(_imports(ast.parse(path.read_text(encoding="utf-8"),
                                                       str(path))))
    return _IMPORTS_CACHE[key]


def collect_sources(adapter: Path, support: Sequence[Path], core: Path,
                    modules: Sequence[str] = ()) -> Sources:
    """The static import closure of ``adapter`` within the bundle.

    Every module of ``core`` reachable from the adapter through any import (also one
    inside a function) is bundled, so that no code path can miss a file; ``pythonfmu``
    contributes its runtime modules. This is the project's one import walker: the
    bundle, :func:`taylor_npc.fmi.build.package_modules` and the build cache's key
    (:func:`taylor_npc.fmi.build.fmu_key`) all read their module sets from it.

    Parameters
    ----------
    adapter : pathlib.Path
        The adapter script (a top-level module).
    support : sequence of pathlib.Path
        Other top-level modules it imports (the glue, a base adapter).
    core : pathlib.Path
        The ``taylor_npc`` package folder.
    modules : sequence of str
        Dotted names of ``core`` modules to walk from as well (the build code, whose
        closure the cache key covers); empty for a bundle.

    Returns
    -------
    Sources
        ``files`` maps each file's bundle-relative path to the file.
    """
    src = Sources(Path(adapter), tuple(map(Path, support)), Path(core))
    tops = {p.stem: p for p in (src.adapter, *src.support)}
    core_name = src.core.name
    pending: List[Tuple[str, Path]] = [(f"{name}.py", path) for name, path in tops.items()]
    seen: Set[str] = set()

    def add_core_module(dotted: str) -> bool:
        parts = dotted.split(".")
        base = src.core.parent.joinpath(*parts)
        found = False
        for i in range(1, len(parts) + 1):  # the packages on the way
            init = src.core.parent.joinpath(*parts[:i], "__init__.py")
            if init.is_file():
                pending.append(("/".join(parts[:i]) + "/__init__.py", init))
        if base.with_suffix(".py").is_file():
            pending.append(("/".join(parts) + ".py", base.with_suffix(".py")))
            found = True
        elif (base / "__init__.py").is_file():
            found = True
        return found

    for dotted in modules:
        if not add_core_module(dotted):
            raise BundleError(f"{dotted}: no such module in {src.core}")
    while pending:
        rel, path = pending.pop()
        if rel in seen:
            continue
        seen.add(rel)
        src.files[rel] = path
        package = rel.rsplit("/", 1)[0].replace("/", ".") if "/" in rel else ""
        if rel.endswith("/__init__.py"):
            package = rel[: -len("/__init__.py")].replace("/", ".")
        for level, module, names in _file_imports(path):
            if level:
                base = package.split(".") if package else []
                base = base[: len(base) - (level - 1)] if level > 1 else base
                dotted = ".".join(base + ([module] if module else []))
            else:
                dotted = module
            top = dotted.split(".")[0]
            if top == core_name:
                add_core_module(dotted)
                for name in names:
                    add_core_module(f"{dotted}.{name}")
            elif top in tops or top == "pythonfmu" or top == "__future__" or not top:
                continue
            elif top in sys.stdlib_module_names:
                src.stdlib.add(top)
            else:
                src.third_party.add(top)
    return src


def importable_without_externals(src: Sources) -> List[str]:
    """Bundled modules (dotted, package-relative) whose import needs no :data:`EXTERNAL`
    package: imported eagerly at instantiate even when the traced run did not need
    them, so that no import ever reads the extracted folder later.

    A module needs one if a module-level import (not one inside a function) names an
    external package, or a bundled module that needs one.
    """
    def dotted(rel: str) -> str:
        rel = rel[: -len("/__init__.py")] if rel.endswith("/__init__.py") else rel[: -3]
        return rel.replace("/", ".")

    deps: Dict[str, Set[str]] = {}
    external: Set[str] = set()
    names = {dotted(rel) for rel in src.files}
    for rel, path in src.files.items():
        name = dotted(rel)
        package = name if rel.endswith("/__init__.py") else name.rpartition(".")[0]
        deps[name] = set()
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            for sub in ast.walk(node):
                if isinstance(sub, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                    break  # a function body: not run at import
                if isinstance(sub, ast.Import):
                    targets = [a.name for a in sub.names]
                elif isinstance(sub, ast.ImportFrom):
                    base = package.split(".") if package else []
                    if sub.level > 1:
                        base = base[: len(base) - (sub.level - 1)]
                    mod = ".".join((base if sub.level else []) + ([sub.module] if sub.module else []))
                    targets = [mod] + [f"{mod}.{a.name}" for a in sub.names]
                else:
                    continue
                for target in targets:
                    if target.split(".")[0] in EXTERNAL:
                        external.add(name)
                    elif target in names:
                        deps[name].add(target)
    changed = True
    while changed:
        changed = False
        for name, needs in deps.items():
            if name not in external and needs & external:
                external.add(name)
                changed = True
    return sorted(names - external)


def _rewrite_imports(text: str, package: str, tops: Set[str], where: str) -> str:
    """Rewrite absolute imports of the bundle's top-level modules into ``package``."""
    tree = ast.parse(text, where)
    lines = text.splitlines(keepends=True)
    edits = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module \
                and node.module.split(".")[0] in tops:
            edits.append((node, "from"))
        elif isinstance(node, ast.Import) and any(a.name.split(".")[0] in tops for a in node.names):
            if len(node.names) != 1 or "." in node.names[0].name:
                raise BundleError(f"{where}:{node.lineno}: write 'import X' of a bundled "
                                  f"module on its own line, without submodules")
            edits.append((node, "import"))
    for node, kind in sorted(edits, key=lambda e: (e[0].lineno, e[0].col_offset), reverse=True):
        line = lines[node.lineno - 1]
        head, tail = line[: node.col_offset], line[node.col_offset:]
        if kind == "from":
            new, n = re.subn(r"^from\s+" + re.escape(node.module) + r"\b",
                             f"from {package}.{node.module}", tail, count=1)
        else:
            alias = node.names[0]
            new, n = re.subn(r"^import\s+" + re.escape(alias.name) + r"\b",
                             f"from {package} import {alias.name}", tail, count=1)
        if n != 1:
            raise BundleError(f"{where}:{node.lineno}: cannot rewrite this import")
        lines[node.lineno - 1] = head + new
    return "".join(lines)


PYTHONFMU_INIT = '''"""pythonfmu's run-time classes for this FMU (its builder is not bundled)."""
from ._version import __version__
from .default_experiment import DefaultExperiment
from .enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Type, Fmi2Variability
from .fmi2slave import Fmi2Slave
from .variables import Boolean, Integer, Real, String
'''


def stage_package(src: Sources, resources: Path) -> str:
    """Write the FMU's package into ``resources``; return its name.

    The name is ``npc_fmu_`` plus 16 hex digits of the SHA-256 of the bundle format and
    of every bundled file's path and content: equal code, equal name; any change to any
    file (a constant in the core), another name.
    """
    import pythonfmu

    pfmu = Path(pythonfmu.__file__).parent
    files = dict(src.files)
    for name in PYTHONFMU_RUNTIME:
        files[f"pythonfmu/{name}.py"] = pfmu / f"{name}.py"
    digest = hashlib.sha256(FORMAT.encode())
    contents = {}
    for rel in sorted(files):
        data = files[rel].read_bytes()
        contents[rel] = data
        digest.update(rel.encode() + b"\0" + data + b"\0")
    contents["pythonfmu/__init__.py"] = PYTHONFMU_INIT.encode()
    digest.update(PYTHONFMU_INIT.encode())
    package = "npc_fmu_" + digest.hexdigest()[:16]
    tops = {p.stem for p in (src.adapter, *src.support)} | {src.core.name, "pythonfmu"}
    root = resources / package
    root.mkdir(parents=True)
    (root / "__init__.py").write_text(
        f'"""The Python code of one taylor-npc FMU ({src.adapter.stem}); the name is its '
        f'content hash."""\n', encoding="utf-8")
    for rel, data in sorted(contents.items()):
        text = _rewrite_imports(data.decode("utf-8"), package, tops, str(files.get(rel, rel)))
        out = root / rel
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text, encoding="utf-8")
    _compile_tree(root)
    return package


def _compile_tree(root: Path) -> None:
    """Unchecked-hash .pyc beside every .py (in __pycache__): nothing to compile or write
    at instantiate, and the same bytes on every build.

    Compiled in a fresh interpreter: marshal marks an object as shared (FLAG_REF) by its
    reference count, so the same source compiled in a process that already holds some of
    its constants (a second build in one process) gives other .pyc bytes.
    """
    code = ("import py_compile, sys\nfrom pathlib import Path\nroot = Path(sys.argv[1])\n"
            "for py in sorted(root.rglob('*.py')):\n"
            "    py_compile.compile(str(py), dfile=str(py.relative_to(root.parent)), "
            "doraise=True, invalidation_mode=py_compile.PycInvalidationMode.UNCHECKED_HASH)\n")
    _run_fresh(code, str(root))


def _run_fresh(code: str, *args: str) -> None:
    """Run ``code`` in a fresh isolated interpreter; its failure is an ``OSError`` (or a
    ``RuntimeError``) carrying its last line, e.g. "No space left on device", not a
    traceback on the builder's stderr."""
    res = subprocess.run([sys.executable, "-I", "-c", code, *args],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if res.returncode:
        last = (res.stderr.strip().splitlines() or [f"exit status {res.returncode}"])[-1]
        if last.startswith("OSError: [Errno "):
            number, _, message = last[len("OSError: [Errno "):].partition("] ")
            raise OSError(int(number), message) if number.isdigit() else OSError(last)
        raise RuntimeError(f"compiling the bundled .pyc failed: {last}")


# ---------------------------------------------------------------------- the trace
TRACE_DRIVER = r'''
import json, sys
sys.path[:] = json.loads(sys.argv[1])
resources, boot = sys.argv[2], sys.argv[3]
ns = {"__name__": "npc_fmu_boot"}
exec(compile(open(boot, encoding="utf-8").read(), boot, "exec"), ns)
slave = ns["make_slave"]("trace", resources, False, True, sys.version)
from collections import OrderedDict
reals = [vr for vr, v in slave.vars.items() if type(v).__name__ in ("Real", "UnitReal")]
bools = [vr for vr, v in slave.vars.items() if type(v).__name__ == "Boolean"]
slave.setup_experiment(0.0, None, None)
slave.enter_initialization_mode()
slave.get_real(reals)
slave.exit_initialization_mode()
for k in range(int(sys.argv[4])):
    slave.get_real(reals)
    slave.get_boolean(bools)
    if not slave.do_step(k * float(sys.argv[5]), float(sys.argv[5])):
        raise SystemExit("the traced step %d was discarded: %s" % (k, slave.log_queue))
state = slave._get_fmu_state()
slave._set_fmu_state(slave._fmu_state_from_bytes(slave._fmu_state_to_bytes(state)))
slave.terminate()
errors = [m.msg for m in slave.log_queue if int(m.status) >= 3]
if errors:
    raise SystemExit("the traced run logged errors: %s" % errors)
print(json.dumps({name: getattr(m, "__file__", None) for name, m in list(sys.modules.items())}))
'''


def trace_modules(resources: Path, python: BuildPython, sys_path: Sequence[str]) -> Dict[str, Optional[str]]:
    """Run the staged FMU in an isolated subprocess of the build Python; return
    ``sys.modules`` (name -> file) after its run."""
    proc = subprocess.run(
        [sys.executable, "-I", "-S", "-c", TRACE_DRIVER, json.dumps(list(sys_path)),
         str(resources), str(resources / "npc_fmu" / "boot.py"), str(TRACE_STEPS),
         repr(TRACE_DT)],
        capture_output=True, text=True, env={"PATH": "/usr/bin:/bin"}, cwd="/")
    if proc.returncode != 0:
        raise BundleError(f"the tracing run of the FMU failed:\n{proc.stderr}{proc.stdout}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


# ----------------------------------------------------------------------- bundling
def _under(path: Optional[str], folder: Path) -> bool:
    return path is not None and os.path.abspath(path).startswith(str(folder) + os.sep)


@dataclass
class Runtime:
    """What :func:`bundle_python` put into ``resources/python``."""

    stdlib: List[str]
    dynload: List[str]
    third_party: List[str]
    imports: List[str]
    libraries: List[Path] = field(default_factory=list)  # non-glibc libraries they need


#: Libraries a Linux x86-64 machine is expected to have: glibc's and the rest of the
#: manylinux policy's list that numpy's own wheels rely on (libz, libstdc++, libgcc_s);
#: anything else an extension module needs (libffi for _ctypes, libuuid) is bundled.
#: libstdc++ in particular must come from the system: a second, older copy in a C++ host
#: would break it.
SYSTEM_LIBRARIES = ("libc.so", "libm.so", "libpthread.so", "libdl.so", "librt.so",
                    "libutil.so", "ld-linux", "linux-vdso", "libcrypt.so", "libz.so",
                    "libstdc++.so", "libgcc_s.so")


def needed_libraries(binary: Path) -> List[Path]:
    """The shared libraries ``binary`` loads that are not glibc's (resolved by ldd)."""
    out = subprocess.run(["ldd", str(binary)], capture_output=True, text=True,
                         env={"PATH": "/usr/bin:/bin"}).stdout
    found = []
    for line in out.splitlines():
        parts = line.split("=>")
        if len(parts) != 2 or not parts[1].strip().startswith("/"):
            continue
        name, path = parts[0].strip(), Path(parts[1].split("(")[0].strip())
        if not name.startswith(SYSTEM_LIBRARIES):
            found.append(path)
    return found


def bundle_python(modules: Dict[str, Optional[str]], src: Sources, python: BuildPython,
                  resources: Path) -> Runtime:
    """Copy the standard library, extension modules and packages the FMU loads."""
    out = resources / "python"
    lib = out / "lib"
    dyn = lib / f"python{python.version}" / "lib-dynload"
    site = out / "site-packages"
    dyn.mkdir(parents=True)
    site.mkdir(parents=True)
    stdlib_files: Dict[str, Path] = {}
    dynload: List[str] = []
    third: Set[str] = set()
    imports: List[str] = []

    def add_stdlib(name: str, file: Path) -> None:
        rel = file.relative_to(python.stdlib)
        stdlib_files[str(rel.with_suffix(".pyc"))] = file

    libraries: Dict[str, Path] = {}
    for name, file in sorted(modules.items()):
        if _under(file, python.dynload):
            shutil.copy2(file, dyn / Path(file).name)
            dynload.append(Path(file).name)
            imports.append(name)
            for needed in needed_libraries(Path(file)):  # libffi for _ctypes, libuuid, ...
                libraries.setdefault(needed.name, needed)
        elif any(_under(file, s) for s in python.site):
            top = name.split(".")[0]
            third.add(top)
            imports.append(name)
        elif _under(file, python.stdlib) and file.endswith(".py"):
            add_stdlib(name, Path(file))
            imports.append(name)
    for top in sorted(src.stdlib):  # static imports, e.g. on a path the trace missed
        spec_file = _stdlib_file(top, python)
        if spec_file is not None and spec_file.suffix == ".py":
            if spec_file.name == "__init__.py":
                for f in sorted(spec_file.parent.rglob("*.py")):
                    if not {"test", "tests", "idle_test"} & set(f.parts):
                        add_stdlib("", f)
            else:
                add_stdlib(top, spec_file)
    for f in sorted((python.stdlib / "encodings").rglob("*.py")):
        add_stdlib("", f)
    for top in sorted(third - EXTERNAL):
        _copy_package(top, python, site)
    for folder in python.site:  # e.g. libz for numpy's _multiarray_umath
        for top in sorted(third - EXTERNAL):
            for ext in sorted((folder / top).rglob("*.so")) if (folder / top).is_dir() else ():
                if not (site / ext.relative_to(folder)).is_file():
                    continue  # pruned
                for needed in needed_libraries(ext):
                    if not any(_under(str(needed), s) for s in python.site):
                        libraries.setdefault(needed.name, needed)
    # Third-party packages are never imported eagerly by name beyond their top level:
    # their submodules load themselves when the top level is imported.
    imports = [n for n in imports if n.split(".")[0] not in EXTERNAL
               and (n.split(".")[0] not in third or "." not in n)]
    zpath = lib / f"python{python.version.replace('.', '')}.zip"
    # Stored, not deflated: zipimport needs zlib to inflate, and zlib may itself be an
    # extension module in lib-dynload (pyenv builds); the FMU's zip compresses it anyway.
    pycs = _pyc_batch({rel: (stdlib_files[rel], str(Path("<stdlib>") / rel))
                       for rel in stdlib_files})
    with zipfile.ZipFile(zpath, "w", zipfile.ZIP_STORED) as zf:
        for rel in sorted(stdlib_files):
            data = pycs[rel]
            info = zipfile.ZipInfo(rel, ZIP_DATE)
            info.compress_type = zipfile.ZIP_STORED
            zf.writestr(info, data)
    return Runtime(stdlib=sorted(stdlib_files), dynload=sorted(dynload),
                   third_party=sorted(third), imports=imports,
                   libraries=[libraries[k] for k in sorted(libraries)])


def _stdlib_file(top: str, python: BuildPython) -> Optional[Path]:
    for candidate in (python.stdlib / f"{top}.py", python.stdlib / top / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


_PYC_BATCH = r'''
import json, py_compile, sys
for source, cfile, dfile in json.load(open(sys.argv[1], encoding="utf-8")):
    py_compile.compile(source, cfile=cfile, dfile=dfile, doraise=True,
                       invalidation_mode=py_compile.PycInvalidationMode.UNCHECKED_HASH)
'''


def _pyc_batch(sources: Dict[str, Tuple[Path, str]]) -> Dict[str, bytes]:
    """Unchecked-hash .pyc bytes of each ``rel: (source, dfile)``, compiled in one fresh
    interpreter in sorted order, as :func:`_compile_tree` does and for its reason: a
    .pyc compiled in the building process depends on what that process ran before (a
    test worker's history, the FMUs built before it), so that a rebuild of the same
    sources could differ from the cached FMU."""
    with tempfile.TemporaryDirectory(prefix="npc_pyc_") as tmp:
        jobs = [(str(src), str(Path(tmp) / f"{i}.pyc"), dfile)
                for i, (src, dfile) in enumerate(sources[rel] for rel in sorted(sources))]
        (Path(tmp) / "jobs.json").write_text(json.dumps(jobs), encoding="utf-8")
        _run_fresh(_PYC_BATCH, str(Path(tmp) / "jobs.json"))
        return {rel: Path(job[1]).read_bytes() for rel, job in zip(sorted(sources), jobs)}


_PACKAGE_CACHE: Dict[Tuple[str, str], Path] = {}


def _copy_package(top: str, python: BuildPython, site: Path) -> None:
    """Copy site-packages' ``top`` (and ``top.libs``), pruned, with unchecked .pyc."""
    for folder in python.site:
        files = sorted(folder.glob(f"{top}.*")) if not (folder / top).is_dir() else []
        files = [f for f in files if f.suffix in (".py", ".so")]
        if (folder / top).is_dir() or files:
            break
    else:
        raise BundleError(f"the FMU imports {top}, which is neither a package nor a module "
                          f"in {', '.join(map(str, python.site))}")
    for f in files:  # a top-level module (e.g. scipy's _cyutility extension)
        shutil.copy2(f, site / f.name)
    if not (folder / top).is_dir():
        return
    key = (str(folder), top)
    staged = _PACKAGE_CACHE.get(key)
    if staged is None or not staged.is_dir():
        staged = Path(tempfile.mkdtemp(prefix=f"npc_pkg_{top}_"))
        # kept for the process's later builds (the copy and its .pyc take seconds), and
        # removed with it: numpy's is 50 MB of the temporary folder
        atexit.register(shutil.rmtree, staged, ignore_errors=True)
        for name in (top, f"{top}.libs"):
            if (folder / name).is_dir():
                shutil.copytree(folder / name, staged / name, ignore=_prune)
        _compile_tree(staged / top)
        _PACKAGE_CACHE[key] = staged
    for child in staged.iterdir():
        shutil.copytree(child, site / child.name)


def _prune(directory: str, names: List[str]) -> List[str]:
    return [n for n in names
            if (n in PRUNE_DIRS and os.path.isdir(os.path.join(directory, n)))
            or n.endswith(PRUNE_SUFFIXES)]


def _write_config(resources: Path, entries: List[Tuple[str, str]]) -> None:
    text = "# taylor-npc FMU runtime (taylor_npc.fmi.runtime); read by python_bridge.c and boot.py\n"
    text += "".join(f"{k}={v}\n" for k, v in entries)
    (resources / "npc_fmu" / "runtime.cfg").write_text(text, encoding="utf-8")


def package_fmu(stock: Path, target: Path, adapter: Path, support: Sequence[Path], core: Path,
                export_library: Path, light: bool = False,
                python: Optional[BuildPython] = None) -> Dict[str, object]:
    """Turn pythonfmu's FMU ``stock`` into the product's FMU ``target``.

    Parameters
    ----------
    stock : pathlib.Path
        The FMU written by ``pythonfmu.FmuBuilder.build_FMU`` (its model description and
        documentation are kept; its binaries and resources are replaced).
    target : pathlib.Path
        The FMU to write.
    adapter, support, core : pathlib.Path
        The adapter script, the top-level modules it imports, the ``taylor_npc`` folder.
    export_library : pathlib.Path
        The compiled export library (:func:`compile_export_library`).
    light : bool
        Carry no Python (see the module docstring).

    Returns
    -------
    dict
        What was bundled (package name, module counts, third-party packages).
    """
    python = python or BuildPython.current()
    src = collect_sources(adapter, support, core)
    model_identifier = Path(stock).stem
    with tempfile.TemporaryDirectory(prefix="npc_bundle_") as tmp:
        tmp = Path(tmp)
        resources = tmp / "resources"
        (resources / "npc_fmu").mkdir(parents=True)
        shutil.copy2(EXPORT_DIR / "boot.py", resources / "npc_fmu" / "boot.py")
        with zipfile.ZipFile(stock) as zf:
            description = zf.read("modelDescription.xml")
        (resources / "npc_fmu" / "declaration.cfg").write_text(
            cfg_text(read_declaration(description)), encoding="utf-8")
        package = stage_package(src, resources)
        head = [("format", FORMAT), ("python", python.version), ("soabi", python.soabi),
                ("abiflags", python.abiflags), ("package", package),
                ("slave_module", src.adapter.stem), ("class", _slave_class(src.adapter))]
        build_paths = [str(python.stdlib), str(python.dynload), *map(str, python.site)]
        light_cfg = head + [
            ("mode", "light"), ("libpython", str(python.libpython)),
            ("home", str(python.prefix)),
            ("hint", f"This is a light FMU: it runs only where Python {python.version} is "
                     f"installed at {python.prefix} with the packages of "
                     f"{python.site[0]}; build the self-contained FMU (without --light) "
                     f"to run it anywhere."),
            *[("path", p) for p in build_paths]]
        _write_config(resources, light_cfg)
        modules = trace_modules(resources, python, build_paths)
        traced = {n[len(package) + 1:] for n in modules if n.startswith(package + ".")}
        pkg_modules = sorted(traced | set(importable_without_externals(src)))
        external = sorted({n.split(".")[0] for n, f in modules.items()
                           if any(_under(f, s) for s in python.site)} & EXTERNAL)
        ext_entries = [("external", f"{name}:{_site_of(name, python)}") for name in external]
        if light:
            imports = sorted(n for n, f in modules.items()
                             if n != "__main__" and f and not n.startswith(package)
                             and (_under(f, python.stdlib) or "." not in n))
            third = sorted({n.split(".")[0] for n, f in modules.items()
                            if any(_under(f, s) for s in python.site)} - EXTERNAL)
            cfg = light_cfg + [("third_party", ",".join(third))]
            info = {"third_party": third, "stdlib": 0, "dynload": 0}
        else:
            runtime = bundle_python(modules, src, python, resources)
            libname = python.libpython.name
            imports = sorted(set(runtime.imports))
            cfg = head + [
                ("mode", "bundled"), ("libpython", f"../binaries/linux64/{libname}"),
                ("home", "python"),
                ("hint", "The FMU's binaries folder is incomplete: extract the whole FMU "
                         "again."),
                *[("path", p) for p in (
                    f"python/lib/python{python.version.replace('.', '')}.zip",
                    f"python/lib/python{python.version}/lib-dynload", "python/site-packages")
                  if (resources / p).is_file() or any((resources / p).iterdir())],
                ("third_party", ",".join(sorted(set(runtime.third_party) - EXTERNAL))),
                *[("preload", f"../binaries/linux64/{lib.name}") for lib in runtime.libraries]]
            info = {"third_party": runtime.third_party, "stdlib": len(runtime.stdlib),
                    "dynload": len(runtime.dynload),
                    "libraries": [lib.name for lib in runtime.libraries]}
        binaries = tmp / "binaries" / "linux64"
        binaries.mkdir(parents=True)
        shutil.copy2(export_library, binaries / f"{model_identifier}.so")
        launcher = Path(export_library).with_name(CHILD_LAUNCHER)
        if not launcher.is_file():  # an export library compiled without its launcher
            compile_export_library(Path(tmp) / "export" / "npc_export.so", python)
            launcher = Path(tmp) / "export" / CHILD_LAUNCHER
        shutil.copy2(launcher, binaries / CHILD_LAUNCHER)
        if not light:
            lib = binaries / python.libpython.name
            shutil.copy2(python.libpython, lib)
            subprocess.run([_tool("strip"), "--strip-unneeded", str(lib)], check=True)
            for dependency in runtime.libraries:
                shutil.copy2(dependency.resolve(), binaries / dependency.name)
            # The oldest glibc the FMU's own Python runs on: fmi2Instantiate checks it
            # before it loads any of these (python_model.c).
            floor, needs = glibc_floor([*binaries.iterdir(),
                                        *(resources / "python").rglob("*.so*")])
            cfg += [("glibc", "%d.%d" % floor)]
            cfg += [("glibc_from", str(needs.relative_to(tmp)))] if needs else []
            info["glibc"] = "%d.%d" % floor
        cfg += ext_entries + [("module", m) for m in pkg_modules] + [("import", m) for m in imports]
        _write_config(resources, cfg)
        _write_zip(stock, target, tmp, adapter_summary(adapter))
    info.update(package=package, modules=len(pkg_modules), external=external, light=light,
                size=target.stat().st_size)
    return info


def _site_of(name: str, python: BuildPython) -> str:
    for folder in python.site:
        if (folder / name).exists():
            return str(folder)
    return str(python.site[0])


def _slave_class(adapter: Path) -> str:
    """The adapter's slave class: the class named like the file (pythonfmu's model name)."""
    tree = ast.parse(adapter.read_text(encoding="utf-8"))
    names = [n.name for n in tree.body if isinstance(n, ast.ClassDef)]
    if adapter.stem not in names:
        raise BundleError(f"{adapter}: no class {adapter.stem} (the model identifier)")
    return adapter.stem


def _write_zip(stock: Path, target: Path, tree: Path, summary: str = "") -> None:
    """The FMU: the stock FMU's model description, plus ``tree``, written reproducibly
    with its generated documentation (:func:`taylor_npc.fmi.reproducible.finish_fmu`)."""
    entries: Dict[str, bytes] = {}
    with zipfile.ZipFile(stock) as zf:
        for info in zf.infolist():
            if not info.filename.startswith(("binaries/", "resources/")) and not info.is_dir():
                entries[info.filename] = zf.read(info)
    for path in sorted(tree.rglob("*")):
        if path.is_file():
            entries[str(path.relative_to(tree))] = path.read_bytes()
    finish_fmu(entries, target, summary)
