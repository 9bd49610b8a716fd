"""Shared fixtures: the real FMUs built by the real build, and a compiled C host.

The FMUs come from the build's cache (:func:`taylor_npc.fmi.build.build_all` with
``cache=``): the folder ``build/fmu-cache`` of the checkout (or ``$TAYLOR_NPC_FMU_CACHE``)
holds each FMU under the hash of everything its bytes depend on, shared by every test
process (pytest-xdist's workers take a file lock per FMU and build different ones at
once) and by ``build_fmu.py``. A session copies what is cached and builds the rest;
``tests/fmi/test_fmu_trust.py`` rebuilds every FMU without the cache and compares bytes.
"""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
#: The FMU cache of the test sessions (and of build_fmu.py, whose default it is).
FMU_CACHE = Path(os.environ.get("TAYLOR_NPC_FMU_CACHE") or ROOT / "build" / "fmu-cache")


def pytest_collection_modifyitems(config, items):
    """The longest work first: tests marked ``slow``, then those of an ``xdist_group``
    (modules sharing a costly fixture), then the rest, each in collection order. Under
    ``--dist loadgroup`` the workers take groups and single tests in this order, so the
    long ones start early and the short ones fill the end, instead of one worker idling
    while the other finishes a long group collected last. Order only: every test is
    independent of the others."""
    items.sort(key=lambda item: (item.get_closest_marker("slow") is None,
                                 item.get_closest_marker("xdist_group") is None))


@pytest.fixture(scope="session")
def build_module():
    """The top-level ``build_fmu`` module."""
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    import build_fmu
    return build_fmu


@pytest.fixture(scope="session")
def fmu_cache():
    """The FMU cache folder shared by all test processes (:data:`FMU_CACHE`)."""
    return FMU_CACHE


@pytest.fixture(scope="session")
def fmus(tmp_path_factory, build_module, fmu_cache):
    """Every product FMU, by ``build_fmu.build_all`` into a folder of this session (built
    once for all sessions and workers: :data:`FMU_CACHE`)."""
    pytest.importorskip("pythonfmu")
    dest = tmp_path_factory.mktemp("fmus")
    paths = build_module.build_all(dest, cache=fmu_cache)
    return {path.stem: path for path in paths}


@pytest.fixture(scope="session")
def native_fmus(fmus, build_module, fmu_cache):
    """The native C twins (``build_all(native=True)``, i.e.
    ``taylor_npc.fmi.native.build_native``) in ``native/`` beside the Python FMUs, where
    ``fmus: native`` finds them; with their win64 binaries where the mingw-w64
    cross-compiler is installed (``make toolchains``)."""
    dest = next(iter(fmus.values())).parent / "native"
    return {path.stem: path for path in build_module.build_all(dest, native=True,
                                                                cache=fmu_cache)}


@pytest.fixture(scope="session")
def win64_fmus(native_fmus):
    """:func:`native_fmus`, which must then carry win64 binaries. Without the mingw-w64
    cross-compiler this skips, except as root, where ``make toolchains`` (run by
    ``make test``) must have installed it: there its absence fails."""
    import os
    import shutil

    from taylor_npc.fmi.toolchains import WIN64_CC, WIN64_PACKAGE

    if shutil.which(WIN64_CC) is None:
        message = (f"{WIN64_CC} not found: install {WIN64_PACKAGE} (`make toolchains` does, "
                   f"as root)")
        if os.geteuid() == 0:
            pytest.fail(message)
        pytest.skip(message)
    return native_fmus


@pytest.fixture(scope="session")
def c_host(tmp_path_factory):
    """``tests/c_host/fmi2_host.c`` compiled with gcc against fmpy's FMI 2 headers."""
    fmpy = pytest.importorskip("fmpy")
    headers = Path(fmpy.__file__).parent / "c-code"
    out = tmp_path_factory.mktemp("c_host") / "fmi2_host"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", f"-I{headers}",
                    str(ROOT / "tests" / "c_host" / "fmi2_host.c"), "-o", str(out), "-ldl"],
                   check=True)
    return out


@pytest.fixture
def no_hang():
    """Turns a regression that blocks (a FIFO opened for a blocking read) into a failure
    after 15 minutes instead of a suite that never ends. Not a timing assertion: the
    code under test never waits on anything."""
    import signal

    def expired(signum, frame):
        raise AssertionError("blocked for 15 minutes: a read that waits on a FIFO or a device")

    old = signal.signal(signal.SIGALRM, expired)
    signal.alarm(900)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


@pytest.fixture
def rng():
    return np.random.default_rng(20051)


def report(label: str, value) -> None:
    """Print a measured figure so that `pytest -s` shows what a test measured."""
    print(f"[measured] {label}: {value}")


@pytest.fixture(scope="session")
def wheel_build(tmp_path_factory):
    """The project built as a wheel (``pip wheel -v --no-deps .``), once per session:
    ``(wheel, what pip and the build backend printed)``. Every wheel test shares it."""
    out = tmp_path_factory.mktemp("wheel")
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "-v", "--no-deps",
                           "-w", str(out), str(ROOT)], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    (path,) = out.glob("taylor_npc-*.whl")
    return path, proc.stdout + proc.stderr


@pytest.fixture(scope="session")
def wheel(wheel_build):
    """The project's wheel (:func:`wheel_build`)."""
    return wheel_build[0]


@pytest.fixture(scope="session")
def wheel_venv(tmp_path_factory, wheel):
    """A fresh venv with the wheel installed (not editable), as ``pip install`` gives it:
    the one install every wheel test shares.

    Returns the venv's ``bin`` folder. The dependencies come from the package index (or
    pip's cache), as on a user's machine.
    """
    venv = tmp_path_factory.mktemp("venv") / "env"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    # --no-compile: pip's .pyc pass over every dependency (scipy, matplotlib, dask, optuna,
    # sqlalchemy ...) is CPU time spent on nothing these tests look at
    proc = subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q",
                           "--no-compile", str(wheel)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return venv / "bin"
