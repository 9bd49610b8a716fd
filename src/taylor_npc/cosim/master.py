"""The co-simulation master: connected FMI 2.0 co-simulation FMUs run with fmpy.

Algorithm (fixed base step ``dt``, each FMU stepping every ``step`` base steps):

1. Every FMU is instantiated, ``fmi2SetupExperiment``, its parameters set,
   ``fmi2EnterInitializationMode``; the connections are then propagated in
   dependency order (below) so that every input holds its source's initial
   value; ``fmi2ExitInitializationMode``.
2. At every communication point ``t_k = start + k dt``, the outputs are read
   and written to the connected inputs *level by level*: level 0 are outputs
   with no direct feedthrough from connected inputs (plant states, references),
   level n+1 those that depend on inputs fed from level n (the controller's
   torque).  This is Gauss-Seidel along the feedthrough graph: the controller
   sees the plant's output at ``t_k`` and the plant integrates with the
   controller's output at ``t_k``, as in the core simulator.  A cycle in the
   graph is a real algebraic loop and is refused, naming its variables.
3. Row ``k`` of the record holds the values at ``t_k`` (row 0 the initial
   values); then every FMU due at ``t_k`` takes ``fmi2DoStep``.  An FMU with
   ``step = m`` is due every m base steps; in between its outputs are held.
   A stop time that is not a multiple of ``dt`` ends with a shorter step.

An FMU error or a non-finite value stops the run with a message naming the
FMU, the function or variable and the time; what was recorded is kept.

Engines. Steps 1 and the bookkeeping are Python (fmpy loads, instantiates and
initialises the FMUs); step 2-3, the loop over the communication points, is run by
one of two engines that make the same FMI calls in the same order with the same
arguments, and so record bitwise identical values: ``"kernel"``, the compiled loop
of ``kernel.c`` (:mod:`taylor_npc.cosim.kernel`), which calls the FMUs' functions
through the pointers of the libraries fmpy loaded and returns to Python only at the
end, at an error or every :data:`TICK_STEPS` points; and ``"reference"``, the same
loop in Python through fmpy's ctypes calls. ``"auto"`` (the default) is the kernel
where it is built, else the reference engine with one note.

Reuse. :class:`InstanceCache` keeps the instances of a process between runs: a run
that ended cleanly (``fmi2Terminate``) leaves its instances in the cache, the next
run of the same FMU under the same instance name takes one back through
``fmi2Reset`` (which returns it to the state ``fmi2Instantiate`` left it in, every
parameter settable again) instead of loading the library and instantiating anew.
A run that failed frees its instances, and an FMU whose ``fmi2Reset`` fails is
instantiated afresh.
"""

from __future__ import annotations

import ctypes
import math
import os
import sys
import time
import weakref
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    calloc,
    fmi2Boolean,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2False,
    fmi2Integer,
    fmi2Real,
    fmi2True,
    fmi2ValueReference,
    fmi2Warning,
    free,
)

from ..common.records import RunResult
from ..fmi.description import FmuDescription, describe_fmu
from ..fmi.extraction import ExtractionError, extracted_folder
from .system import SystemSpec

__all__ = ["AlgebraicLoopError", "CosimResult", "ENGINES", "InstanceCache", "Plan", "plan",
           "run_system"]

STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]

#: The values of ``run_system(engine=...)``.
ENGINES = ("auto", "kernel", "reference")
#: Communication points the kernel takes per call: between calls Python handles
#: signals (Ctrl-C), so a long run stays interruptible; a call costs about a
#: microsecond, so the tick costs nothing measurable.
TICK_STEPS = 4096


def _fmi(slave: FMU2Slave, name: str, *args: Any) -> int:
    """``slave.<name>(*args)``, fmpy's call of the FMI function ``name``, without its
    Python layers where nothing logs the calls (``fmiCallLogger`` unset): the same
    ctypes function with the same arguments, and the same
    :class:`~fmpy.fmi1.FMICallException` for a status above ``fmi2Warning``."""
    functions = getattr(slave, "_functions", None)
    if getattr(slave, "fmiCallLogger", None) is not None or functions is None \
            or name not in functions:
        return getattr(slave, name)(*args)
    status = functions[name](*args)
    if status > fmi2Warning:
        raise FMICallException(function=name, status=status)
    return status


class AlgebraicLoopError(ValueError):
    """The connections and the FMUs' feedthrough form a cycle."""


