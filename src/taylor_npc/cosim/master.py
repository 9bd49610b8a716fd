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
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import ctypes

import numpy as np
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    calloc,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    free,
)

from ..common.records import RunResult
from ..fmi.description import FmuDescription, describe_fmu
from ..fmi.extraction import extracted_folder
from .system import SystemSpec

__all__ = ["AlgebraicLoopError", "CosimResult", "Plan", "plan", "run_system"]

STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]


class AlgebraicLoopError(ValueError):
    """The connections and the FMUs' feedthrough form a cycle."""


@dataclass
class CosimResult(RunResult):
    """Recorded signals ``"component.variable"``; ``error`` is None when the run completed."""

    error: str | None = None


class Instance:
    """One FMU instance: fmpy's FMU2Slave with names, captured log and status text."""

    def __init__(self, name: str, desc: FmuDescription):
        self.name = name
        self.desc = desc
        self.messages: list[str] = []
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.slave = FMU2Slave(
            guid=desc.guid,
            unzipDirectory=extracted_folder(desc.path),
            modelIdentifier=desc.model_identifier,
            instanceName=name,
        )
        self.instantiated = False

    def _log(self, env, instance, status, category, message) -> None:
        label = STATUS[status] if 0 <= status < len(STATUS) else str(status)
        self.messages.append(f"[{label}] {message.decode(errors='replace')}")

    def last_message(self) -> str:
        errors = [m for m in self.messages if not m.startswith("[OK]")]
        return (errors or self.messages or [""])[-1]

    def vrs(self, names: list[str]) -> list[int]:
        return [self.desc.variables[n].vr for n in names]

    def set_values(self, values: dict[str, Any]) -> None:
        """Set variables of any FMI type by name."""
        by_type: dict[str, tuple[list[int], list[Any]]] = {}
        for n, v in values.items():
            var = self.desc.variables[n]
            vrs, vals = by_type.setdefault(var.type, ([], []))
            vrs.append(var.vr)
            vals.append(v)
        for t, (vrs, vals) in by_type.items():
            if t == "Real":
                self.slave.setReal(vrs, [float(v) for v in vals])
            elif t in ("Integer", "Enumeration"):
                self.slave.setInteger(vrs, [int(v) for v in vals])
            elif t == "Boolean":
                self.slave.setBoolean(vrs, [bool(v) for v in vals])
            else:
                self.slave.setString(vrs, [str(v) for v in vals])

    def real_port(self, names: list[str], function: str) -> "RealPort":
        return RealPort(self, names, function)

    def free(self) -> None:
        if self.instantiated:
            self.slave.freeInstance()
            self.instantiated = False


class RealPort:
    """A fixed set of Real variables of one instance, read or written with one C call.

    Buffers are allocated once; the raw ``fmi2GetReal``/``fmi2SetReal`` of the
    loaded library is called when fmpy exposes it (``FMU2Slave._functions``),
    the public ``getReal``/``setReal`` otherwise.  The values live in ``buf``.
    """

    def __init__(self, inst: Instance, names: list[str], function: str):
        self.inst = inst
        self.function = function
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


