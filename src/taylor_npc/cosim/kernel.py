"""The compiled stepping loop of the master (``kernel.c``), loaded with ctypes.

Why a plain C library loaded with ctypes, built by ``setup.py`` as an optional
extension: the loop calls the FMUs through the function pointers of the libraries
fmpy has loaded, so it needs no Python API and no FMI library of its own; ctypes
is in the standard library, so nothing is added to the dependencies; and setuptools
compiles it wherever the package is installed from source (``pip install .``, the
editable install of ``make venv``, the wheel). A machine without a C compiler at
install time still gets a working package: the build of the extension is optional,
and :func:`load` then says why it is missing, so the master falls back to its Python
loop with one note (:func:`taylor_npc.cosim.master.run_system`). No compiler is
needed at run time.
"""

from __future__ import annotations

import ctypes
import os
from pathlib import Path

import numpy as np

from ..common.extensions import built_extension

__all__ = ["KernelUnavailable", "load", "Loop", "ABI"]

#: ``NPC_KERNEL_ABI`` of the kernel.c this module was written for.
ABI = 1
#: Events of ``npc_run`` (``enum npc_event``).
TICK, END, STATUS, NONFINITE = 0, 1, 2, 3
#: FMI functions of a ``STATUS`` event (``enum npc_function``).
FUNCTIONS = ("fmi2DoStep", "fmi2GetReal", "fmi2SetReal")
#: Port kinds (``enum npc_port_kind``).
GET_OUTPUT, GET_OTHER, SET = 0, 1, 2

#: Environment variable naming the library to load instead of the built extension
#: (an empty or missing file makes the kernel unavailable: how its absence is tested).
LIBRARY_ENV = "TAYLOR_NPC_KERNEL"


class KernelUnavailable(RuntimeError):
    """The compiled loop cannot be loaded; the message says why."""


class _Fmu(ctypes.Structure):
    _fields_ = [("component", ctypes.c_void_p), ("doStep", ctypes.c_void_p),
                ("getReal", ctypes.c_void_p), ("setReal", ctypes.c_void_p),
                ("step", ctypes.c_int)]


class _Port(ctypes.Structure):
    _fields_ = [("fmu", ctypes.c_int), ("kind", ctypes.c_int), ("n", ctypes.c_int),
                ("vr", ctypes.c_void_p), ("column", ctypes.c_void_p), ("value", ctypes.c_void_p)]


class _Loop(ctypes.Structure):
    _fields_ = [("n_fmus", ctypes.c_int), ("fmus", ctypes.POINTER(_Fmu)),
                ("ports", ctypes.POINTER(_Port)),
                ("n_gauss_seidel", ctypes.c_int), ("gauss_seidel", ctypes.c_void_p),
                ("n_jacobi", ctypes.c_int), ("jacobi", ctypes.c_void_p),
                ("use_jacobi", ctypes.c_int),
                ("n_times", ctypes.c_int), ("times", ctypes.c_void_p),
                ("n_columns", ctypes.c_int), ("cache", ctypes.c_void_p),
                ("record", ctypes.c_void_p), ("seconds", ctypes.c_void_p),
                ("due", ctypes.c_void_p),
                ("k", ctypes.c_int), ("rows", ctypes.c_int), ("fmu", ctypes.c_int),
                ("function", ctypes.c_int), ("status", ctypes.c_int), ("port", ctypes.c_int),
                ("index", ctypes.c_int)]


_LOADED: dict[str, "ctypes.CDLL | KernelUnavailable"] = {}


def _library_path() -> Path:
    env = os.environ.get(LIBRARY_ENV)
    if env is not None:
        return Path(env)
    found = built_extension(__file__, "_kernel")
    if found is not None:
        return found
    here = Path(__file__).resolve().parent
    raise KernelUnavailable(
        f"the compiled master loop (taylor_npc/cosim/_kernel*.so) is not built in {here}: "
        "install the package with a C compiler present (pip install ., or make venv)")


def _open() -> ctypes.CDLL:
    path = _library_path()
    try:
        # PyDLL: the loop keeps the GIL, which a pythonfmu FMU takes for every call. With
        # CDLL (released for the call, taken back per FMI call) the pythonfmu arm loop
        # took 1.3-1.5x as long (2026-12-17, load 10, 4 alternated runs of 2 s).
        lib = ctypes.PyDLL(str(path))
    except OSError as exc:
        raise KernelUnavailable(f"cannot load the compiled master loop {path}: {exc}") from None
    try:
        lib.npc_kernel_abi.restype = ctypes.c_int
        lib.npc_run.argtypes = [ctypes.POINTER(_Loop), ctypes.c_int]
        lib.npc_run.restype = ctypes.c_int
    except AttributeError as exc:
        raise KernelUnavailable(f"{path} is not the master loop: {exc}") from None
    abi = lib.npc_kernel_abi()
    if abi != ABI:
        raise KernelUnavailable(f"{path} was built from another kernel.c (ABI {abi}, "
                                f"expected {ABI}): rebuild it (pip install -e ., or make venv)")
    return lib