@dataclass
class CosimResult(RunResult):
    """Recorded signals ``"component.variable"``; ``error`` is None when the run completed."""

    error: str | None = None


_DESCRIPTIONS: dict[tuple[str, int, int], FmuDescription] = {}


def describe(path: Path) -> FmuDescription:
    """:func:`~taylor_npc.fmi.description.describe_fmu`, read once per FMU file and process.

    Parsing a model description costs about 10 ms, as much as a short run of the
    native twins: the file is read again only when its mtime or size changed.
    """
    st = os.stat(path)
    key = (str(path), st.st_mtime_ns, st.st_size)
    if key not in _DESCRIPTIONS:
        _DESCRIPTIONS[key] = describe_fmu(path)
    return _DESCRIPTIONS[key]


#: FMU libraries loaded by fmpy and kept loaded between instances, by (extracted
#: folder, model identifier, instance name): fmpy's FMU2Slave costs 20-30 ms to make
#: (it loads the library and types its ~100 functions), as much as a short run, and
#: ``freeInstance`` would unload the library. An instance is still created with
#: ``fmi2Instantiate`` and ended with ``fmi2FreeInstance`` as before.
_SLAVES: dict[tuple[str, str, str], list[FMU2Slave]] = {}


class Instance:
    """One FMU instance: fmpy's FMU2Slave with names, captured log and status text."""

    def __init__(self, name: str, desc: FmuDescription):
        self.name = name
        self.desc = desc
        self.messages: list[str] = []
        self._setters: dict[tuple, list] = {}  # names -> what set_values calls
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        unzipped = extracted_folder(desc.path)
        self._library = (unzipped, desc.model_identifier, name)
        pooled = _SLAVES.get(self._library)
        if pooled and os.path.isdir(unzipped):  # not deleted since
            self.slave = pooled.pop()
        else:
            self.slave = FMU2Slave(
                guid=desc.guid,
                unzipDirectory=unzipped,
                modelIdentifier=desc.model_identifier,
                instanceName=name,
            )
        self.instantiated = False

    def instantiate(self) -> None:
        self.slave.instantiate(callbacks=self._callbacks, loggingOn=True)
        self.instantiated = True

    def _log(self, env, instance, status, category, message) -> None:
        label = STATUS[status] if 0 <= status < len(STATUS) else str(status)
        self.messages.append(f"[{label}] {message.decode(errors='replace')}")

    def last_message(self) -> str:
        errors = [m for m in self.messages if not m.startswith("[OK]")]
        return (errors or self.messages or [""])[-1]

    def vrs(self, names: list[str]) -> list[int]:
        return [self.desc.variables[n].vr for n in names]

    def set_values(self, values: dict[str, Any]) -> None:
        """Set variables of any FMI type by name: one call per type, in the order the
        types first occur, the value references of each set of names looked up once."""
        plan = self._setters.get(tuple(values))
        if plan is None:
            by_type: dict[str, tuple[list[int], list[int]]] = {}
            for i, n in enumerate(values):
                var = self.desc.variables[n]
                vrs, where = by_type.setdefault(var.type, ([], []))
                vrs.append(var.vr)
                where.append(i)
            plan = self._setters[tuple(values)] = [
                (t, (fmi2ValueReference * len(vrs))(*vrs), where)
                for t, (vrs, where) in by_type.items()]
        vals = list(values.values())
        slave = self.slave
        for t, vrs, where in plan:
            n = len(where)
            if t == "Real":
                _fmi(slave, "fmi2SetReal", slave.component, vrs, n,
                                  (fmi2Real * n)(*[float(vals[i]) for i in where]))
            elif t in ("Integer", "Enumeration"):
                _fmi(slave, "fmi2SetInteger", slave.component, vrs, n,
                                     (fmi2Integer * n)(*[int(vals[i]) for i in where]))
            elif t == "Boolean":
                _fmi(slave, "fmi2SetBoolean", slave.component, vrs, n,
                                     (fmi2Boolean * n)(*[bool(vals[i]) for i in where]))
            else:
                slave.setString([vrs[k] for k in range(n)], [str(vals[i]) for i in where])

    def function(self, name: str) -> int:
        """Address of the FMI function ``name`` in the FMU's library (for the kernel)."""
        found = self.slave.__dict__.setdefault("_npc_addresses", {})
        if name not in found:
            found[name] = ctypes.cast(getattr(self.slave.dll, name), ctypes.c_void_p).value
        return found[name]

    def free(self) -> None:
        """``fmi2FreeInstance``; the library stays loaded for the next instance."""
        if self.instantiated:
            self.instantiated = False
            self.slave.fmi2FreeInstance(self.slave.component)
            _SLAVES.setdefault(self._library, []).append(self.slave)


