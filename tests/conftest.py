"""Shared fixtures: the real FMUs built by the real build, and a compiled C host."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def build_module():
    """The top-level ``build_fmu`` module."""
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    import build_fmu
    return build_fmu


@pytest.fixture(scope="session")
def fmus(tmp_path_factory, build_module):
    """Every product FMU, built once per session by ``build_fmu.build_all``."""
    pytest.importorskip("pythonfmu")
    dest = tmp_path_factory.mktemp("fmus")
    paths = build_module.build_all(dest)
    return {path.stem: path for path in paths}


@pytest.fixture(scope="session")
def native_fmus(tmp_path_factory):
    """Every native FMU with its linux64 and win64 binaries, built once per session by
    ``taylor_npc.fmi.native.build_native``. Without the mingw-w64 cross-compiler the
    win64 tests skip, except as root, where ``make toolchains`` (run by ``make test``)
    must have installed it: there its absence fails."""
    import os
    import shutil

    from taylor_npc.fmi.native import build_native
    from taylor_npc.fmi.toolchains import WIN64_CC, WIN64_PACKAGE

    if shutil.which(WIN64_CC) is None:
        message = (f"{WIN64_CC} not found: install {WIN64_PACKAGE} (`make toolchains` does, "
                   f"as root)")
        if os.geteuid() == 0:
            pytest.fail(message)
        pytest.skip(message)
    dest = tmp_path_factory.mktemp("native_fmus")
    return {p.stem: p for p in build_native(dest=dest, platforms=("linux64", "win64"))}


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
def rng():
    return np.random.default_rng(20051)


def report(label: str, value) -> None:
    """Print a measured figure so that `pytest -s` shows what a test measured."""
    print(f"[measured] {label}: {value}")
