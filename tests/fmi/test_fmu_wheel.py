"""`taylor-npc build-fmus` from an installed, non-editable wheel (issue 12, point 3).

The session's wheel of this checkout (conftest ``wheel``: ``pip wheel --no-deps``),
installed into the session's fresh virtual environment (conftest ``wheel_venv``: pip takes
the dependencies from its cache or the registry; tests/install shares it), and that
environment alone builds every FMU and co-simulates the arm system with them. Nothing of
the repository is on its path: the adapters come from the wheel's package data. About a
minute; marked ``slow`` (``-m "not slow"`` skips it).
"""
import os
import subprocess
import zipfile
from pathlib import Path

import pytest

from conftest import report

pytest.importorskip("pythonfmu")

ROOT = Path(__file__).resolve().parents[2]
# slow; and the wheel tests share one xdist worker: one wheel build and one fresh venv
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("wheel")]


def run(cmd, **kw):
    env = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/root"),
           "PIP_DISABLE_PIP_VERSION_CHECK": "1", **kw.pop("env", {})}
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, env=env,
                          **kw)
    assert proc.returncode == 0, f"{cmd}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


@pytest.fixture(scope="module")
def wheel_env(wheel, wheel_venv, tmp_path_factory):
    """The session's one wheel and its fresh venv (conftest: ``wheel``, ``wheel_venv``),
    and a folder to work in; the wheel carries the adapters."""
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
    assert "taylor_npc/fmi/adapters/fmu_src/ArmController.py" in names
    assert "taylor_npc/fmi/adapters/plants/TwoLinkArm.py" in names
    return tmp_path_factory.mktemp("wheel_work"), wheel_venv.parent


def test_wheel_builds_every_fmu_and_runs_the_arm_system(wheel_env, fmus):
    tmp, venv = wheel_env
    work = tmp / "work"
    work.mkdir()
    py = venv / "bin" / "python"
    where = run([py, "-c", "import taylor_npc.fmi.build as b; print(b.ROOT)"], cwd=work)
    assert str(venv) in where.stdout  # the adapters of the installed package, not ROOT's
    built = run([venv / "bin" / "taylor-npc", "build-fmus"], cwd=work)
    paths = [Path(line) for line in built.stdout.split()]
    report("FMUs built from the wheel", len(paths))
    # The wheel is installed without the [peers] extra: no casadi, so NmpcController is
    # left out of "all", with one note saying why and what to install.
    assert sorted(p.stem for p in paths) == sorted(set(fmus) - {"NmpcController"})
    assert "NmpcController skipped: it needs casadi" in built.stderr
    assert all((work / "build" / "fmus" / p.name).is_file() for p in paths)
    # The same FMUs as build_fmu.py: same model description and bundled core, only the
    # recorded environment (and so the content GUID) differ.
    from taylor_npc.fmi.reproducible import normalise_model_description

    for p in paths:
        with zipfile.ZipFile(work / p) as a, zipfile.ZipFile(fmus[p.stem]) as b:
            assert normalise_model_description(a.read("modelDescription.xml")) == \
                normalise_model_description(b.read("modelDescription.xml")), p.stem
            # the bundled core, under the FMU's content-hashed package (fmi/runtime.py)
            core = [n for n in b.namelist() if n.startswith("resources/npc_fmu_")
                    and "/taylor_npc/" in n and n.endswith(".py")]
            assert core and set(core) <= set(a.namelist()), p.stem
            assert all(a.read(n) == b.read(n) for n in core), p.stem
    system = work / "arm.yaml"
    system.write_text((ROOT / "studies" / "systems" / "arm.yaml").read_text()
                      .replace("fmu_dir: ../../build/fmus", "fmu_dir: build/fmus"))
    run([venv / "bin" / "taylor-npc", "simulate", system, "--out", work / "arm.mcap",
         "--stop", "0.05"], cwd=work)
    assert (work / "arm.mcap").stat().st_size > 0


def test_wheel_build_fmus_refuses_an_unknown_name(wheel_env):
    tmp, venv = wheel_env
    proc = subprocess.run([str(venv / "bin" / "taylor-npc"), "build-fmus", "ArmControler"],
                          check=False, capture_output=True, text=True, cwd=tmp)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "ArmControler" in lines[0] and "ArmController" in lines[0]
    assert "Traceback" not in proc.stderr


def test_missing_fmu_message_names_the_command(tmp_path, monkeypatch):
    from taylor_npc.cosim.system import SystemFileError, load_system

    system = tmp_path / "arm.yaml"
    system.write_text((ROOT / "studies" / "systems" / "arm.yaml").read_text()
                      .replace("fmu_dir: ../../build/fmus", "fmu_dir: nowhere"))
    monkeypatch.delenv("TAYLOR_NPC_FMU_DIR", raising=False)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemFileError) as err:
        load_system(system)
    assert any("taylor-npc build-fmus" in e for e in err.value.errors)
