"""FMI Cross-Check packages (issue 14, point 5): written by the real command from FMUs
built by the real build, checked by fmpy's own cross-check code (validate_vendor_repo),
simulated back by fmpy with the importer's call, and compared with the reference."""
import math
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fmpy")
from fmpy.cross_check.validate_vendor_repo import validate_test_fmu  # noqa: E402

from taylor_npc.fmi import cross_check as xc  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
# fmpy 0.3.32's cross-check code imports scipy.ndimage.filters (deprecated in scipy);
# one xdist worker runs this module: its module-scoped packages are built once
pytestmark = [pytest.mark.filterwarnings("ignore:Please import `m:DeprecationWarning"),
              pytest.mark.xdist_group("cross_check")]


@pytest.fixture(scope="module")
def signals():
    return {kind: xc.loop_signals(kind) for kind in xc.LOOPS}


@pytest.fixture(scope="module")
def light_fmus(tmp_path_factory, fmu_cache):
    """Every light pythonfmu FMU (the self-contained ones exceed the cross-check's 10 MB),
    built by the real build (once for all sessions: the FMU cache)."""
    pytest.importorskip("pythonfmu")
    from taylor_npc.fmi.build import build_all

    return {p.stem: p for p in build_all(tmp_path_factory.mktemp("light"), light=True,
                                         cache=fmu_cache)}


@pytest.fixture(scope="module")
def tree(tmp_path_factory, light_fmus, signals):
    """Packages of every light pythonfmu FMU, checked once for the module."""
    out = tmp_path_factory.mktemp("xc")
    packages = []
    for fmu in light_fmus.values():
        packages += xc.write_package(fmu, out, signals)
    return out, packages, xc.check(out, packages)


def test_every_fmu_gets_a_valid_package_that_fmpy_simulates_back_onto_its_reference(
        tree, light_fmus):
    out, packages, report = tree
    assert report.problems == []
    assert sorted(p.model for p in packages) == sorted(light_fmus)
    assert report.fmu_count == len(packages)
    assert report.result_count == len(packages)  # fmpy simulated every linux64 package
    for package in packages:
        assert package.path.parts[-6:] == ("2.0", "cs", "linux64", "taylor-npc",
                                           xc.taylor_npc.__version__, package.name)
        assert package.name == package.model + "_py" and package.kind == "light"
        assert validate_test_fmu(str(package.path)) == []
        files = {f.name for f in package.path.iterdir()}
        has_inputs = package.model not in ("ArmReference", "UnicycleReference")
        expected = {f"{package.name}{s}" for s in (".fmu", "_ref.csv", "_ref.opt")}
        expected |= {"ReadMe.md"} | ({f"{package.name}_in.csv"} if has_inputs else set())
        assert files == expected
        assert (out / "results" / "2.0" / "cs" / "linux64" / "FMPy").is_dir()
    # The Python FMUs run the very code of the reference: fmpy's result is the reference
    # to rounding, far inside fmpy's 10 % band.
    assert max(report.deviation.values()) <= 1e-12