class InstanceCache:
    """FMU instances kept by one process between runs, reset instead of re-created.

    Loading an FMU's library through fmpy and instantiating it costs 20-30 ms, ten
    times a short run of the native twins. Pass one cache to every
    :func:`run_system` of a process (a study's worker does): a run that ended
    cleanly gives its instances back, and the next run of the same FMU file under
    the same instance name takes one through ``fmi2Reset``. FMI 2.0 defines the
    state after ``fmi2Reset`` as the state after ``fmi2Instantiate``, so every
    parameter can be set again; ``tests/cosim/test_engines.py`` checks that the
    shipped FMUs then record bitwise what a fresh instance records. An instance
    whose run failed is freed, and one whose ``fmi2Reset`` fails is replaced by a
    fresh one.

    The cache belongs to the process that filled it: a forked child starts empty
    (its copies of the parent's instances are left alone, not freed). Instances still
    cached are freed by :meth:`close`, or at exit.
    """

    def __init__(self) -> None:
        self._pid = os.getpid()
        self._idle: dict[tuple, list[Instance]] = {}
        self._fresh: dict[tuple, list[Instance]] = {}  # made by prime(), not used yet
        self._prepared: dict[tuple, _Prepared] = {}
        self.resets = 0
        self.created = 0
        self._finalizer = weakref.finalize(self, InstanceCache._free_all, self._idle,
                                           self._fresh)

    @staticmethod
    def _key(name: str, desc: FmuDescription) -> tuple:
        # describe() makes a new description when the file changed; a cached instance
        # holds its own, so the id is not reused while the instance is here
        return (name, id(desc), desc.guid)

    def _mine(self) -> None:
        if os.getpid() != self._pid:  # a forked child: the parent's instances are not ours
            self._finalizer.detach()
            self._pid, self._idle, self._fresh, self._prepared = os.getpid(), {}, {}, {}
            self._finalizer = weakref.finalize(self, InstanceCache._free_all, self._idle,
                                               self._fresh)

    def prime(self, name: str, desc: FmuDescription) -> None:
        """Instantiate an instance of ``desc`` named ``name`` now, for the next
        :meth:`take` (which hands it out as it is, without ``fmi2Reset``)."""
        self._mine()
        inst = Instance(name, desc)
        inst.instantiate()
        self.created += 1
        self._fresh.setdefault(self._key(name, desc), []).append(inst)

    def take(self, name: str, desc: FmuDescription) -> Instance:
        """An instantiated instance: a fresh one :meth:`prime` made, a cached one after
        ``fmi2Reset``, or a new one."""
        self._mine()
        fresh = self._fresh.get(self._key(name, desc))
        if fresh:
            return fresh.pop()
        idle = self._idle.get(self._key(name, desc), [])
        while idle:
            inst = idle.pop()
            inst.messages.clear()
            try:
                _fmi(inst.slave, "fmi2Reset", inst.slave.component)
            except FMICallException:
                inst.free()
                continue
            self.resets += 1
            return inst
        inst = Instance(name, desc)
        inst.instantiate()
        self.created += 1
        return inst

    def give_back(self, inst: Instance) -> None:
        """Keep ``inst`` (terminated cleanly) for a later run."""
        self._mine()
        self._idle.setdefault(self._key(inst.name, inst.desc), []).append(inst)

    def prepared(self, ex: "_Exchange", insts: list[Instance]) -> "_Prepared":
        """The ports and kernel loop of a run of these instances in this exchange, made
        by the first such run and kept for the next ones.

        A study's runs take the same instances back run after run; their ports (value
        references, buffers, the raw FMI functions) and the kernel's tables (function
        addresses, port lists, exchange orders) are the same each time. The entry holds
        the instances it was made for, so no other instance can take their identity
        while it exists; an instance freed since is never handed out again, so its
        entries are never found (and go when the table is cleared).
        """
        self._mine()
        key = (id(ex), tuple(insts))
        found = self._prepared.get(key)
        if found is None:
            if len(self._prepared) > 16:
                self._prepared.clear()
            found = self._prepared[key] = _Prepared(ex, insts)
        return found

    @staticmethod
    def _free_all(*tables: dict) -> None:
        for table in tables:
            for insts in table.values():
                for inst in insts:
                    try:
                        inst.free()
                    except Exception:  # noqa: BLE001 - at exit, an FMU that fails to free is moot
                        pass
            table.clear()

    def close(self) -> None:
        """Free every cached instance."""
        self._mine()
        InstanceCache._free_all(self._idle, self._fresh)


