"""ecos (ecospy) as a third co-simulation master: the exported SSP package run by ecos
against our master on the same FMUs, with the exported parameters applied.

ecos runs in a subprocess (``tests/ecos_runner.py``), as libcosim does
(``test_ssp.py``): a crash inside it must fail a test, not end pytest.

What ecos applies
-----------------
ecos 0.7.2 merges the SSD's inline parameter sets *of the same name* across components
and applies one only when ``init(parameter_set=NAME)`` names it; a plain ``init()``
applies none (``src/ecos/simulation.cpp``).  The export names every component's set
:data:`~taylor_npc.cosim.ssp.PARAMETER_SET`, so one name applies them all;
``test_ecos_init_without_the_set_runs_the_fmu_defaults`` pins down the plain ``init()``.

The ordering, the observation point and the tolerance
-----------------------------------------------------
ecos' fixed-step algorithm is Jacobi, as libcosim's: every FMU steps with the inputs of
the previous communication point, then the outputs are transferred.  So the trajectories
are those of ``run_system(..., exchange="jacobi")``.  After the transfer ecos sets the new
inputs and reads the outputs again, so the torque ``get_real("controller::tau1")``
reports after a step is the law evaluated with the *new* measurement, not the torque the
plant was given; the plant's input ``plant.tau1`` is that torque, and is compared with
our ``controller.tau1``.  Time: ecos adds the step to a double, as our master computes
``start + k * dt``.  Observed on the arm: at most 3.5e-15 of each signal's largest
magnitude.  ``RTOL = 1e-12`` of it (the issue's limit) is far below anything structural:
the printed R = 1e-8 instead of the exported 1e-12 changes the positions by 0.45 to 1.5
of their magnitude within 0.2 s (``test_ecos_parameters_change_the_run``).

Not compared: a multirate system.  ecos transfers and sets every connection at every base
step, also into a component that steps only every m-th (``fixed_step_algorithm.cpp``,
``simulation.cpp``), so a decimated controller reads a measurement of its own step time,
not libcosim's (whose ordering ``exchange="jacobi"`` reproduces, ``test_ssp.py``): on the
arm with the controller at 2 ms the two differ by 5e-2 of q1 within 0.2 s.  That is
ecos' ordering, not the package's: the step size hint it reads is the one libcosim runs.
"""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import report

pytest.importorskip("fmpy")

ROOT = Path(__file__).resolve().parents[2]
SYSTEMS = ROOT / "studies" / "systems"
RUNNER = Path(__file__).resolve().parents[1] / "ecos_runner.py"
HANG_GUARD = 900  # s; a hung subprocess fails, a slow one on a loaded machine does not
RTOL = 1e-12  # of each signal's largest magnitude; see the module docstring
STOP = 0.2  # s: 200 steps, enough for any parameter to show (module docstring)
#: Recorded in ecos -> the master's signal it is compared with (module docstring).
ARM = {"plant.q1": "plant.q1", "plant.q2": "plant.q2", "plant.q_dot1": "plant.q_dot1",
       "plant.q_dot2": "plant.q_dot2", "plant.tau1": "controller.tau1", "plant.tau2": "controller.tau2"}
TBB = "libtbb.so.12"


def _ecospy():
    """Import ecospy, or skip saying what is missing; as root (where ``make toolchains``,
    run by ``make test``, installs Debian's libtbb12) a missing library fails instead."""
    try:
        import ecospy
    except OSError as exc:  # ctypes cannot load the bundled libecosc.so
        message = f"ecospy cannot load its library ({exc}): install libtbb12 (`make toolchains` does, as root)"
        if TBB in str(exc) and os.geteuid() == 0:
            pytest.fail(message)
        pytest.skip(message)
    except ImportError:
        pytest.skip("ecospy not installed (pip install -e '.[dev]')")
    return ecospy


@pytest.fixture(scope="module")
def ecospy():
    return _ecospy()


def system_data(name: str, fmus: dict) -> dict:
    data = yaml.safe_load((SYSTEMS / f"{name}.yaml").read_text())
    data["fmu_dir"] = str(next(iter(fmus.values())).parent)
    return data


def load(data: dict, overrides: dict | None = None):
    from taylor_npc.cosim.system import system_from_dict

    return system_from_dict(data, SYSTEMS / "arm.yaml", overrides=overrides)


def ecos(ssp: Path, step: float, stop: float, names: list[str], out: Path,
         parameter_set: str | None = None) -> dict:
    flag = [] if parameter_set is None else ["--parameter-set", parameter_set]
    proc = subprocess.run([sys.executable, str(RUNNER), *flag, str(ssp), repr(step), repr(stop), str(out), *names],
                          check=False, capture_output=True, text=True, timeout=HANG_GUARD)
    assert proc.returncode == 0, f"ecos runner exited {proc.returncode}:\n{proc.stderr[-3000:]}"
    with np.load(out) as z:
        return {k: z[k] for k in z.files}