def run_system(spec: SystemSpec, stop: float | None = None, exchange: str = "gauss-seidel") -> CosimResult:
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

    Returns
    -------
    CosimResult
        ``t``, ``signals`` (every connected output and every recorded variable as
        ``"component.variable"``), ``info`` (timings) and ``error``.
    """
    if exchange not in ("gauss-seidel", "jacobi"):
        raise ValueError(f"exchange must be 'gauss-seidel' or 'jacobi', got {exchange!r}")
    jacobi = exchange == "jacobi"
    t_wall0 = time.perf_counter()
    start, dt = spec.start, spec.step
    stop = spec.stop if stop is None else float(stop)
    descs = {name: describe_fmu(c.fmu) for name, c in spec.components.items()}
    pl = plan(spec, descs)
    n_full = math.floor((stop - start) / dt + 1e-9)
    times = [start + k * dt for k in range(n_full + 1)]
    if stop - times[-1] > 1e-9 * dt:
        times.append(stop)
    # Signals: every connected or recorded output (cached at each level) and recorded others.
    out_names = [(c, o) for lv in pl.levels for c, outs in lv.items() for o in outs]
    extra = [(c, v) for c, v in spec.record if (c, v) not in set(out_names)]
    columns = out_names + extra
    col = {cv: i for i, cv in enumerate(columns)}
    data = np.full((len(times), len(columns)), np.nan)
    cache = np.full(len(columns), np.nan)
    get_plan = []  # per level: [(instance name, vrs, column indices)]
    for lv in pl.levels:
        get_plan.append([(c, descs[c].variables, outs, [col[(c, o)] for o in outs]) for c, outs in lv.items()])
    set_plan = {}  # (level, dst component) -> (input names, column indices)
    for li, lv in enumerate(pl.levels):
        for c, outs in lv.items():
            for o in outs:
                for dst, inp in pl.feeds.get((c, o), []):
                    names, idx = set_plan.setdefault((li, dst), ([], []))
                    names.append(inp)
                    idx.append(col[(c, o)])
    extra_by_comp: dict[str, tuple[list[str], list[int]]] = {}
    for c, v in extra:
        names, idx = extra_by_comp.setdefault(c, ([], []))
        names.append(v)
        idx.append(col[(c, v)])

    instances: dict[str, Instance] = {}
    info: dict[str, Any] = {"do_step_s": {}, "fmi_io_s": 0.0, "steps": 0}
    error: str | None = None
    k_done = -1
    phase = "instantiate"
    current = ""
    t_now = start
    try:
        for name in spec.components:
            current = name
            inst = Instance(name, descs[name])
            instances[name] = inst
            inst.slave.instantiate(callbacks=inst._callbacks, loggingOn=True)
            inst.instantiated = True
            info["do_step_s"][name] = 0.0
        phase = "initialisation"
        for name, inst in instances.items():
            current = name
            inst.slave.setupExperiment(startTime=start, stopTime=stop)
            inst.set_values(spec.components[name].parameters)
            inst.slave.enterInitializationMode()
        # One port (one C call) per component and level; then the inputs it feeds.
        levels_io = []
        for li, entries in enumerate(get_plan):
            gets = [(c, instances[c].real_port(outs, "fmi2GetReal"), outs, idx) for c, _, outs, idx in entries]
            sets = [
                (dst, instances[dst].real_port(names, "fmi2SetReal"), idx)
                for (lj, dst), (names, idx) in set_plan.items()
                if lj == li
            ]
            levels_io.append((gets, sets))
        extra_io = [(c, instances[c].real_port(names, "fmi2GetReal"), idx) for c, (names, idx) in extra_by_comp.items()]

        def read(gets, active: set[str]) -> None:
            nonlocal current
            for c, port, outs, idx in gets:
                if c in active:
                    current = c
                    values = port.get()
                    if not np.isfinite(values).all():
                        raise _NonFinite(c, outs[int(np.argmin(np.isfinite(values)))])
                    cache[idx] = values

        def write(sets, active: set[str]) -> None:
            nonlocal current
            for dst, port, idx in sets:
                if dst in active:
                    current = dst
                    port.set(cache[idx])

        def read_extra(active: set[str]) -> None:
            nonlocal current
            for c, port, idx in extra_io:
                if c in active:
                    current = c
                    cache[idx] = port.get()

        def propagate(active: set[str], jacobi: bool = False) -> None:
            t_io = time.perf_counter()
            if jacobi:  # every output as the step left it, then every input
                for gets, _ in levels_io:
                    read(gets, active)
                read_extra(active)
                for _, sets in levels_io:
                    write(sets, active)
            else:
                for gets, sets in levels_io:
                    read(gets, active)
                    write(sets, active)
                read_extra(active)
            info["fmi_io_s"] += time.perf_counter() - t_io

        everyone = set(instances)
        propagate(everyone)
        for name, inst in instances.items():
            current = name
            inst.slave.exitInitializationMode()
        phase = "step"
        steps = {name: c.step for name, c in spec.components.items()}
        last = len(times) - 1
        for k, t in enumerate(times):
            t_now = t
            # due at t_k: every m-th point; at the end every FMU has arrived at stop
            active = everyone if k == last else {c for c in instances if k % steps[c] == 0}
            propagate(active, jacobi=jacobi and k > 0)
            data[k] = cache
            k_done = k
            if k == last:
                break
            for name in active:
                current = name
                h = times[min(k + steps[name], last)] - t
                t0 = time.perf_counter()
                instances[name].slave.doStep(currentCommunicationPoint=t, communicationStepSize=h)
                info["do_step_s"][name] += time.perf_counter() - t0
            info["steps"] += 1
    except FMICallException as exc:
        inst = instances.get(current)
        msg = inst.last_message() if inst else ""
        status = STATUS[exc.status] if 0 <= exc.status < len(STATUS) else str(exc.status)
        error = (f"{current} ({spec.components[current].fmu.name}): {exc.function} returned {status} "
                 f"during {phase} at t = {t_now:g}" + (f": {msg}" if msg else ""))
    except _NonFinite as exc:
        error = f"{exc.component}.{exc.variable} is not finite at t = {t_now:g}"
    except AlgebraicLoopError:
        raise
    except Exception as exc:  # instantiation failures and the like: one line, keep going
        error = f"{current}: {type(exc).__name__} during {phase}: {exc}"
    finally:
        for inst in instances.values():
            try:
                if error is None and inst.instantiated:
                    inst.slave.terminate()
            except FMICallException:
                pass
            inst.free()
    n_rows = k_done + 1
    t_arr = np.array(times[:n_rows])
    signals = {f"{c}.{v}": data[:n_rows, i].copy() for i, (c, v) in enumerate(columns)}
    wall = time.perf_counter() - t_wall0
    info["wall_s"] = wall
    info["master_overhead_fraction"] = (wall - sum(info["do_step_s"].values())) / wall if wall > 0 else 0.0
    return CosimResult(t_arr, signals, info, error)


class _NonFinite(Exception):
    def __init__(self, component: str, variable: str):
        super().__init__(f"{component}.{variable}")
        self.component, self.variable = component, variable
