"""Build every taylor-npc FMU into ``build/fmus/`` with pythonfmu.

Usage::

    taylor-npc build-fmus [NAME ...] [--dest DIR] [--light]
    python build_fmu.py [NAME ...] [--dest DIR] [--light]   # in a source checkout

(``build_fmu.py`` at the top of the repository is a thin script over this module.) The
adapters are ``fmu_src/`` and ``plants/`` of the repository; a wheel carries the same
files as package data under ``taylor_npc/fmi/adapters/`` (``setup.py`` maps them), so an
installed package builds the same FMUs. Builds are byte-reproducible
(:mod:`taylor_npc.fmi.reproducible`), and every FMU carries a
``documentation/index.html`` generated from its declaration
(:mod:`taylor_npc.fmi.documentation`).

Each FMU is a pythonfmu co-simulation FMU whose ``resources/`` carry the adapter, the
shared FMI glue (``fmu_src/npc_fmu_adapter.py``), the bootstrap and a copy of the
``taylor_npc`` core. After pythonfmu has written the FMU, the build fixes what a stock
pythonfmu FMU gets wrong for hosts that are not Python:

1. ``binaries/linux64/<id>.so`` is not linked against libpython (``undefined symbol:
   _Py_NoneStruct`` in a C host). patchelf adds ``libpython3.X.so`` as a needed library
   with an rpath to its directory, plus ``libnpc_pyglobal.so`` (compiled here from
   ``fmu_src/native/npc_pyglobal.c``), which promotes libpython to the global symbol
   scope so that the interpreter's own extension modules load under ``RTLD_LOCAL``,
   and finalises pythonfmu's interpreter at exit before pythonfmu's own exit-time
   use-after-free can corrupt the heap of a host that exits without ``dlclose``.
2. The embedded interpreter does not see this virtual environment's site-packages:
   ``resources/npc_fmu_env.json`` records them for ``npc_fmu_bootstrap``.
3. The model description (units, output dependencies, InitialUnknowns) is written by
   ``NpcSlave.to_xml``; the Windows binary that pythonfmu adds is dropped, because the
   recorded paths and the patched library are for this Linux machine only.

The resulting FMUs run on the machine that built them (or one with the same Python at
the same path and the same site-packages); see the README.
"""
from __future__ import annotations

import argparse
import ast
import json
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Iterable, List, Optional, Sequence

from .documentation import documentation_html
from .reproducible import normalise_model_description, write_fmu

PACKAGE = Path(__file__).resolve().parents[1]  # src/taylor_npc (or site-packages/taylor_npc)


def adapter_root() -> Path:
    """The folder holding ``fmu_src/`` and ``plants/``.

    In an installed wheel: the package data ``taylor_npc/fmi/adapters/``; in a source
    checkout (editable install or ``build_fmu.py``): the repository, the one copy of the
    adapters.
    """
    packaged = Path(__file__).resolve().parent / "adapters"
    if (packaged / "fmu_src").is_dir() and (packaged / "plants").is_dir():
        return packaged
    return Path(__file__).resolve().parents[3]


ROOT = adapter_root()
FMU_SRC = ROOT / "fmu_src"
PLANTS = ROOT / "plants"
#: Where build_fmu.py writes by default; ``taylor-npc build-fmus`` writes to
#: ``./build/fmus`` (where a system file looks for FMUs, :func:`taylor_npc.cosim.system.find_fmu`).
DEFAULT_DEST = Path("build") / "fmus"
SHIM_SOURCE = FMU_SRC / "native" / "npc_pyglobal.c"
SHIM_NAME = "libnpc_pyglobal.so"
ENV_FILE_NAME = "npc_fmu_env.json"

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

#: Adapters a peer adapter subclasses, bundled beside it.
ADAPTER_BASES = {
    "ComputedTorqueController": (FMU_SRC / "ArmController.py",),
    "KanayamaController": (FMU_SRC / "UnicycleController.py",),
    "NmpcController": (FMU_SRC / "ArmController.py",),
}

