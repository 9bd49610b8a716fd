"""Run backends: the pluggable function that simulates one case of a study.

A study never simulates anything itself. It resolves the study file's ``system`` entry
to a :class:`System` through a registered backend and calls :func:`run_case` once per
case, in whatever process or Dask worker runs it. A backend is one function
``load(spec, base_dir) -> System``; the co-simulation master plugs in as one more
``register_backend("cosim", ...)``.

Backends shipped here
---------------------
``python``
    ``{backend: python, callable: "package.module:factory", options: {...}}`` calls
    ``factory(**options)`` and uses the object it returns as the system. This is how a
    user (and the test suite) brings a system of their own.
``core``
    Registered by :mod:`taylor_npc.studies.core_backend`: the core's closed-loop simulator.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any, Callable, Mapping


from ..common.records import RunResult
from .system_api import Group, System

__all__ = [
    "Group",
    "System",
    "register_backend",
    "resolve_system",
    "run_case",
]


Loader = Callable[[Mapping[str, Any], Path], System]
_BACKENDS: dict[str, Loader] = {}
_SPEC_SCHEMAS: dict[str, dict[str, Any]] = {}


def register_backend(name: str, loader: Loader,
                     spec_schema: Mapping[str, Any] | None = None) -> None:
    """Register ``loader(spec, base_dir) -> System`` under ``name``.

    Parameters
    ----------
    name : str
        Value of ``system.backend`` in a study file.
    loader : callable
        Builds the system from the study's ``system`` mapping; ``base_dir`` is the
        study file's folder, against which relative paths resolve.
    spec_schema : mapping, optional
        JSON schema of the ``system`` mapping for this backend; the study schema
        includes it, so that its errors come with file, line and key path.
    """
    _BACKENDS[name] = loader
    if spec_schema is not None:
        _SPEC_SCHEMAS[name] = dict(spec_schema)


def backend_spec_schemas() -> dict[str, dict[str, Any]]:
    """JSON schema of the ``system`` mapping, per backend that declared one."""
    _load_builtin_backends()
    return dict(_SPEC_SCHEMAS)


def backend_names() -> list[str]:
    """Names of the registered backends."""
    _load_builtin_backends()
    return sorted(_BACKENDS)


def _load_builtin_backends() -> None:
    # Imported here, not at module level: core_backend imports the control core, which
    # must not be needed to read an archive.
    if "core" not in _BACKENDS:
        from . import core_backend

        register_backend("core", core_backend.load, core_backend.spec_schema())
    if "cosim" not in _BACKENDS:
        from . import cosim_backend  # fmpy is imported only when a run starts

        register_backend("cosim", cosim_backend.load, cosim_backend.SPEC_SCHEMA)


def resolve_system(spec: Mapping[str, Any] | str, base_dir: Path) -> System:
    """Build the system named by a study file's ``system`` entry.

    Parameters
    ----------
    spec : mapping or str
        A mapping with key ``backend``; a string is the path of a co-simulation
        system file (backend ``cosim``).
    base_dir : Path
        Folder of the study file.

    Returns
    -------
    System

    Raises
    ------
    ValueError
        If the backend is not registered.
    """
    _load_builtin_backends()
    if isinstance(spec, str):
        spec = {"backend": "cosim", "file": spec}
    name = spec["backend"]
    if name not in _BACKENDS:
        hint = "; a system file needs the co-simulation backend" if name == "cosim" else ""
        raise ValueError(
            f"unknown backend {name!r} (registered: {', '.join(sorted(_BACKENDS))}){hint}"
        )
    return _BACKENDS[name](spec, Path(base_dir))


def run_case(system: System, parameters: Mapping[str, float], seed: int) -> RunResult:
    """Run one case: the single entry point every executor calls.

    Parameters
    ----------
    system : System
    parameters : mapping of str to float
        Complete parameter values for this run (defaults already merged).
    seed : int
        Seed for any randomness in the run (noise, initial conditions).

    Returns
    -------
    RunResult
    """
    return system.run(dict(parameters), int(seed))


def _load_python(spec: Mapping[str, Any], base_dir: Path) -> System:
    target = spec["callable"]
    module_name, _, attr = target.partition(":")
    if not attr:
        raise ValueError(f"callable {target!r} must be 'module:attribute'")
    factory = getattr(importlib.import_module(module_name), attr)
    system = factory(**dict(spec.get("options", {})))
    if not isinstance(system, System):
        raise TypeError(f"{target} returned {type(system).__name__}, not a System")
    return system


register_backend("python", _load_python, {
    "type": "object",
    "additionalProperties": False,
    "required": ["backend", "callable"],
    "properties": {
        "backend": {"const": "python"},
        "callable": {"type": "string", "pattern": r"^[\w.]+:[\w.]+$"},
        "options": {"type": "object"},
    },
})


