"""win64 binaries of the native FMUs (issue 14, point 3): cross-compiled with mingw-w64
by the real native build, checked from their PE tables without Windows, and run under
wine where wine is installed, by the same C host as on Linux, cross-compiled too."""
import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest

fmpy = pytest.importorskip("fmpy")

from conftest import report  # noqa: E402
from taylor_npc.fmi import toolchains  # noqa: E402
from taylor_npc.fmi.native import NativeBuildError, build_native  # noqa: E402

# one xdist worker runs this module: one wine prefix (700 MB), one pair of hosts
pytestmark = pytest.mark.xdist_group("win64")

ROOT = Path(__file__).resolve().parents[2]
STEPS, DT = 50, 1e-3


def test_every_native_fmu_has_a_win64_dll_that_exports_fmi2_and_needs_only_windows(
        win64_fmus, tmp_path):
    for name, fmu in win64_fmus.items():
        with zipfile.ZipFile(fmu) as zf:
            dll = Path(zf.extract(f"binaries/win64/{name}.dll", tmp_path / name))
        exports = toolchains.dll_exports(dll)
        missing = sorted(set(toolchains.FMI2_CS_FUNCTIONS) - set(exports))
        assert missing == [], f"{name}.dll does not export {missing}"
        imports = {d.lower() for d in toolchains.dll_imports(dll)}
        assert imports and imports <= toolchains.WIN64_SYSTEM_DLLS, f"{name}.dll: {imports}"
        assert set(fmpy.supported_platforms(str(fmu))) == {"c-code", "linux64", "win64"}


def test_no_cross_compiler_is_one_error_naming_the_package(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))  # no compiler at all
    with pytest.raises(NativeBuildError) as info:
        build_native(["ArmReference"], dest=tmp_path / "out", platforms=("win64",))
    message = str(info.value)
    assert "x86_64-w64-mingw32-gcc" in message and "gcc-mingw-w64-x86-64" in message
    assert message.count("\n") == 0


@pytest.fixture(scope="module")
def wine_env(tmp_path_factory):
    """A wine of its own (fresh prefix under tmp); its wineserver is ended at teardown."""
    loader = toolchains.wine()
    if loader is None:
        pytest.skip("wine is not installed (Debian: apt-get install wine64): the win64 "
                    "binaries are built and their export tables checked, not run")
    prefix = tmp_path_factory.mktemp("wineprefix")
    env = {**os.environ, "WINEPREFIX": str(prefix), "WINEDEBUG": "-all",
           "WINEDLLOVERRIDES": "mscoree,mshtml="}
    yield loader, env
    server = Path(loader).with_name("wineserver")
    if server.is_file():
        subprocess.run([str(server), "-k"], env=env, timeout=60)
    shutil.rmtree(prefix, ignore_errors=True)  # a fresh wine prefix is some 700 MB


@pytest.fixture(scope="module")
def hosts(tmp_path_factory):
    """tests/c_host/fmi2_host.c for Linux (gcc) and for Windows (mingw-w64)."""
    headers = ROOT / "native" / "include"
    out = tmp_path_factory.mktemp("hosts")
    source = str(ROOT / "tests" / "c_host" / "fmi2_host.c")
    flags = ["-std=c99", "-Wall", "-Wextra", "-Werror", f"-I{headers}"]
    subprocess.run(["gcc", *flags, source, "-o", str(out / "host"), "-ldl"], check=True)
    subprocess.run([toolchains.WIN64_CC, *flags, source, "-o", str(out / "host.exe")],
                   check=True)
    return out / "host", out / "host.exe"


def _rows(stdout: str):
    rows = []
    for line in stdout.splitlines():
        if line.startswith("STEP "):
            fields = line.split()
            rows.append((int(fields[3]), int(fields[4]), [float(x) for x in fields[5:]]))
    return rows


CASES = {
    "ArmController": ({"q1": 0.1, "q2": 0.1, "q_ref1": 0.2, "q_ref2": 0.15,
                       "q_dot_ref1": 0.3}, ["tau1", "tau2", "q_hat1", "q_dot_hat2"]),
    "TwoLinkArm": ({"tau1": 150.0, "tau2": 30.0}, ["q1", "q2", "q_dot1", "q_dot2"]),
    "ArmReference": ({}, ["r", "q_ref1", "q_dot_ref2", "q_ddot_ref1"]),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_win64_binary_runs_under_wine_as_the_linux64_one_does(name, win64_fmus, hosts,
                                                               wine_env, tmp_path):
    loader, env = wine_env
    values, outputs = CASES[name]
    unzipped = tmp_path / name
    with zipfile.ZipFile(win64_fmus[name]) as zf:
        zf.extractall(unzipped)
    md = fmpy.read_model_description(str(win64_fmus[name]))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    tail = [md.guid, str(STEPS), repr(DT), *(f"s:{vr[n]}={v!r}" for n, v in values.items()),
            *(f"g:{vr[n]}" for n in outputs)]
    linux = subprocess.run(
        [str(hosts[0]), str(unzipped / "binaries" / "linux64" / f"{name}.so"),
         (unzipped / "resources").as_uri(), *tail], capture_output=True, text=True,
        timeout=120)
    windows = subprocess.run(
        [loader, str(hosts[1]),
         toolchains.wine_path(unzipped / "binaries" / "win64" / f"{name}.dll"),
         "file:///" + toolchains.wine_path(unzipped / "resources").replace("\\", "/"),
         *tail], capture_output=True, text=True, env=env, timeout=300)
    assert linux.returncode == 0 and windows.returncode == 0, windows.stdout + windows.stderr
    assert "INIT status=0" in windows.stdout and "FREED" in windows.stdout
    lin, win = _rows(linux.stdout), _rows(windows.stdout)
    assert len(win) == STEPS and all(r[:2] == (0, 0) for r in win)
    worst = 0.0
    for (_, _, a), (_, _, b) in zip(lin, win):
        for x, y in zip(a, b):
            worst = max(worst, abs(x - y) / max(1.0, abs(x)))
    # Same C, another compiler and C runtime (msvcrt's libm): equal to rounding.
    assert worst <= 1e-9
    report(f"{name} win64 under {Path(loader).name}, {STEPS} steps, max relative "
           f"difference to linux64", f"{worst:.3g}; last row {win[-1][2]}")


def test_make_toolchains_is_idempotent_once_the_cross_compiler_is_there(win64_fmus):
    # win64_fmus: the cross-compiler is installed (or this skipped / failed already)
    proc = subprocess.run(["make", "-s", "-C", str(ROOT), "toolchains"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout == "" and proc.stderr == ""
