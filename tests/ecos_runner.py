"""Run an SSP package with ecos (ecospy) and save the recorded trajectories.

Usage::

    python tests/ecos_runner.py [--parameter-set NAME] SYSTEM.ssp STEP STOP OUT.npz comp.var [...]

``STEP`` is ecos' fixed base step (``EcosSimulation(step_size=)``: ecos takes none from
the SSD); ``--parameter-set`` is passed to ``init``, which applies the SSD's parameter
values of that name and, without it, none.

Run in a subprocess by the tests, as ``tests/libcosim_runner.py`` is: a crash of ecos or
of an FMU inside it must fail one test, not take pytest down.  ``OUT.npz`` holds ``t``
(ecos' time after each step, s) and one array per variable; row k is the value ecos
reports after step k + 1 (``get_real("comp::var")``).

The FMUs are loaded in-process (ecos' file resolver, for a ``source`` that is a file
of the package); ecospy's bundled ``proxyfmu`` executable, which ships without its
execute bit, is started only for ``proxyfmu://`` sources, which the export never writes.
"""
from __future__ import annotations

import os
import sys
import tempfile

import numpy as np
from ecospy import EcosLib, EcosSimulation


def run(ssp: str, step: float, stop: float, names: list[str],
        parameter_set: str | None = None) -> dict[str, np.ndarray]:
    EcosLib.set_log_level("warn")  # its info log names every instance and connection
    n_steps = round(stop / step)
    sim = EcosSimulation(step_size=step, ssp_path=ssp)
    ids = []
    for name in names:
        comp, _, var = name.partition(".")
        ids.append(f"{comp}::{var}")
    if not sim.init(parameter_set=parameter_set):
        raise SystemExit(f"ecos: init failed: {EcosLib.get_last_error()}")
    t = np.empty(n_steps)
    out = {name: np.empty(n_steps) for name in names}
    for k in range(n_steps):
        t[k] = sim.step(1)
        for name, ident in zip(names, ids):
            try:
                out[name][k] = sim.get_real(ident)
            except Exception as exc:  # noqa: BLE001 -- ecospy raises a bare Exception naming the variable
                raise SystemExit(f"ecos: {ident}: {exc}") from None
    sim.terminate()
    return {"t": t, **out}


def main(argv: list[str]) -> int:
    parameter_set = None
    if argv[:1] == ["--parameter-set"]:
        parameter_set, argv = argv[1], argv[2:]
    ssp, step, stop, out, *names = argv
    # The host unzips each FMU under $TMPDIR and removes it in destructors that
    # os._exit below skips (190 MB left per run): unzip next to OUT, in the test's folder.
    os.environ["TMPDIR"] = tempfile.mkdtemp(dir=os.path.dirname(os.path.abspath(out)))
    np.savez(out, **run(ssp, float(step), float(stop), names, parameter_set))
    return 0


if __name__ == "__main__":
    status = main(sys.argv[1:])
    sys.stdout.flush()
    sys.stderr.flush()
    # The results are on disk; skip the exit-time destructors, as tests/libcosim_runner.py
    # does (pythonfmu 0.7.0 can abort at interpreter exit): a crash during the run still
    # fails (no npz), one after it does not.
    os._exit(status)