#: Files every adapter imports, bundled beside it in ``resources/``.
COMMON_FILES = (FMU_SRC / "npc_fmu_adapter.py", FMU_SRC / "npc_fmu_bootstrap.py")


@dataclass(frozen=True)
class PythonRuntime:
    """The interpreter the FMUs are built for (the one running this script).

    Attributes
    ----------
    libpython : pathlib.Path
        Absolute path of the shared libpython (by its soname).
    site_packages : tuple of str
        The environment's site-packages directories, in ``sys.path`` order.
    version : tuple of int
        ``(major, minor)``.
    """

    libpython: Path
    site_packages: tuple
    version: tuple


def python_runtime() -> PythonRuntime:
    """Find libpython and site-packages of the running interpreter.

    Raises
    ------
    RuntimeError
        If the interpreter was built without a shared libpython.
    """
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        raise RuntimeError(
            "this Python has no shared libpython (built without --enable-shared); an FMU "
            "cannot embed it in a non-Python host")
    libdir = Path(sysconfig.get_config_var("LIBDIR"))
    soname = sysconfig.get_config_var("INSTSONAME")
    libpython = libdir / soname
    if not libpython.is_file():
        raise RuntimeError(f"libpython not found at {libpython}")
    paths = sysconfig.get_paths()
    site = []
    for key in ("purelib", "platlib"):
        if paths[key] not in site:
            site.append(paths[key])
    return PythonRuntime(libpython=libpython.resolve(), site_packages=tuple(site),
                         version=tuple(sys.version_info[:2]))


def _tool(name: str) -> str:
    beside = Path(sys.executable).parent / name
    found = str(beside) if beside.is_file() else shutil.which(name)
    if found is None:
        raise RuntimeError(f"{name} not found (install the project's [fmi] extra; "
                           f"gcc comes from the system)")
    return found


def compile_pyglobal(runtime: PythonRuntime, out_dir: Path) -> Path:
    """Compile ``libnpc_pyglobal.so`` for ``runtime`` into ``out_dir``."""
    out = out_dir / SHIM_NAME
    subprocess.run(
        [_tool("gcc"), "-shared", "-fPIC", "-O2", "-Wall", "-Wextra", "-Werror",
         f'-DLIBPYTHON="{runtime.libpython}"', str(SHIM_SOURCE), "-o", str(out),
         f"-L{runtime.libpython.parent}", f"-l:{runtime.libpython.name}", "-ldl",
         f"-Wl,-rpath,{runtime.libpython.parent}", "-Wl,-z,nodelete"],
        check=True)
    return out


def patch_binary(binary: Path, runtime: PythonRuntime) -> None:
    """Make the pythonfmu export library self-sufficient in a non-Python host.

    Adds ``libnpc_pyglobal.so`` and libpython as needed libraries and sets the
    runpath to the FMU's binary folder and libpython's directory.
    """
    patchelf = _tool("patchelf")
    subprocess.run([patchelf, "--add-needed", runtime.libpython.name, str(binary)], check=True)
    subprocess.run([patchelf, "--add-needed", SHIM_NAME, str(binary)], check=True)
    subprocess.run([patchelf, "--set-rpath", f"$ORIGIN:{runtime.libpython.parent}",
                    str(binary)], check=True)


def adapter_summary(script: Path) -> str:
    """The adapter module's docstring (what the FMU computes, with equation numbers)."""
    return ast.get_docstring(ast.parse(Path(script).read_text(encoding="utf-8"))) or ""


def finish_fmu(entries: Dict[str, bytes], target: Path, summary: str) -> Path:
    """Write the product's FMU ``target`` from its members ``entries`` (arcname -> bytes).

    The one place the final zip is written: adds ``documentation/index.html`` (from the
    model description and ``summary``) and writes reproducibly
    (:func:`taylor_npc.fmi.reproducible.write_fmu`: content GUID, no generation date,
    fixed timestamps, sorted members).
    """
    entries = {n: d for n, d in entries.items() if not n.startswith("documentation/")}
    entries["documentation/index.html"] = documentation_html(
        normalise_model_description(entries["modelDescription.xml"]), summary)
    return write_fmu(target, entries)