class _Prepared:
    """What :meth:`InstanceCache.prepared` keeps for one set of instances: the ports of
    the exchange and the kernel loop (rebound to each run's arrays)."""

    def __init__(self, ex: "_Exchange", insts: list[Instance]) -> None:
        self.ex, self.insts = ex, insts  # held: their ids are part of the key
        self.ports: list[RealPort] | None = None
        self.loop: Any = None
        self.loop_key: tuple | None = None


class RealPort:
    """A fixed set of Real variables of one instance, read or written with one C call.

    Buffers are allocated once; the raw ``fmi2GetReal``/``fmi2SetReal`` of the
    loaded library is called when fmpy exposes it (``FMU2Slave._functions``),
    the public ``getReal``/``setReal`` otherwise.  The values live in ``buf``.
    ``fmu`` (the instance's index), ``kind`` (:mod:`.kernel`'s GET_OUTPUT,
    GET_OTHER or SET) and ``columns`` (the cache column of each value) place the
    port in the exchange.
    """

    def __init__(self, inst: Instance, names: list[str], function: str, fmu: int = 0,
                 kind: int = 0, columns: list[int] | None = None):
        self.inst = inst
        self.names = list(names)
        self.function = function
        self.fmu, self.kind = fmu, kind
        self.columns = np.asarray(columns if columns is not None else [], dtype=np.intp)
        n = len(names)
        self.n = n
        self.vr_list = inst.vrs(names)
        self.vrs = (ctypes.c_uint * n)(*self.vr_list)
        self.buf = np.zeros(n)
        self._ptr = self.buf.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
        raw = getattr(inst.slave, "_functions", {}).get(function)
        self._raw = raw if getattr(inst.slave, "fmiCallLogger", None) is None else None

    def _check(self, status: int) -> None:
        if status > 1:
            raise FMICallException(function=self.function, status=status)

    def get(self) -> np.ndarray:
        if self._raw is not None:
            self._check(self._raw(self.inst.slave.component, self.vrs, self.n, self._ptr))
        else:
            self.buf[:] = self.inst.slave.getReal(self.vr_list)
        return self.buf

    def set(self, values: np.ndarray) -> None:
        self.buf[:] = values
        if self._raw is not None:
            self._check(self._raw(self.inst.slave.component, self.vrs, self.n, self._ptr))
        else:
            self.inst.slave.setReal(self.vr_list, self.buf.tolist())


@dataclass
class Plan:
    """The evaluation order of a system, computed from the declared dependencies.

    ``levels[n]`` maps a component to the outputs it provides at level n;
    ``feeds[(component, output)]`` lists the inputs that output is connected to.
    """

    levels: list[dict[str, list[str]]]
    feeds: dict[tuple[str, str], list[tuple[str, str]]]
    recorded: list[tuple[str, str]] = field(default_factory=list)


def plan(spec: SystemSpec, descs: dict[str, FmuDescription]) -> Plan:
    """Order the outputs by direct feedthrough; refuse algebraic loops.

    Raises
    ------
    AlgebraicLoopError
        Naming the variables of one cycle.
    """
    feeds: dict[tuple[str, str], list[tuple[str, str]]] = {}
    source_of: dict[tuple[str, str], tuple[str, str]] = {}
    for c in spec.connections:
        feeds.setdefault((c.src, c.output), []).append((c.dst, c.input))
        source_of[(c.dst, c.input)] = (c.src, c.output)
    # Node: (component, output) that is connected or recorded. Its predecessors: the
    # sources of the connected inputs it depends on directly.
    nodes = set(feeds) | {(a, b) for a, b in spec.record if descs[a].variables[b].causality == "output"}
    preds: dict[tuple[str, str], list[tuple[str, str]]] = {}
    for comp, out in nodes:
        deps = descs[comp].feedthrough.get(out, [])
        preds[(comp, out)] = [source_of[(comp, u)] for u in deps if (comp, u) in source_of]
    level: dict[tuple[str, str], int] = {}
    state: dict[tuple[str, str], int] = {}  # 1 visiting, 2 done

    def visit(n: tuple[str, str], stack: list[tuple[str, str]]) -> int:
        if state.get(n) == 2:
            return level[n]
        if state.get(n) == 1:
            cycle = stack[stack.index(n):] + [n]
            raise AlgebraicLoopError(
                "algebraic loop: " + " -> ".join(f"{a}.{b}" for a, b in cycle)
                + " (each output depends directly on the input fed by the one before)"
            )
        state[n] = 1
        preds.setdefault(n, [])
        lv = 0
        for p in preds[n]:
            lv = max(lv, visit(p, stack + [n]) + 1)
        state[n] = 2
        level[n] = lv
        return lv

    for n in sorted(nodes):
        visit(n, [])
    levels: list[dict[str, list[str]]] = [dict() for _ in range(max(level.values(), default=-1) + 1)]
    for (comp, out), lv in sorted(level.items()):
        levels[lv].setdefault(comp, []).append(out)
    return Plan(levels, feeds, list(spec.record))


