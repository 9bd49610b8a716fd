"""Start-up of a taylor-npc FMU's Python side, run by python_bridge.c at every fmi2Instantiate.

The C library executes this file in a fresh namespace and calls :func:`make_slave`. It

1. reads ``resources/npc_fmu/runtime.cfg`` (written by ``taylor_npc.fmi.runtime``);
2. in an interpreter started by one of our FMUs, appends this FMU's own standard-library
   zip, ``lib-dynload`` and ``site-packages`` to ``sys.path`` (the first FMU's come first;
   every path is inside an FMU, none from the host's environment); in a Python host
   whose ABI is the one the FMU was built for (:func:`abi_mismatch`, which the C library
   asks first: on a mismatch it runs the FMU in a child process of its own instead),
   leaves the host's ``sys.path`` alone, adding the FMU's bundled packages only for
   those the host lacks;
3. imports the FMU's code, a package named after the hash of its files
   (``npc_fmu_<hash>``), from ``resources/`` without putting ``resources/`` on ``sys.path``,
   and imports eagerly every module the FMU's run needs, so that nothing is imported
   from the extracted folder later (a host may delete it once the FMU is freed);
4. returns the adapter's ``Fmi2Slave`` instance.

Any exception here becomes one fmi2Instantiate error message and a NULL instance.
"""
import importlib
import importlib.machinery
import importlib.util
import os
import sys

_PROCESS = "_npc_fmu_process"  # module recording who started this interpreter


def _read_config(resources):
    cfg = {"path": [], "import": [], "module": [], "external": []}
    with open(os.path.join(resources, "npc_fmu", "runtime.cfg"), encoding="utf-8") as f:
        for line in f:
            line = line.rstrip("\r\n")
            if not line or line.startswith("#") or "=" not in line:
                continue
            key, value = line.split("=", 1)
            if key in cfg and isinstance(cfg[key], list):
                cfg[key].append(value)
            else:
                cfg[key] = value
    return cfg


def _absolute(resources, path):
    return path if os.path.isabs(path) else os.path.join(resources, path)


class _ExternalPackages:
    """Meta-path finder serving only the named top-level packages from one folder.

    Used for a package the FMU does not bundle (casadi for NmpcController): it comes from
    the folder recorded at build time and nothing else in that folder becomes importable.
    """

    def __init__(self, folder, names):
        self.folder, self.names = folder, frozenset(names)

    def find_spec(self, name, path=None, target=None):
        if name not in self.names:
            return None
        return importlib.machinery.PathFinder.find_spec(name, [self.folder])


def abi_mismatch(resources):
    """Why this FMU's code cannot run in the running (host's) interpreter, or "".

    Called by python_bridge.c before it joins a host's interpreter of the FMU's minor
    version; a mismatch makes the export library run the FMU in a process of its own.
    """
    process = sys.modules.get(_PROCESS)
    if process is not None and process.embedded:
        return ""  # an interpreter one of our FMUs started: its paths are FMUs' own
    cfg = _read_config(resources)
    built = (cfg["python"], cfg.get("soabi", ""), cfg.get("abiflags", ""))
    running = ("%d.%d" % sys.version_info[:2], _soabi(), sys.abiflags)
    if built == running:
        return ""
    return ("this FMU was built for Python %s (%s%s) but the host runs Python %s (%s%s)"
            % (built[0], built[1], ", abiflags %r" % built[2] if built[2] else "",
               sys.version.split()[0], running[1],
               ", abiflags %r" % running[2] if running[2] else ""))


def _check_abi(resources):
    why = abi_mismatch(resources)
    if why:
        raise ImportError(why)


def _soabi():
    # sysconfig's SOABI, read from what the import system loads (sysconfig itself is not
    # bundled): ".cpython-311-x86_64-linux-gnu.so" -> "cpython-311-x86_64-linux-gnu"
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    return suffix[1:-3] if suffix.startswith(".") and suffix.endswith(".so") else ""


def _load_package(name, resources):
    package = sys.modules.get(name)
    if package is not None:
        return package  # the same code (its name is its hash), already imported
    folder = os.path.join(resources, name)
    spec = importlib.util.spec_from_file_location(
        name, os.path.join(folder, "__init__.py"), submodule_search_locations=[folder])
    package = importlib.util.module_from_spec(spec)
    sys.modules[name] = package
    try:
        spec.loader.exec_module(package)
    except BaseException:
        del sys.modules[name]
        raise
    return package


def make_slave(instance_name, resources, visible, embedded, host_version):
    """Create the FMU's slave; see the module docstring."""
    cfg = _read_config(resources)
    process = sys.modules.get(_PROCESS)
    if process is None:
        process = type(sys)(_PROCESS)
        process.embedded = bool(embedded)
        process.finders = {}
        sys.modules[_PROCESS] = process
    if process.embedded:
        for entry in cfg["path"]:
            path = _absolute(resources, entry)
            if path not in sys.path:
                sys.path.append(path)
    else:
        _check_abi(resources)
        site = [_absolute(resources, p) for p in cfg["path"] if "site-packages" in p]
        for top in cfg.get("third_party", "").split(","):
            if top and importlib.util.find_spec(top) is None:
                for path in site:
                    if path not in sys.path:
                        sys.path.append(path)
    for entry in cfg["external"]:  # "name:folder"
        name, folder = entry.split(":", 1)
        if (name, folder) not in process.finders:
            finder = process.finders[(name, folder)] = _ExternalPackages(folder, [name])
            sys.meta_path.append(finder)
    for module in cfg["import"]:
        importlib.import_module(module)
    package = _load_package(cfg["package"], resources)
    for module in cfg["module"]:
        try:
            importlib.import_module(package.__name__ + "." + module)
        except ModuleNotFoundError as exc:
            external = dict(e.split(":", 1) for e in cfg["external"])
            if exc.name in external:
                raise ModuleNotFoundError(
                    "%s needs %s, which the FMU does not bundle: it looks for it in %s (the "
                    "build machine's environment); install %s there (pip install "
                    "'taylor-npc[peers]'), or run this FMU on the machine that built it"
                    % (cfg["class"], exc.name, external[exc.name], exc.name)) from None
            raise
    slave_module = importlib.import_module(package.__name__ + "." + cfg["slave_module"])
    cls = getattr(slave_module, cfg["class"])
    return cls(instance_name=instance_name, resources=resources, visible=bool(visible))