def _rewrite_zip(built: Path, target: Path, runtime: PythonRuntime, shim: Path,
                 summary: str = "") -> None:
    entries: Dict[str, bytes] = {}
    with tempfile.TemporaryDirectory(prefix="npc_patch_") as tmp, \
            zipfile.ZipFile(built) as src:
        for info in src.infolist():
            name = info.filename
            if info.is_dir():
                continue
            if name.startswith("binaries/") and not name.startswith("binaries/linux64/"):
                continue  # built and patched for this Linux machine only
            data = src.read(info)
            if name.startswith("binaries/linux64/") and name.endswith(".so"):
                binary = Path(tmp) / Path(name).name
                binary.write_bytes(data)
                patch_binary(binary, runtime)
                data = binary.read_bytes()
            entries[name] = data
    entries[f"binaries/linux64/{SHIM_NAME}"] = Path(shim).read_bytes()
    finish_fmu(entries, target, summary)


def build_fmu(script: Path, dest_dir: Path, project_files: Iterable[Path] = (),
              runtime: Optional[PythonRuntime] = None, shim: Optional[Path] = None) -> Path:
    """Build one FMU from ``script`` and make it loadable outside Python.

    Parameters
    ----------
    script : pathlib.Path
        The adapter (a module with one ``Fmi2Slave`` subclass).
    dest_dir : pathlib.Path
        Where ``<ModelIdentifier>.fmu`` is written.
    project_files : iterable of pathlib.Path
        Files and folders bundled into ``resources/`` besides the script.
    runtime : PythonRuntime, optional
        Defaults to :func:`python_runtime`.
    shim : pathlib.Path, optional
        A compiled ``libnpc_pyglobal.so``; compiled here if not given.

    Returns
    -------
    pathlib.Path
        The FMU.
    """
    from pythonfmu import FmuBuilder

    runtime = runtime or python_runtime()
    dest_dir = Path(dest_dir)
    dest_dir.mkdir(parents=True, exist_ok=True)
    for path in (str(PACKAGE.parent), str(FMU_SRC)):
        if path not in sys.path:
            sys.path.insert(0, path)
    with tempfile.TemporaryDirectory(prefix="npc_build_") as tmp:
        tmp = Path(tmp)
        env_file = tmp / ENV_FILE_NAME
        env_file.write_text(json.dumps({
            "python_version": list(runtime.version),
            "libpython": str(runtime.libpython),
            "site_packages": list(runtime.site_packages),
            "exit_shim": SHIM_NAME,
        }, indent=2), encoding="utf-8")
        if shim is None:
            shim = compile_pyglobal(runtime, tmp)
        built = FmuBuilder.build_FMU(
            script, dest=tmp / "stock", project_files=[*map(Path, project_files), env_file],
            canGetAndSetFMUstate=True, canSerializeFMUstate=True)
        target = dest_dir / built.name
        _rewrite_zip(built, target, runtime, shim, adapter_summary(script))
    return target


def _imports(tree: ast.AST, module: str, is_package: bool) -> set[str]:
    """``taylor_npc`` modules that ``module`` imports, anywhere in its code."""
    found: set[str] = set()
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1])
                target = f"{base}.{node.module}" if node.module else base
            else:
                target = node.module or ""
            found.add(target)
            found.update(f"{target}.{a.name}" for a in node.names)  # submodules by name
    return {m for m in found if m == "taylor_npc" or m.startswith("taylor_npc.")}


def module_file(module: str) -> Optional[Path]:
    rel = Path(*module.split(".")[1:])
    for candidate in (PACKAGE / rel / "__init__.py", (PACKAGE / rel).with_suffix(".py")):
        if candidate.is_file():
            return candidate
    return None