@dataclass
class _Exchange:
    """The ports of a run and the two orders they are called in.

    ``ports`` are (component, names, kind, columns); ``gauss_seidel`` takes, level
    by level, the reads then the writes they feed, then the recorded variables that
    are not outputs; ``jacobi`` every read (and those recorded variables) before any
    write. ``columns`` names the cache column of every signal.
    """

    columns: list[tuple[str, str]]
    ports: list[tuple[str, list[str], int, list[int]]]
    gauss_seidel: list[int]
    jacobi: list[int]

    @property
    def names(self) -> list[str]:
        """``"component.variable"`` of each column."""
        names = self.__dict__.get("_names")
        if names is None:
            names = self.__dict__["_names"] = [f"{c}.{v}" for c, v in self.columns]
        return names


def _exchange(spec: SystemSpec, pl: Plan) -> _Exchange:
    from .kernel import GET_OTHER, GET_OUTPUT, SET

    out_names = [(c, o) for lv in pl.levels for c, outs in lv.items() for o in outs]
    seen = set(out_names)
    extra = [(c, v) for c, v in spec.record if (c, v) not in seen]
    columns = out_names + extra
    col = {cv: i for i, cv in enumerate(columns)}
    ports: list[tuple[str, list[str], int, list[int]]] = []
    gets, sets = [], []
    for lv in pl.levels:
        level_gets, level_sets = [], []
        for c, outs in lv.items():
            level_gets.append(len(ports))
            ports.append((c, list(outs), GET_OUTPUT, [col[(c, o)] for o in outs]))
        by_dst: dict[str, tuple[list[str], list[int]]] = {}
        for c, outs in lv.items():
            for o in outs:
                for dst, inp in pl.feeds.get((c, o), []):
                    names, idx = by_dst.setdefault(dst, ([], []))
                    names.append(inp)
                    idx.append(col[(c, o)])
        for dst, (names, idx) in by_dst.items():
            level_sets.append(len(ports))
            ports.append((dst, names, SET, idx))
        gets.append(level_gets)
        sets.append(level_sets)
    extra_by_comp: dict[str, tuple[list[str], list[int]]] = {}
    for c, v in extra:
        names, idx = extra_by_comp.setdefault(c, ([], []))
        names.append(v)
        idx.append(col[(c, v)])
    extras = []
    for c, (names, idx) in extra_by_comp.items():
        extras.append(len(ports))
        ports.append((c, names, GET_OTHER, idx))
    gauss_seidel = [p for g, s in zip(gets, sets) for p in g + s] + extras
    jacobi = [p for g in gets for p in g] + extras + [p for s in sets for p in s]
    return _Exchange(columns, ports, gauss_seidel, jacobi)


_LAYOUTS: dict[tuple, tuple[Plan, _Exchange]] = {}


def _layout(spec: SystemSpec, descs: dict[str, FmuDescription]) -> tuple[Plan, _Exchange]:
    """:func:`plan` and :func:`_exchange` of a system's structure, made once per process.

    The structure is what the two depend on: the components with their descriptions
    (each an object made once per file version, :func:`describe`) and steps, the
    connections and the record; a study's runs differ only in parameters.
    """
    key = (tuple((n, id(descs[n]), c.step) for n, c in spec.components.items()),
           tuple(spec.connections), tuple(spec.record))
    if key not in _LAYOUTS:
        pl = plan(spec, descs)
        _LAYOUTS[key] = (pl, _exchange(spec, pl))
    return _LAYOUTS[key]


def _times(start: float, stop: float, dt: float) -> list[float]:
    n_full = math.floor((stop - start) / dt + 1e-9)
    times = [start + k * dt for k in range(n_full + 1)]
    if stop - times[-1] > 1e-9 * dt:
        times.append(stop)
    return times


