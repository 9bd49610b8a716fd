"""Build every taylor-npc FMU into ``build/fmus/`` with pythonfmu.

Usage::

    taylor-npc build-fmus [NAME ...] [--out DIR] [--light]
    taylor-npc build-fmus --native [NAME ...] [--out DIR]   # the C twins (fmi/native.py)
    python build_fmu.py ...                                  # the same, in a source checkout

(``build_fmu.py`` at the top of the repository is a thin script over this module.) The
adapters are ``fmu_src/`` and ``plants/`` of the repository; a wheel carries the same
files as package data under ``taylor_npc/fmi/adapters/`` (``setup.py`` maps them), so an
installed package builds the same FMUs (:func:`adapter_root`). Builds are
byte-reproducible (:mod:`taylor_npc.fmi.reproducible`: content GUID, fixed zip order and
dates), and every FMU carries a ``documentation/index.html`` generated from its
declaration (:mod:`taylor_npc.fmi.documentation`).

pythonfmu writes each FMU's model description from its adapter (``NpcSlave.to_xml``:
units, output dependencies, InitialUnknowns); :func:`taylor_npc.fmi.runtime.package_fmu`
then replaces pythonfmu's prebuilt export binary and resources with the project's own:
the FMI 2.0 export library compiled here (the glue ``native/src/fmi2.c`` over the Python
bridge ``fmu_src/export/python_bridge.c``), the FMU's Python code in a package named after its content hash, and (by default) the Python it
runs on: libpython, the standard-library modules and the packages (numpy) it imports.
Such a self-contained FMU runs on any Linux x86-64 machine, with or without Python, and
in a Python host of any version (one whose interpreter it cannot join runs it in a child
process, on its own Python).

``--light`` builds FMUs without the bundled Python: they use the build machine's
libpython, standard library and site-packages by absolute path, and run only where
that Python is installed at that path (README, "FMUs on another machine").
"""
from __future__ import annotations

import argparse
import ast
import importlib.util
import sys
import tempfile
from pathlib import Path
from typing import Iterable, List, Optional, Sequence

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


def build_fmu(script: Path, dest_dir: Path, project_files: Iterable[Path] = (),
              light: bool = False, export_library: Optional[Path] = None,
              core: Path = CORE) -> Path:
    """Build one FMU from ``script``.

    Parameters
    ----------
    script : pathlib.Path
        The adapter (a module with one ``Fmi2Slave`` subclass named like the file).
    dest_dir : pathlib.Path
        Where ``<ModelIdentifier>.fmu`` is written.
    project_files : iterable of pathlib.Path
        Top-level modules the adapter imports (the glue, a base adapter); the
        ``taylor_npc`` modules it needs are found from its imports.
    light : bool
        Without the bundled Python (see the module docstring).
    export_library : pathlib.Path, optional
        A compiled export library (``runtime.compile_export_library``); compiled here if not given.
    core : pathlib.Path
        The ``taylor_npc`` package folder whose modules are bundled (a test builds an
        FMU from a changed copy).

    Returns
    -------
    pathlib.Path
        The FMU.
    """
    from pythonfmu import FmuBuilder

    dest_dir = Path(dest_dir)
    dest_dir.mkdir(parents=True, exist_ok=True)
    support = [Path(p) for p in project_files if Path(p).suffix == ".py"]
    for path in (str(PACKAGE.parent), str(FMU_SRC)):
        if path not in sys.path:
            sys.path.insert(0, path)
    with tempfile.TemporaryDirectory(prefix="npc_build_") as tmp:
        tmp = Path(tmp)
        if export_library is None:
            export_library = runtime.compile_export_library(tmp / "npc_export.so")
        built = FmuBuilder.build_FMU(
            script, dest=tmp / "stock", project_files=support,
            canGetAndSetFMUstate=True, canSerializeFMUstate=True)
        target = dest_dir / built.name
        runtime.package_fmu(built, target, Path(script), support, Path(core), export_library,
                            light=light)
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


class UnknownFmuError(ValueError):
    """A requested FMU name that is not one of :data:`ADAPTERS`."""


def build_all(dest_dir: Optional[Path] = None, names: Optional[Sequence[str]] = None,
              light: bool = False, native: bool = False) -> List[Path]:
    """Build the product's FMUs (all, or those in ``names``) into ``dest_dir``.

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

    Raises
    ------
    UnknownFmuError
        If a name is not a known FMU (the message lists the known ones).
    """
    if native:
        from .native import build_native

        return build_native(names or None, Path(dest_dir) if dest_dir else DEFAULT_DEST / "native")
    dest_dir = Path(dest_dir) if dest_dir else DEFAULT_DEST
    names = list(ADAPTERS) if not names else list(dict.fromkeys(names))
    unknown = [n for n in names if n not in ADAPTERS]
    if unknown:
        raise UnknownFmuError(f"unknown FMU {', '.join(unknown)}; known: "
                              f"{', '.join(ADAPTERS)}")
    with tempfile.TemporaryDirectory(prefix="npc_export_") as tmp:
        library = runtime.compile_export_library(Path(tmp) / "npc_export.so")
        return [build_fmu(ADAPTERS[name], dest_dir, [*COMMON_FILES, *ADAPTER_BASES.get(name, ())],
                          light=light, export_library=library)
                for name in names]


def add_arguments(parser: argparse.ArgumentParser, default_dest: Path) -> None:
    """The arguments of ``build_fmu.py`` and ``taylor-npc build-fmus`` (one definition)."""
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help=f"FMUs to build (default: all of {', '.join(ADAPTERS)})")
    parser.add_argument("--out", dest="dest", type=Path, default=default_dest, metavar="DIR",
                        help=f"output folder (default: {default_dest}; --dest DIR is the same)")
    # --dest: the FMU build's own name for it (build_fmu.py since 0.1.0), kept as an alias
    parser.add_argument("--dest", dest="dest", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--light", action="store_true",
                        help="without the bundled Python: runs only where the build "
                             "machine's Python is installed at the same path")
    parser.add_argument("--native", action="store_true",
                        help="build the native C twins (source-code FMUs with linux64 and, "
                             "where mingw-w64 is installed, win64 binaries) instead of the "
                             "pythonfmu FMUs; default folder DEST/native")


def run(args: argparse.Namespace, prog: str = "build_fmu.py") -> int:
    """Build what ``args`` asks: one line and status 2 for an unknown name, 1 for a
    build that cannot be done (a missing tool, a Python without libpython)."""
    from .native import NativeBuildError

    dest = args.dest / "native" if args.native else args.dest
    names = list(args.names)
    if not names and not args.native and importlib.util.find_spec("casadi") is None:
        # NmpcController runs on CasADi (the [peers] extra): "all" means all that can be built
        names = [n for n in ADAPTERS if n not in NEEDS_CASADI]
        print(f"{prog}: note: {', '.join(NEEDS_CASADI)} skipped: it needs casadi "
              "(pip install 'taylor-npc[peers]')", file=sys.stderr)
    try:
        fmus = build_all(dest, names, light=args.light, native=args.native)
    except UnknownFmuError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except (runtime.BundleError, NativeBuildError, ValueError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 1
    for fmu in fmus:
        print(fmu)
    return 0


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Command-line entry point of ``build_fmu.py`` (default folder: the repository's)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(parser, Path(__file__).resolve().parents[3] / DEFAULT_DEST)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
