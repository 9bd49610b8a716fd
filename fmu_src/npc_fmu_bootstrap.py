"""Put the build environment's site-packages on ``sys.path`` inside an FMU.

pythonfmu's export library embeds CPython and starts it with the interpreter's own
prefix, so a host that is not Python (a C master, libcosim, a Modelica tool) sees the
base installation's site-packages, not those of the virtual environment the FMU was
built in (where numpy and scipy live). ``build_fmu.py`` records that environment in
``npc_fmu_env.json`` beside this file in the FMU's ``resources/``; importing this module
first thing in an adapter inserts those directories right after ``resources/`` (which
pythonfmu has put first, so the bundled ``taylor_npc`` core wins over any installed
copy). ``.pth`` files are deliberately not processed, so an editable install of the
core in the build environment cannot shadow the bundled one.

Without the JSON file (importing the adapter at build time, or in-process tests) this
module does nothing.
"""
import ctypes
import json
import os
import sys
from pathlib import Path

ENV_FILE = Path(__file__).with_name("npc_fmu_env.json")


def apply_build_environment(env_file: Path = ENV_FILE) -> None:
    """Insert the recorded site-packages directories into ``sys.path``.

    Parameters
    ----------
    env_file : pathlib.Path
        JSON file written by ``build_fmu.py`` with keys ``python_version``
        (``[major, minor]``) and ``site_packages`` (list of directories).

    Raises
    ------
    ImportError
        If the running interpreter is not the version the FMU was built for: its
        binary is linked against that version's libpython and its site-packages hold
        extension modules for that ABI only.
    """
    if not env_file.is_file():
        return
    env = json.loads(env_file.read_text(encoding="utf-8"))
    built = tuple(env["python_version"])
    if tuple(sys.version_info[:2]) != built:
        raise ImportError(
            f"this FMU was built for Python {built[0]}.{built[1]} but runs in Python "
            f"{sys.version_info[0]}.{sys.version_info[1]}; rebuild it with build_fmu.py")
    resources = str(env_file.parent)
    position = sys.path.index(resources) + 1 if resources in sys.path else 0
    for directory in env["site_packages"]:
        if directory not in sys.path:
            sys.path.insert(position, directory)
            position += 1


def register_clean_exit(resources: str, model_identifier: str) -> bool:
    """Have ``libnpc_pyglobal.so`` finalise this FMU's interpreter at process exit.

    See ``fmu_src/native/npc_pyglobal.c``: without it a host that exits without
    ``dlclose`` hits a use-after-free in pythonfmu 0.7.0 (heap corruption with scipy).

    Parameters
    ----------
    resources : str
        The FMU's extracted ``resources`` directory (pythonfmu passes it to the slave).
    model_identifier : str
        The FMU's model identifier: its binary is ``binaries/linux64/<id>.so``.

    Returns
    -------
    bool
        False outside a built FMU (build time, in-process tests) or if the shim is not
        loaded; True once registered.
    """
    env_file = Path(resources) / ENV_FILE.name if resources else None
    if env_file is None or not env_file.is_file():
        return False
    binary = Path(resources).parent / "binaries" / "linux64" / f"{model_identifier}.so"
    shim = json.loads(env_file.read_text(encoding="utf-8"))["exit_shim"]
    try:  # by soname: the copy already loaded as the binary's dependency
        lib = ctypes.CDLL(shim, mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
    except OSError:
        return False
    return lib.npc_register_fmu(str(binary.resolve()).encode()) == 0


_RESOURCES: list = []  # every FMU's resources/ seen in this process, newest first


def withdraw_from_sys_path(resources) -> None:
    """Take an FMU's ``resources/`` off ``sys.path`` once its adapter is imported.

    pythonfmu puts it first on ``sys.path`` to import the adapter; left there, a Python
    host's own ``import taylor_npc`` (or a worker process it starts later, which
    inherits ``sys.path``) would get this FMU's partial copy of the package. The
    folder stays known to :class:`_BundledModules` for the adapter's later imports.
    """
    if not resources or not (Path(resources).parent / "modelDescription.xml").is_file():
        return  # not inside a built FMU: build time (pythonfmu cleans up itself), tests
    resources = str(resources)
    if resources not in _RESOURCES:
        _RESOURCES.insert(0, resources)
    while resources in sys.path:
        sys.path.remove(resources)


class _BundledModules:
    """Find a ``taylor_npc`` submodule in any FMU's ``resources/`` on ``sys.path``.

    Each FMU bundles only the modules its adapter imports, but a process holds one
    ``taylor_npc`` package: the first FMU to import it fixes ``taylor_npc.__path__`` to
    its own folder. A later FMU whose adapter needs a module the first one did not
    bundle finds it here, in its own ``resources/`` (on ``sys.path`` while pythonfmu
    imports the adapter, then in ``_RESOURCES``). Appended to ``sys.meta_path``, so it
    is asked only after the ordinary path finder failed.
    """

    @staticmethod
    def find_spec(name, path=None, target=None):
        if not name.startswith("taylor_npc."):
            return None
        import importlib.util

        rel = Path(*name.split("."))
        for entry in [*sys.path, *_RESOURCES]:
            for candidate in (Path(entry) / rel / "__init__.py", Path(entry) / rel.with_suffix(".py")):
                if candidate.is_file():
                    return importlib.util.spec_from_file_location(
                        name, candidate, submodule_search_locations=(
                            [str(candidate.parent)] if candidate.name == "__init__.py" else None))
        return None


apply_build_environment()
if not any(isinstance(f, _BundledModules) for f in sys.meta_path):
    sys.meta_path.append(_BundledModules())