def load() -> ctypes.CDLL:
    """The kernel library, loaded once per process (and per :data:`LIBRARY_ENV`).

    Returns
    -------
    ctypes.CDLL
        With ``npc_run`` and ``npc_kernel_abi`` typed.

    Raises
    ------
    KernelUnavailable
        Not built, not loadable, or built from another version of ``kernel.c``.
    """
    key = os.environ.get(LIBRARY_ENV, "")
    if key not in _LOADED:
        try:
            _LOADED[key] = _open()
        except KernelUnavailable as exc:
            _LOADED[key] = exc
    found = _LOADED[key]
    if isinstance(found, KernelUnavailable):
        raise KernelUnavailable(str(found))
    return found


def _address(a: np.ndarray) -> int:
    return a.ctypes.data


class Loop:
    """One run's ``npc_loop``: the arrays it points into are kept alive here.

    Parameters
    ----------
    fmus : list of (component, doStep, getReal, setReal, step)
        Addresses of each instance and of its FMI functions, and its step multiple.
    ports : list of (fmu index, kind, vrs, columns, values)
        ``vrs`` a ctypes array of value references, ``columns`` the cache columns,
        ``values`` the float64 array the call reads into or writes from.
    gauss_seidel, jacobi : list of int
        Port indices in exchange order.
    times : ndarray
        The communication points.
    cache, record : ndarray
        float64, ``record`` of shape (len(times), len(cache)), C order.
    timing : bool
        Accumulate the seconds spent in each FMU's doStep, getReal and setReal.
    """

    def __init__(self, fmus, ports, gauss_seidel, jacobi, use_jacobi, times, cache, record,
                 timing=False):
        self.lib = load()
        self._fmus = (_Fmu * len(fmus))(*[_Fmu(*f) for f in fmus])
        self._columns = [np.ascontiguousarray(cols, dtype=np.intc) for _, _, _, cols, _ in ports]
        self._vrs = [vrs for _, _, vrs, _, _ in ports]
        self._values = [values for *_, values in ports]
        self._ports = (_Port * max(1, len(ports)))(*[
            _Port(fmu, kind, len(c), ctypes.addressof(vrs), _address(c), _address(values))
            for (fmu, kind, vrs, _, values), c in zip(ports, self._columns)])
        self._gs = np.asarray(gauss_seidel, dtype=np.intc)
        self._jac = np.asarray(jacobi, dtype=np.intc)
        self.times = np.ascontiguousarray(times, dtype=np.float64)
        self.cache, self.record = cache, record
        assert record.flags.c_contiguous and record.shape == (len(self.times), len(cache))
        self.seconds = np.zeros((len(fmus), 3)) if timing else None
        self._due = np.zeros(len(fmus), dtype=np.uint8)
        self.c = _Loop(
            n_fmus=len(fmus), fmus=self._fmus, ports=self._ports,
            n_gauss_seidel=len(self._gs), gauss_seidel=_address(self._gs),
            n_jacobi=len(self._jac), jacobi=_address(self._jac), use_jacobi=int(use_jacobi),
            n_times=len(self.times), times=_address(self.times), n_columns=len(cache),
            cache=_address(cache), record=_address(record),
            seconds=_address(self.seconds) if timing else None, due=_address(self._due),
            k=0, rows=0)

    def rebind(self, times, cache, record) -> None:
        """Make the loop run again from the start, over other arrays of the same shapes
        (a run of the same instances, :class:`~taylor_npc.cosim.master.InstanceCache`):
        the FMUs, ports and exchange orders stay as they were built."""
        times = np.ascontiguousarray(times, dtype=np.float64)
        assert record.flags.c_contiguous and record.shape == (len(times), len(cache))
        assert len(cache) == self.c.n_columns and self.seconds is None
        self.times, self.cache, self.record = times, cache, record
        c = self.c
        c.n_times, c.times = len(times), _address(times)
        c.cache, c.record = _address(cache), _address(record)
        c.k = c.rows = c.fmu = c.function = c.status = c.port = c.index = 0

    def run(self, k_end: int) -> int:
        """Take the points up to ``k_end`` (exclusive); the event (TICK, END, STATUS, NONFINITE)."""
        return self.lib.npc_run(ctypes.byref(self.c), int(k_end))