_TIME_POINTS: dict[tuple[float, float, float], tuple[tuple[float, ...], np.ndarray]] = {}


def _time_points(start: float, stop: float, dt: float) -> tuple[tuple[float, ...], np.ndarray]:
    """:func:`_times` as a tuple and as an array, made once per process for each
    (start, stop, step): every run of a study has the same (read-only, both)."""
    key = (start, stop, dt)
    found = _TIME_POINTS.get(key)
    if found is None:
        if len(_TIME_POINTS) > 64:
            _TIME_POINTS.clear()
        times = tuple(_times(start, stop, dt))
        array = np.array(times, dtype=np.float64)
        array.flags.writeable = False
        found = _TIME_POINTS[key] = (times, array)
    return found


_NOTED: list[str] = []


def _choose_engine(engine: str) -> str:
    """``"kernel"`` or ``"reference"``; ``"auto"`` falls back to the reference with one note."""
    from . import kernel

    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {', '.join(map(repr, ENGINES))}, got {engine!r}")
    if engine == "reference":
        return engine
    try:
        kernel.load()
    except kernel.KernelUnavailable as exc:
        if engine == "kernel":
            raise
        if str(exc) not in _NOTED:  # once per process and reason
            _NOTED.append(str(exc))
            print(f"taylor-npc: note: {exc}; the master runs its Python loop, several times "
                  "slower", file=sys.stderr)
        return "reference"
    return "kernel"


