"""Run an SSP package with libcosim (libcosimpy) and save the recorded trajectories.

Usage::

    python tests/libcosim_runner.py [--step-from-ssd] SYSTEM.ssp STEP STOP OUT.npz comp.var [...]

``STEP`` is passed to ``CosimExecution.from_ssp_file(..., step_size=)``; with
``--step-from-ssd`` it is not, and libcosim takes the base step from the SSD's OSP
annotation (``STEP`` then only counts the steps to ``STOP``).

Run in a subprocess by the tests: libcosim aborts the process on some malformed
inputs (seen with libcosimpy 0.0.6 on an SSD without OSP's fixed-step annotation), and
an abort must fail one test, not take pytest down.  ``OUT.npz`` holds ``t`` (the
communication points after each step, as libcosim's status reports them, s) and one
array per variable; row k is the value
libcosim's last-value observer reports after step k + 1 (libcosim's t = 0 values are
not observable through libcosimpy before the first step).
"""
from __future__ import annotations

import os
import sys
import tempfile

import numpy as np
from libcosimpy.CosimEnums import CosimVariableType
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver


def run(ssp: str, step: float, stop: float, names: list[str], step_from_ssd: bool = False) -> dict[str, np.ndarray]:
    log_output_level(CosimLogLevel.WARNING)  # its debug log names every FMI call
    n_steps = round(stop / step)
    if step_from_ssd:
        execution = CosimExecution.from_ssp_file(ssp)
    else:
        execution = CosimExecution.from_ssp_file(ssp, step_size=round(step * 1e9))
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
        t[k] = execution.status().current_time * 1e-9
        for index, (vrs, keys) in refs.items():
            for key, value in zip(keys, observer.last_real_values(index, vrs)):
                out[key][k] = value
    return {"t": t, **out}


def main(argv: list[str]) -> int:
    step_from_ssd = argv[:1] == ["--step-from-ssd"]
    ssp, step, stop, out, *names = argv[1:] if step_from_ssd else argv
    # The host unzips each FMU under $TMPDIR and removes it in destructors that
    # os._exit below skips (190 MB left per run): unzip next to OUT, in the test's folder.
    os.environ["TMPDIR"] = tempfile.mkdtemp(dir=os.path.dirname(os.path.abspath(out)))
    np.savez(out, **run(ssp, float(step), float(stop), names, step_from_ssd))
    return 0


if __name__ == "__main__":
    status = main(sys.argv[1:])
    sys.stdout.flush()
    sys.stderr.flush()
    # The results are complete on disk; skip the exit-time destructors. pythonfmu 0.7.0
    # releases its interpreter twice at exit (a static shared_ptr, then an
    # __attribute__((destructor))), which corrupts the heap: with FMUs built before the
    # fix from branch `fmu` (eb89510, an atexit shim in libnpc_pyglobal.so) this runner
    # aborted once in about 36 runs ("corrupted double-linked list", status -6, the npz
    # already written). The exit path has its own test (test_fmu_c_host.py); here a
    # crash *during* the run still fails (no npz), one after it does not.
    os._exit(status)
