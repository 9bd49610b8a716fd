"""The FMUs in a process that is not Python: tests/c_host/fmi2_host.c, compiled with gcc
against fmpy's FMI 2 headers, dlopens the FMU binary with RTLD_LOCAL, instantiates,
steps and frees it, in an environment of PATH=/usr/bin:/bin only (the full environment
matrix of issue 11 is tests/test_fmu_portable.py)."""
import math
import subprocess
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from fmpy_tools import OK, Instance

ROOT = Path(__file__).resolve().parents[2]
STEPS, DT = 5, 1e-3

# Values set in initialisation mode (held for the whole run) and outputs read each step.
CASES = {
    "ArmController": ({"q1": 0.1, "q2": 0.1, "q_ref1": 0.2, "q_ref2": 0.15, "q_dot_ref1": 0.3},
                      ["tau1", "tau2", "q_hat1", "q_dot_hat2", "e1_1"]),
    "UnicycleController": ({"x": 0.0, "y": 4.0, "theta": -math.pi, "x_dot_ref": 15.0,
                            "theta_dot_ref": 4.0}, ["v", "w", "e_y"]),
    "ArmReference": ({}, ["r", "q_ref1", "q_dot_ref2", "q_ddot_ref1"]),
    "UnicycleReference": ({}, ["x_ref", "y_ref", "theta_ref", "x_dot_ref"]),
    "TwoLinkArm": ({"tau1": 150.0, "tau2": 30.0}, ["q1", "q2", "q_dot1", "q_dot2"]),
    "Unicycle": ({"v": 1.0, "w": 0.5}, ["x", "y", "theta"]),
}


def clean_environment() -> dict:
    return {"PATH": "/usr/bin:/bin"}


def run_host(host: Path, fmu: Path, workdir: Path, values: dict, outputs: list,
             steps: int = STEPS, dt: float = DT):
    """Run the C host on ``fmu``; return (stdout, returncode, rows, extracted dir)."""
    unzipped = workdir / fmu.stem
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(unzipped)
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    args = [str(host), str(unzipped / "binaries" / "linux64" / f"{fmu.stem}.so"),
            (unzipped / "resources").as_uri(), md.guid, str(steps), repr(dt)]
    args += [f"s:{vr[n]}={v!r}" for n, v in values.items()]
    args += [f"g:{vr[n]}" for n in outputs]
    proc = subprocess.run(args, capture_output=True, text=True, env=clean_environment(),
                          timeout=120)
    rows = []
    for line in proc.stdout.splitlines():
        if line.startswith("STEP "):
            fields = line.split()
            rows.append((int(fields[3]), int(fields[4]), [float(x) for x in fields[5:]]))
    return proc.stdout + proc.stderr, proc.returncode, rows, unzipped


def fmpy_rows(fmu: Path, values: dict, outputs: list, steps: int = STEPS, dt: float = DT):
    inst = Instance(fmu, "fmpy")
    assert inst.initialize(**values) == OK
    rows = []
    for k in range(steps):
        status = inst.step(k * dt, dt)
        rows.append((status, OK, inst.get(outputs)))
    inst.free()
    return rows


def test_stock_pythonfmu_binary_fails_in_a_c_host(c_host, tmp_path):
    """The problem the build fixes: an unpatched pythonfmu binary cannot be loaded."""
    from pythonfmu import FmuBuilder
    stock = FmuBuilder.build_FMU(ROOT / "benchmarks" / "FloorSlave.py", dest=tmp_path / "stock")
    out, rc, rows, _ = run_host(c_host, stock, tmp_path, {}, [])
    assert "DLOPEN_FAILED" in out and "_Py_NoneStruct" in out, out
    assert rows == []