def package_modules(scripts: Iterable[Path]) -> List[str]:
    """Every ``taylor_npc`` module the adapter ``scripts`` import, directly or not.

    Imports are read from the source (function-level ones included), so the set is
    what the FMU can ever import, not only what one run happens to touch; each
    package's ``__init__`` on the way is included.
    """
    todo = set()
    for script in scripts:
        todo |= _imports(ast.parse(Path(script).read_text(encoding="utf-8")), "__main__", False)
    seen: set[str] = set()
    while todo:
        module = todo.pop()
        parts = module.split(".")
        for i in range(1, len(parts)):
            todo.add(".".join(parts[:i]))  # parent packages
        if module in seen:
            continue
        path = module_file(module)
        if path is None:
            continue  # a name imported from a module, not a module
        seen.add(module)
        todo |= _imports(ast.parse(path.read_text(encoding="utf-8")), module,
                         path.name == "__init__.py") - seen
    return sorted(seen)


def copy_package_subset(modules: Iterable[str], dest: Path) -> Path:
    """Copy the source files of ``modules`` into ``dest/taylor_npc``; return that folder."""
    root = Path(dest) / "taylor_npc"
    for module in modules:
        src = module_file(module)
        target = root / src.relative_to(PACKAGE)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, target)
    return root


class UnknownFmuError(ValueError):
    """A requested FMU name that is not one of :data:`ADAPTERS`."""


def build_all(dest_dir: Path = DEFAULT_DEST, names: Optional[Sequence[str]] = None,
              light: bool = False) -> List[Path]:
    """Build the product's FMUs (all, or those in ``names``) into ``dest_dir``.

    Parameters
    ----------
    dest_dir : pathlib.Path
        Output folder (created).
    names : sequence of str, optional
        Model identifiers, keys of :data:`ADAPTERS`; default: all.
    light : bool
        The variant linked to this machine's Python (see the ``portable`` build in
        :mod:`taylor_npc.fmi.runtime` where it exists); the build of this module is
        always that variant.

    Raises
    ------
    UnknownFmuError
        If a name is not a known FMU (the message lists the known ones).
    """
    names = list(ADAPTERS) if not names else list(dict.fromkeys(names))
    unknown = [n for n in names if n not in ADAPTERS]
    if unknown:
        raise UnknownFmuError(f"unknown FMU {', '.join(unknown)}; known: "
                              f"{', '.join(ADAPTERS)}")
    runtime = python_runtime()
    with tempfile.TemporaryDirectory(prefix="npc_shim_") as tmp:
        tmp = Path(tmp)
        shim = compile_pyglobal(runtime, tmp)
        built = []
        for name in names:
            scripts = [ADAPTERS[name], *ADAPTER_BASES.get(name, ()), *COMMON_FILES]
            core = copy_package_subset(package_modules(scripts), tmp / name)
            built.append(build_fmu(ADAPTERS[name], dest_dir, [*scripts[1:], core], runtime, shim))
        return built


def add_arguments(parser: argparse.ArgumentParser, default_dest: Path) -> None:
    """The arguments of ``build_fmu.py`` and ``taylor-npc build-fmus`` (one definition)."""
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help=f"FMUs to build (default: all of {', '.join(ADAPTERS)})")
    parser.add_argument("--dest", type=Path, default=default_dest,
                        help=f"output folder (default: {default_dest})")
    parser.add_argument("--light", action="store_true",
                        help="the variant linked to this machine's Python (runs only "
                             "where that Python and its packages are installed)")


def run(args: argparse.Namespace, prog: str = "build_fmu.py") -> int:
    """Build what ``args`` asks; one line and status 2 for an unknown name."""
    try:
        built = build_all(args.dest, args.names, light=args.light)
    except UnknownFmuError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # a missing tool or a Python without libpython
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 1
    for fmu in built:
        print(fmu)
    return 0


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Command-line entry point of ``build_fmu.py`` (default folder: the repository's)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(parser, Path(__file__).resolve().parents[3] / DEFAULT_DEST)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