def test_the_references_are_the_closed_loop_they_were_fed_from(tree, signals):
    """TwoLinkArm fed the loop's torques reproduces the loop's joint angles (plant output
    at t_(k+1) after doStep with tau(t_k)); the controller's torque is not constant."""
    out, packages, _ = tree
    arm = next(p for p in packages if p.model == "TwoLinkArm")
    ref = xc._read_csv(arm.path / "TwoLinkArm_py_ref.csv")
    loop = signals["arm"]
    np.testing.assert_allclose(ref["q1"], loop["q1"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ref["q_dot2"], loop["q_dot2"], rtol=0, atol=1e-9)
    ctrl = next(p for p in packages if p.model == "ArmController")
    tau = xc._read_csv(ctrl.path / "ArmController_py_ref.csv")["tau1"]
    assert np.ptp(tau) > 1.0 and np.all(np.isfinite(tau))


def test_a_wrong_reference_fails_fmpys_band_check(tree, tmp_path):
    out, packages, _ = tree
    package = next(p for p in packages if p.model == "ArmReference")
    copy = tmp_path / "repo"
    target = copy / package.path.relative_to(out)
    shutil.copytree(package.path, target)
    ref = target / f"{package.name}_ref.csv"
    lines = ref.read_text().splitlines()
    header = lines[0].split(",")
    col = header.index('"q_ref1"')
    bad = [lines[0]]
    for line in lines[1:]:
        fields = line.split(",")
        fields[col] = repr(float(fields[col]) + 10.0)  # far outside the band
        bad.append(",".join(fields))
    ref.write_text("\n".join(bad) + "\n")
    moved = xc.Package(package.model, package.name, package.platform, package.kind, target)
    report = xc.check(copy, [moved])
    assert len(report.problems) == 1 and '"q_ref1"' in report.problems[0]
    result = next((copy / "results").rglob(package.name))
    assert {f.name for f in result.iterdir()} == {"failed", f"{package.name}_out.csv"}
    assert report.deviation[str(target)] > 0.5


def test_fmpys_size_rule_is_enforced(tree, tmp_path):
    out, packages, _ = tree
    package = next(p for p in packages if p.model == "TwoLinkArm")
    target = tmp_path / package.path.relative_to(out)
    shutil.copytree(package.path, target)
    with open(target / f"{package.name}_in.csv", "a") as f:
        f.write("".join(f"{2 + k * 1e-3!r},0,0\n" for k in range(100_000)))
    problems = validate_test_fmu(str(target))
    assert len(problems) == 1 and "larger than 1 MB" in problems[0]


def test_cli_writes_and_checks_the_tree(tmp_path, light_fmus):
    out = tmp_path / "xc"
    picked = [str(light_fmus["ArmReference"]), str(light_fmus["Unicycle"])]
    proc = subprocess.run([sys.executable, "-m", "taylor_npc", "cross-check", "--out",
                           str(out), "--fmu-files", *picked], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "2 FMU folders, 2 results, 0 problems" in proc.stdout
    assert (out / "fmus/2.0/cs/linux64/taylor-npc" / xc.taylor_npc.__version__ /
            "Unicycle_py" / "Unicycle_py_in.csv").is_file()


def test_cli_names_an_fmu_it_cannot_package(tmp_path, build_module, fmu_cache):
    pytest.importorskip("pythonfmu")
    fmu = build_module.build_fmu(ROOT / "tests" / "fmus" / "NanSource.py", tmp_path / "f",
                                 light=True, cache=fmu_cache)
    broken = tmp_path / "Broken.fmu"
    broken.write_bytes(b"not a zip")
    for argv, needle in (([str(fmu)], "NanSource: no Python twin"),
                         ([str(tmp_path / "missing.fmu")], "missing.fmu: not an FMU"),
                         ([str(broken)], "Broken.fmu: cannot read the FMU")):
        proc = subprocess.run([sys.executable, "-m", "taylor_npc", "cross-check", "--out",
                               str(tmp_path / "xc"), "--fmu-files", *argv],
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0], proc.stderr


def test_importer_grid_is_fmpys(light_fmus):
    from fmpy import read_model_description

    md = read_model_description(str(light_fmus["ArmReference"]))
    grid = xc.importer_grid(md, 0.0, 1.0)
    assert len(grid) == 1001 and grid[-1] == 1.0
    # past 1000 intervals fmpy doubles its interval: so must the grid
    assert len(xc.importer_grid(md, 0.0, 3.0)) == 751
    assert math.isclose(grid[1], 1e-3)


#: c-code packages fmpy compiles (CMake, about 3 s each) and simulates here; the command
#: does it for all of them.
C_CODE_SIMULATED = ("ArmController", "TwoLinkArm", "UnicycleController")


@pytest.fixture(scope="module")
def native_tree(tmp_path_factory, win64_fmus, signals):
    out = tmp_path_factory.mktemp("xc_native")
    packages = []
    for fmu in win64_fmus.values():
        packages += xc.write_package(fmu, out, signals)
    simulated = [p for p in packages
                 if p.platform != "c-code" or p.model in C_CODE_SIMULATED]
    return out, packages, xc.check(out, simulated)


def test_native_packages_for_every_platform_match_the_python_twin(native_tree, win64_fmus):
    out, packages, report = native_tree
    assert report.problems == []
    platforms = {}
    for p in packages:
        platforms.setdefault(p.model, set()).add(p.platform)
        assert p.name == p.model and p.kind == "native"
        assert validate_test_fmu(str(p.path)) == []
    assert platforms == {m: {"linux64", "win64", "c-code"} for m in win64_fmus}
    assert report.fmu_count == 3 * len(win64_fmus)
    # fmpy runs the linux64 ones, and the c-code ones once its own build compiled them
    assert report.result_count == len(win64_fmus) + len(C_CODE_SIMULATED)
    assert sum("/c-code/" in k for k in report.deviation) == len(C_CODE_SIMULATED)
    for p in packages:
        with zipfile.ZipFile(p.path / f"{p.name}.fmu") as zf:
            binaries = {n.split("/")[1] for n in zf.namelist() if n.startswith("binaries/")}
        assert binaries == ({"linux64", "win64"} if p.platform != "c-code" else set())
    # The reference is the Python twin's: the C twin reproduces it to rounding.
    worst = max(report.deviation.values())
    assert worst <= 1e-9
    print(f"[measured] native packages: max deviation from the Python twin {worst:.3g}")