@pytest.mark.parametrize("name", sorted(CASES))
def test_runs_in_c_host_as_in_fmpy(fmus, c_host, tmp_path, name, build_module):
    values, outputs = CASES[name]
    out, rc, rows, unzipped = run_host(c_host, fmus[name], tmp_path, values, outputs)
    assert rc == 0, out
    assert "INIT status=0" in out, out
    assert out.rstrip().endswith("FREED"), out
    assert "status=3" not in out and "status=4" not in out, out
    assert len(rows) == STEPS, out
    # The embedded interpreter used the FMU's own core and numpy.
    resources = (unzipped / "resources").resolve()
    assert f"taylor_npc from {resources}/npc_fmu_" in out, out
    assert f"from {resources}/python/site-packages/numpy" in out, out
    expected = fmpy_rows(fmus[name], values, outputs)
    assert rows == expected  # bitwise: same code, same doubles, other host


def test_bad_value_in_c_host_fails_initialisation_and_frees(fmus, c_host, tmp_path):
    out, rc, rows, _ = run_host(c_host, fmus["ArmController"], tmp_path, {"h": -1.0},
                                ["tau1"], steps=1)
    assert rc == 0, out
    assert "INIT status=3" in out and rows == [], out
    errors = [line for line in out.splitlines() if line.startswith("LOG") and "status=3" in line]
    assert len(errors) == 1, out
    assert "fmi2ExitInitializationMode" in errors[0], errors
    assert "h must be a finite number > 0" in errors[0], errors
    assert out.rstrip().endswith("FREED"), out


def test_host_exiting_without_dlclose_never_aborts(fmus, c_host, tmp_path):
    """pythonfmu 0.7.0 freed its interpreter state twice at exit unless the host called
    dlclose (an abort about one run in five); the project's export library never
    finalises the interpreter. The C host here never calls dlclose."""
    values, outputs = CASES["ArmController"]
    for run in range(10):
        out, rc, rows, _ = run_host(c_host, fmus["ArmController"], tmp_path / str(run),
                                    values, outputs, steps=2)
        assert rc == 0, f"run {run}: {out}"
        assert out.rstrip().endswith("FREED"), out


def test_two_fmus_in_closed_loop_in_one_c_process(fmus, tmp_path):
    """ArmController and TwoLinkArm share one non-Python process (one embedded
    interpreter, two pythonfmu libraries); the loop equals the same exchange in fmpy."""
    import fmpy
    headers = Path(fmpy.__file__).parent / "c-code"
    host = tmp_path / "loop_host"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", f"-I{headers}",
                    str(ROOT / "tests" / "c_host" / "fmi2_loop_host.c"), "-o", str(host),
                    "-ldl"], check=True)
    args, vrs = [str(host)], {}
    for name in ("ArmController", "TwoLinkArm"):
        unzipped = tmp_path / name
        with zipfile.ZipFile(fmus[name]) as zf:
            zf.extractall(unzipped)
        md = read_model_description(str(fmus[name]))
        vrs[name] = {v.name: v.valueReference for v in md.modelVariables}
        args += [str(unzipped / "binaries" / "linux64" / f"{name}.so"),
                 (unzipped / "resources").as_uri(), md.guid]
    y, tau = ["q1", "q2", "q_dot1", "q_dot2"], ["tau1", "tau2"]
    n = 300
    args += [str(n), repr(DT)]
    args += [str(vrs["ArmController"][v]) for v in y + tau]
    args += [str(vrs["TwoLinkArm"][v]) for v in tau + y]
    for run in range(3):
        proc = subprocess.run(args, capture_output=True, text=True, env=clean_environment(),
                              timeout=120)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert proc.stdout.rstrip().endswith("FREED"), proc.stdout
    result = [float(x) for x in next(line for line in proc.stdout.splitlines()
                                     if line.startswith("RESULT")).split()[1:]]

    ctl, arm = Instance(fmus["ArmController"], "ctl"), Instance(fmus["TwoLinkArm"], "arm")
    assert ctl.initialize() == OK and arm.initialize() == OK
    for k in range(n):
        x = arm.get(y)
        ctl.set(**dict(zip(y, x)))
        u = ctl.get(tau)
        arm.set(**dict(zip(tau, u)))
        assert ctl.step(k * DT, DT) == OK and arm.step(k * DT, DT) == OK
    expected = arm.get(y) + u
    ctl.free()
    arm.free()
    assert result == expected
