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
    Registered by :mod:`taylor_npc.core_backend`: the core's closed-loop simulator.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Protocol, runtime_checkable

import numpy as np

__all__ = [
    "RunResult",
    "RunFailure",
    "Group",
    "System",
    "register_backend",
    "resolve_system",
    "run_case",
    "fmu_sha256",
    "fmu_model_description",
]


@dataclass
class RunResult:
    """Signals recorded by one run.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Simulated time in seconds, non-decreasing.
    signals : dict of str to ndarray
        Each of shape ``(n,)`` (a scalar signal) or ``(n, k)`` (a vector signal).
        A name ``"inst.var"`` is archived on channel ``/inst`` as field ``var``; a name
        without a dot on channel ``/signals``.
    info : dict
        JSON-serialisable extra facts about the run (solver statistics, ...).
    """

    t: np.ndarray
    signals: dict[str, np.ndarray]
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=float)
        if self.t.ndim != 1:
            raise ValueError("RunResult.t must be one-dimensional")
        sig = {}
        for name, val in self.signals.items():
            arr = np.asarray(val, dtype=float)
            if arr.ndim not in (1, 2) or arr.shape[0] != self.t.shape[0]:
                raise ValueError(
                    f"signal {name!r} has shape {arr.shape}, expected ({self.t.shape[0]},)"
                    f" or ({self.t.shape[0]}, k)"
                )
            sig[name] = arr
        self.signals = sig


class RunFailure(Exception):
    """A run that failed in a way the backend detected (divergence, FMU error).

    Parameters
    ----------
    reason : str
        One line saying what went wrong.
    partial : RunResult, optional
        What was recorded up to the failure; it is archived with the failed run.
    """

    def __init__(self, reason: str, partial: RunResult | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.partial = partial


@dataclass(frozen=True)
class Group:
    """Named group of parameters set together, such as ``payload``.

    Parameters
    ----------
    parameters : tuple of str
        The parameters the group sets, in order.
    levels : dict of str to tuple of float
        Named value vectors, e.g. ``{"nominal": (0, 0, 0), "paper": (5, 0.3, 1/6)}``.
    """

    parameters: tuple[str, ...]
    levels: Mapping[str, tuple[float, ...]] = field(default_factory=dict)


@runtime_checkable
class System(Protocol):
    """What a backend returns: a simulable system with named parameters.

    Implementations must be cheap to construct (each worker process builds its own).
    """

    def identity(self) -> dict[str, Any]:
        """JSON-serialisable description that, with FMU hashes, identifies the system."""

    def parameters(self) -> dict[str, float]:
        """Names and default values of every parameter a study may set."""

    def groups(self) -> dict[str, Group]:
        """Predefined parameter groups (may be empty)."""

    def signal_names(self) -> list[str] | None:
        """Names of the signals :meth:`run` records, or None when not known before a run."""

    def fmus(self) -> dict[str, Path]:
        """FMU files the system runs, by instance name (empty for the core backend)."""

    def run(self, parameters: Mapping[str, float], seed: int) -> RunResult:
        """Simulate with the given parameter values; raise :class:`RunFailure` on failure."""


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
        from . import core_backend  # noqa: F401  (registers "core")
    if "cosim" not in _BACKENDS:
        from . import cosim_backend  # noqa: F401  (registers "cosim"; fmpy only when a run starts)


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


def fmu_sha256(path: Path) -> str:
    """SHA-256 of an FMU file, hex."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def fmu_model_description(path: Path) -> bytes:
    """The ``modelDescription.xml`` inside an FMU."""
    with zipfile.ZipFile(path) as z:
        return z.read("modelDescription.xml")


def jsonable(obj: Any) -> Any:
    """``obj`` with tuples as lists and non-finite floats as the strings
    ``"inf"``, ``"-inf"``, ``"nan"`` (strict JSON has no such numbers)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return repr(obj)
    if isinstance(obj, np.generic):
        return jsonable(obj.item())
    return obj


def unjson_float(v: Any) -> Any:
    """Inverse of :func:`jsonable` for one value: ``"inf"`` -> ``inf``."""
    if isinstance(v, str) and v in ("inf", "-inf", "nan"):
        return float(v)
    return v


def canonical_json(obj: Any) -> str:
    """Strict JSON with sorted keys and no spaces: the form hashed into run ids."""
    return json.dumps(jsonable(obj), sort_keys=True, separators=(",", ":"), allow_nan=False)