def run_system(spec: SystemSpec, stop: float | None = None, exchange: str = "gauss-seidel",
               engine: str = "auto", instances: InstanceCache | None = None,
               timing: bool = False) -> CosimResult:
    """Co-simulate ``spec``; see the module docstring.

    Parameters
    ----------
    spec : SystemSpec
        A validated system (:func:`taylor_npc.cosim.system.load_system`).
    stop : float, optional
        Override the experiment's stop time.
    exchange : {"gauss-seidel", "jacobi"}
        ``"gauss-seidel"`` (default): the feedthrough-ordered propagation of the
        module docstring.  ``"jacobi"``: after each step every output is read
        before any input is written, so a feedthrough output (the controller's
        torque) is evaluated with the inputs of the previous communication point;
        this is libcosim's fixed-step algorithm (``slave_simulator::do_step``
        reads the outputs right after ``fmi2DoStep``, the transfer follows), and
        is here to cross-check an SSP export against libcosim
        (``tests/test_ssp.py``).  Initialisation is Gauss-Seidel in both, as
        libcosim's initialisation iterations converge to it.
    engine : {"auto", "kernel", "reference"}
        Which loop takes the communication steps (module docstring, "Engines");
        both record the same values to the bit. ``"kernel"`` raises
        :class:`~taylor_npc.cosim.kernel.KernelUnavailable` where it is not built.
    instances : InstanceCache, optional
        Take the FMU instances from this cache and give them back after a clean run
        (module docstring, "Reuse"); without it every instance is created and freed.
    timing : bool
        Also measure the seconds spent inside each FMU's ``fmi2DoStep``,
        ``fmi2GetReal`` and ``fmi2SetReal`` (a clock read around every call: the
        native arm loop took about a third longer with it, docs/performance.md).

    Returns
    -------
    CosimResult
        ``t``, ``signals`` (every connected output and every recorded variable as
        ``"component.variable"``), ``info`` and ``error``. ``info`` holds
        ``wall_s`` (the whole call), ``steps`` (the ``fmi2DoStep`` rounds taken),
        ``engine`` and, with ``timing``, ``do_step_s``, ``get_s`` and ``set_s`` (by
        component), ``fmi_io_s`` (get and set, all components) and
        ``master_overhead_fraction`` (the share of ``wall_s`` outside the FMUs' calls).
    """
    from .kernel import SET

    if exchange not in ("gauss-seidel", "jacobi"):
        raise ValueError(f"exchange must be 'gauss-seidel' or 'jacobi', got {exchange!r}")
    jacobi = exchange == "jacobi"
    t_wall0 = time.perf_counter()
    engine = _choose_engine(engine)
    start, dt = spec.start, spec.step
    stop = spec.stop if stop is None else float(stop)
    descs = {name: describe(c.fmu) for name, c in spec.components.items()}
    _, ex = _layout(spec, descs)
    times, times_array = _time_points(start, stop, dt)
    data = np.full((len(times), len(ex.columns)), np.nan)
    cache = np.full(len(ex.columns), np.nan)
    names = list(spec.components)
    seconds = np.zeros((len(names), 3))  # doStep, getReal, setReal per component

    instances_: dict[str, Instance] = {}
    info: dict[str, Any] = {"engine": engine, "steps": 0}
    error: str | None = None
    rows = 0
    where = {"phase": "instantiate", "current": "", "t": start}
    try:
        for name in names:
            where["current"] = name
            if instances is not None:
                instances_[name] = instances.take(name, descs[name])
            else:
                instances_[name] = Instance(name, descs[name])
                instances_[name].instantiate()
        where["phase"] = "initialisation"
        for name, inst in instances_.items():
            where["current"] = name
            # fmpy's setupExperiment(startTime=start, stopTime=stop): no tolerance
            _fmi(inst.slave, "fmi2SetupExperiment", inst.slave.component, fmi2False, 0.0,
                 start, fmi2True, stop)
            inst.set_values(spec.components[name].parameters)
            _fmi(inst.slave, "fmi2EnterInitializationMode", inst.slave.component)
        prepared = (instances.prepared(ex, [instances_[n] for n in names])
                    if instances is not None else None)
        if prepared is not None and prepared.ports is not None:
            ports = prepared.ports
        else:
            index = {name: i for i, name in enumerate(names)}
            ports = [RealPort(instances_[c], pnames,
                              "fmi2SetReal" if kind == SET else "fmi2GetReal", index[c], kind, cols)
                     for c, pnames, kind, cols in ex.ports]
            if prepared is not None:
                prepared.ports = ports
        _exchange_ports(ports, ex.gauss_seidel, [True] * len(names), cache, where, None)
        for name, inst in instances_.items():
            where["current"] = name
            _fmi(inst.slave, "fmi2ExitInitializationMode", inst.slave.component)
        where["phase"] = "step"
        steps = [spec.components[n].step for n in names]
        loop = _kernel_loop if engine == "kernel" else _reference_loop
        rows = loop(instances_, names, steps, ports, ex, jacobi, times, cache, data,
                    seconds if timing else None, where, prepared, times_array)
        info["steps"] = len(times) - 1
    except FMICallException as exc:
        current = where["current"]
        inst = instances_.get(current)
        msg = inst.last_message() if inst else ""
        status = STATUS[exc.status] if 0 <= exc.status < len(STATUS) else str(exc.status)
        error = (f"{current} ({spec.components[current].fmu.name}): {exc.function} returned {status} "
                 f"during {where['phase']} at t = {where['t']:g}" + (f": {msg}" if msg else ""))
    except _NonFinite as exc:
        error = f"{exc.component}.{exc.variable} is not finite at t = {where['t']:g}"
    except (AlgebraicLoopError, ExtractionError):  # the cache's storage fault: not the run's
        raise
    except Exception as exc:  # instantiation failures and the like: one line, keep going
        error = f"{where['current']}: {type(exc).__name__} during {where['phase']}: {exc}"
    finally:
        for inst in instances_.values():
            clean = False
            try:
                if error is None and inst.instantiated:
                    _fmi(inst.slave, "fmi2Terminate", inst.slave.component)
                    clean = True
            except FMICallException:
                pass
            if clean and instances is not None:
                instances.give_back(inst)
            else:
                inst.free()
    if error is not None:
        rows = where.get("rows", rows)
        info["steps"] = where.get("steps", 0)
    t_arr = times_array[:rows].copy()
    # one copy of the record, column by column; each signal is one contiguous row of it
    by_column = np.ascontiguousarray(data[:rows].T)
    signals = dict(zip(ex.names, by_column))
    wall = time.perf_counter() - t_wall0
    info["wall_s"] = wall
    if timing:
        info["do_step_s"] = {n: float(seconds[i, 0]) for i, n in enumerate(names)}
        info["get_s"] = {n: float(seconds[i, 1]) for i, n in enumerate(names)}
        info["set_s"] = {n: float(seconds[i, 2]) for i, n in enumerate(names)}
        info["fmi_io_s"] = float(seconds[:, 1:].sum())
        info["master_overhead_fraction"] = (wall - float(seconds.sum())) / wall if wall > 0 else 0.0
    return CosimResult(t_arr, signals, info, error)


