"""Run an SSP package with libcosim (libcosimpy) and save the recorded trajectories.

Usage::

    python tests/libcosim_runner.py SYSTEM.ssp STEP STOP OUT.npz comp.var [comp.var ...]

Run in a subprocess by the tests: libcosim aborts the process on some malformed
inputs (seen with libcosimpy 0.0.6 on an SSD without OSP's fixed-step annotation), and
an abort must fail one test, not take pytest down.  ``OUT.npz`` holds ``t`` (the
communication points after each step, s) and one array per variable; row k is the value
libcosim's last-value observer reports after step k + 1 (libcosim's t = 0 values are
not observable through libcosimpy before the first step).
"""
from __future__ import annotations

import sys

import numpy as np
from libcosimpy.CosimEnums import CosimVariableType
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver


def run(ssp: str, step: float, stop: float, names: list[str]) -> dict[str, np.ndarray]:
    log_output_level(CosimLogLevel.WARNING)  # its debug log names every FMI call
    step_ns = round(step * 1e9)
    n_steps = round(stop / step)
    execution = CosimExecution.from_ssp_file(ssp, step_size=step_ns)
    slaves = {info.name.decode(): info.index for info in execution.slave_infos()}
    refs: dict[int, tuple[list[int], list[str]]] = {}
    for name in names:
        comp, _, var = name.partition(".")
        if comp not in slaves:
            raise SystemExit(f"libcosim: no slave {comp!r} (slaves: {', '.join(slaves)})")
        index = slaves[comp]
        by_name = {v.name.decode(): v for v in execution.slave_variables(index)}
        if var not in by_name or by_name[var].type != CosimVariableType.REAL.value:
            raise SystemExit(f"libcosim: {comp} has no Real variable {var!r}")
        vrs, keys = refs.setdefault(index, ([], []))
        vrs.append(by_name[var].reference)
        keys.append(name)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    t = np.empty(n_steps)
    out = {name: np.empty(n_steps) for name in names}
    for k in range(n_steps):
        if not execution.step(1):
            raise SystemExit(f"libcosim: step {k + 1} failed")
        t[k] = (k + 1) * step
        for index, (vrs, keys) in refs.items():
            for key, value in zip(keys, observer.last_real_values(index, vrs)):
                out[key][k] = value
    return {"t": t, **out}


def main(argv: list[str]) -> int:
    ssp, step, stop, out, *names = argv
    np.savez(out, **run(ssp, float(step), float(stop), names))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