def max_rel_diff(ours, theirs: dict, pairs: dict) -> dict:
    """``{ecos name: max |ours - theirs| / max |ours|}``; row k of ``theirs`` is ours at k + 1."""
    out = {}
    for theirs_name, ours_name in pairs.items():
        a, b = ours.signals[ours_name][1:], theirs[theirs_name]
        assert a.shape == b.shape, theirs_name
        out[theirs_name] = float(np.max(np.abs(a - b)) / max(np.max(np.abs(a)), 1e-300))
    return out


def fmu_defaults(spec):
    """``spec`` with no parameter set: every FMU at its own start values."""
    bare = spec.with_parameters({})
    for comp in bare.components.values():
        comp.parameters = {}
    return bare


@pytest.fixture(scope="module")
def arm(fmus, ecospy, tmp_path_factory):
    """The shipped arm (tight R) exported once and run by ecos with the parameter set."""
    from taylor_npc.cosim.ssp import PARAMETER_SET, export_ssp

    d = tmp_path_factory.mktemp("ecos")
    spec = load(system_data("arm", fmus))
    ssp = export_ssp(spec, d / "arm.ssp")
    names = [*ARM, "controller.R_11", "controller.R_22"]
    theirs = ecos(ssp, spec.step, STOP, names, d / "arm.npz", PARAMETER_SET)
    return spec, ssp, theirs


def test_ecos_matches_master_with_the_tight_R(arm):
    from taylor_npc.cosim.master import run_system

    spec, _, theirs = arm
    assert spec.components["controller"].parameters["R_11"] == 1e-12
    np.testing.assert_array_equal(theirs["controller.R_11"], 1e-12)  # the set reached the FMU
    np.testing.assert_array_equal(theirs["controller.R_22"], 1e-12)
    ours = run_system(spec, stop=STOP, exchange="jacobi")
    assert ours.error is None
    np.testing.assert_allclose(theirs["t"], ours.t[1:], rtol=0, atol=1e-12)
    diffs = max_rel_diff(ours, theirs, ARM)
    report("arm: ecos vs master (jacobi), max |diff| / max |signal|", {k: f"{v:.1e}" for k, v in diffs.items()})
    for name, d in diffs.items():
        assert d <= RTOL, f"{name}: {d:.3e}"


def test_ecos_parameters_change_the_run(arm):
    """The comparison above could not pass with the FMUs' defaults (R = 1e-8)."""
    from taylor_npc.cosim.master import run_system

    spec, _, theirs = arm
    nominal = run_system(fmu_defaults(spec), stop=STOP, exchange="jacobi")
    effect = max_rel_diff(nominal, theirs, ARM)
    report("arm: ecos (tight R) vs master with the FMU defaults, max |diff| / max |signal|",
           {k: f"{v:.1e}" for k, v in effect.items()})
    assert min(effect["plant.q1"], effect["plant.q2"]) > 1e6 * RTOL


def test_ecos_init_without_the_set_runs_the_fmu_defaults(arm, tmp_path):
    """ecos' plain ``init()`` applies no parameter set (module docstring): the run is the
    master's with every FMU at its defaults. If a later ecos applies the only set by
    default, this fails, and docs/fmus.md can drop the ``parameter_set`` it asks for."""
    from taylor_npc.cosim.master import run_system

    spec, ssp, _ = arm
    theirs = ecos(ssp, spec.step, STOP, [*ARM, "controller.R_11"], tmp_path / "plain.npz")
    np.testing.assert_array_equal(theirs["controller.R_11"], 1e-8)
    nominal = run_system(fmu_defaults(spec), stop=STOP, exchange="jacobi")
    for name, d in max_rel_diff(nominal, theirs, ARM).items():
        assert d <= RTOL, f"{name}: {d:.3e}"


def test_ecos_applies_set_values_of_every_type(fmus, ecospy, tmp_path):
    """The payload (Real, fixed) and integral action (Boolean, fixed), written by the CLI's
    --set into two components' sets of the one name: ecos applies both."""
    from taylor_npc.cli import main as cli_main
    from taylor_npc.cosim.master import run_system
    from taylor_npc.cosim.ssp import PARAMETER_SET

    src = tmp_path / "arm.yaml"
    data = system_data("arm", fmus)
    src.write_text(yaml.safe_dump(data))
    ssp = tmp_path / "arm-payload.ssp"
    sets = ["plant.delta_m2=5.0", "controller.integral=true"]
    assert cli_main(["export-ssp", str(src), "--out", str(ssp), "--quiet",
                     *[arg for s in sets for arg in ("--set", s)]]) == 0
    overrides = {"plant.delta_m2": 5.0, "controller.integral": True}
    theirs = ecos(ssp, 0.001, STOP, list(ARM), tmp_path / "payload.npz", PARAMETER_SET)
    ours = run_system(load(data, overrides), stop=STOP, exchange="jacobi")
    for name, d in max_rel_diff(ours, theirs, ARM).items():
        assert d <= RTOL, f"{name}: {d:.3e}"
    without = run_system(load(data), stop=STOP, exchange="jacobi")
    effect = max_rel_diff(without, theirs, ARM)
    report("arm: payload + integral action vs without, in ecos, max |diff| / max |signal|",
           {k: f"{v:.1e}" for k, v in effect.items()})
    assert effect["plant.q2"] > 1e6 * RTOL