def _exchange_ports(ports: list[RealPort], order: list[int], due: list[bool], cache: np.ndarray,
                    where: dict, seconds: np.ndarray | None) -> None:
    """The reference engine's exchange: ``order``'s ports of the due FMUs, in Python."""
    from .kernel import GET_OUTPUT, SET

    for p in order:
        port = ports[p]
        if not due[port.fmu]:
            continue
        where["current"] = port.inst.name
        t0 = time.perf_counter() if seconds is not None else 0.0
        if port.kind == SET:
            port.set(cache[port.columns])
            if seconds is not None:
                seconds[port.fmu, 2] += time.perf_counter() - t0
            continue
        values = port.get()
        if seconds is not None:
            seconds[port.fmu, 1] += time.perf_counter() - t0
        if port.kind == GET_OUTPUT and not np.isfinite(values).all():
            raise _NonFinite(port.inst.name, port.names[int(np.argmin(np.isfinite(values)))])
        cache[port.columns] = values


def _reference_loop(instances: dict[str, Instance], names: list[str], steps: list[int],
                    ports: list[RealPort], ex: _Exchange, jacobi: bool, times: list[float],
                    cache: np.ndarray, data: np.ndarray, seconds: np.ndarray | None,
                    where: dict, prepared: "_Prepared | None" = None,
                    times_array: np.ndarray | None = None) -> int:
    """Steps 2-3 of the module docstring in Python; the rows recorded."""
    last = len(times) - 1
    insts = [instances[n] for n in names]
    for k, t in enumerate(times):
        where["t"], where["rows"], where["steps"] = t, k, k
        due = [k == last or k % m == 0 for m in steps]  # at the end every FMU has arrived
        _exchange_ports(ports, ex.jacobi if jacobi and k > 0 else ex.gauss_seidel, due, cache,
                        where, seconds)
        data[k] = cache
        where["rows"] = k + 1
        if k == last:
            break
        for i, inst in enumerate(insts):
            if due[i]:
                where["current"] = inst.name
                h = times[min(k + steps[i], last)] - t
                t0 = time.perf_counter() if seconds is not None else 0.0
                inst.slave.doStep(currentCommunicationPoint=t, communicationStepSize=h)
                if seconds is not None:
                    seconds[i, 0] += time.perf_counter() - t0
    return len(times)


def _kernel_loop(instances: dict[str, Instance], names: list[str], steps: list[int],
                 ports: list[RealPort], ex: _Exchange, jacobi: bool, times: list[float],
                 cache: np.ndarray, data: np.ndarray, seconds: np.ndarray | None,
                 where: dict, prepared: "_Prepared | None" = None,
                 times_array: np.ndarray | None = None) -> int:
    """Steps 2-3 of the module docstring in the compiled kernel; the rows recorded.

    With ``prepared`` (the same instances as an earlier run) the loop built then is
    rebound to this run's arrays; a loop that measures times is built afresh."""
    from . import kernel

    insts = [instances[n] for n in names]
    key = (tuple(steps), jacobi)
    points = times if times_array is None else times_array  # the kernel reads, never writes
    if (prepared is not None and seconds is None and prepared.loop is not None
            and prepared.loop_key == key):
        loop = prepared.loop
        loop.rebind(points, cache, data)
    else:
        loop = kernel.Loop(
            [(inst.slave.component, inst.function("fmi2DoStep"), inst.function("fmi2GetReal"),
              inst.function("fmi2SetReal"), m) for inst, m in zip(insts, steps)],
            [(p.fmu, p.kind, p.vrs, p.columns, p.buf) for p in ports],
            ex.gauss_seidel, ex.jacobi, jacobi, points, cache, data, timing=seconds is not None)
        if prepared is not None and seconds is None:
            prepared.loop, prepared.loop_key = loop, key
    try:
        while True:
            event = loop.run(loop.c.k + TICK_STEPS)
            if event != kernel.TICK:
                break
    finally:
        if seconds is not None:
            seconds += loop.seconds
    c = loop.c
    where["rows"], where["steps"] = c.rows, min(c.k, len(times) - 1)
    if event == kernel.END:
        return c.rows
    where["t"] = times[c.k]
    if event == kernel.STATUS:
        where["current"] = names[c.fmu]
        raise FMICallException(function=kernel.FUNCTIONS[c.function], status=c.status)
    port = ports[c.port]
    where["current"] = port.inst.name
    raise _NonFinite(port.inst.name, port.names[c.index])


class _NonFinite(Exception):
    def __init__(self, component: str, variable: str):
        super().__init__(f"{component}.{variable}")
        self.component, self.variable = component, variable
