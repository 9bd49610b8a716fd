"""``pip install`` of the wheel into a fresh venv gives a working CLI and the quick start.

Nothing of the checkout is importable there: the commands run in a folder that holds only
links to ``studies/`` and the built FMUs, with the fresh venv's ``bin`` first on PATH.
"""

import os
import subprocess
from pathlib import Path

import pytest

# slow (a wheel, a fresh venv); the wheel tests share one xdist worker: one wheel build
# and one fresh venv (conftest)
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("wheel")]

ROOT = Path(__file__).resolve().parents[2]


def _run(bin_dir, cwd, *cmd):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PATH"] = f"{bin_dir}{os.pathsep}{env.get('PATH', '')}"
    env["MPLBACKEND"] = "Agg"
    return subprocess.run(list(cmd), cwd=cwd, env=env, capture_output=True, text=True, timeout=900)


def test_the_installed_package_is_the_wheel_not_the_checkout(wheel_venv, tmp_path):
    out = _run(wheel_venv, tmp_path, "python", "-c", "import taylor_npc, fmpy, pythonfmu; print(taylor_npc.__file__)")
    assert out.returncode == 0, out.stderr
    assert str(wheel_venv.parent) in out.stdout and str(ROOT / "src") not in out.stdout


def test_the_quick_start_runs_from_the_wheel(wheel_venv, tmp_path, fmus):
    (tmp_path / "studies").symlink_to(ROOT / "studies")
    (tmp_path / "build").mkdir()
    (tmp_path / "build" / "fmus").symlink_to(next(iter(fmus.values())).parent)
    version = _run(wheel_venv, tmp_path, "taylor-npc", "--version")
    assert version.returncode == 0 and version.stdout.startswith("taylor-npc ")
    presets = _run(wheel_venv, tmp_path, "taylor-npc", "presets")
    assert presets.returncode == 0 and "arm-nominal-tight" in presets.stdout
    run = _run(wheel_venv, tmp_path, "taylor-npc", "run", "studies/arm-nominal-observer.yaml",
               "--out", "results/arm", "--quiet")
    assert run.returncode == 0, run.stderr[-2000:]
    assert "2 runs: 2 ok, 0 failed" in run.stdout
    report = _run(wheel_venv, tmp_path, "taylor-npc", "report", "results/arm", "--quiet")
    assert report.returncode == 0, report.stderr[-2000:]
    assert (tmp_path / "results" / "arm" / "report.md").is_file()
    py = _run(wheel_venv, tmp_path, "python", "-c",
              "from taylor_npc import presets, simulate\n"
              "res = simulate(presets.get('arm-nominal-tight').with_(t_final=0.5))\n"
              "print(len(res.t))")
    assert py.returncode == 0 and py.stdout.strip() == "501", py.stderr


def test_no_setuptools_deprecation_warning_when_building(wheel_build):
    pytest.importorskip("setuptools")
    _, printed = wheel_build  # the session's one wheel build, with pip -v
    assert "SetuptoolsDeprecationWarning" not in printed
    assert "BuildBackendWarning" not in printed  # e.g. license as a TOML table


@pytest.mark.parametrize("module, load, abi, library", [
    ("cosim.kernel", "kernel.load()", "npc_kernel_abi", "_kernel"),
    ("archive.messages", "messages.library()", "npc_messages_abi", "_messages"),
])
def test_the_wheel_carries_the_compiled_libraries(wheel_venv, tmp_path, module, load, abi,
                                                  library):
    """setup.py builds cosim/kernel.c (the master loop) and archive/messages.c (the run
    files' records) into the wheel; the installed package loads them."""
    package, name = module.split(".")
    out = _run(wheel_venv, tmp_path, "python", "-c",
               f"from taylor_npc.{package} import {name}\n"
               f"lib = {load}\n"
               f"print(lib.{abi}() == {name}.ABI, lib._name)")
    assert out.returncode == 0, out.stderr
    ok, path = out.stdout.split()
    assert ok == "True" and path.startswith(str(wheel_venv.parent)) and library in path


def test_the_wheel_carries_the_yaml_helpers_in_c(wheel_venv, tmp_path):
    """setup.py builds common/libyaml_*.c into the wheel (libyaml's header is on this
    machine: `make headers`); the installed loader counts and reads a file with them,
    bound to the installed PyYAML's libyaml."""
    if not Path("/usr/include/yaml.h").is_file():
        pytest.skip("no libyaml header here (make headers installs it)")
    out = _run(wheel_venv, tmp_path, "python", "-c",
               "from taylor_npc.common import libyaml\n"
               "print(libyaml.available(), libyaml._bound()[0]._name)\n"
               "print(libyaml.count('a: [' + ', '.join(['1'] * 50) + ']', 10, 100))\n"
               "print([e[0] for e in libyaml.events('a: [1, b]')])")
    assert out.returncode == 0, out.stderr
    first, second, third = out.stdout.splitlines()
    ok, path = first.split()
    assert ok == "True" and path.startswith(str(wheel_venv.parent)) and "_libyaml" in path
    assert second == "(1, 1)"
    assert third == "[7, 2, 1, 3, 1, 1, 5, 4, 8]"
