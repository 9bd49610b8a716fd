"""The package's architecture: layers, one direction of imports, no cycles, and FMUs
that carry only the modules their adapters import."""
import subprocess
import sys
from pathlib import Path

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT = Path(sys.executable).with_name("lint-imports")


def test_import_contracts_are_kept():
    """The layers contract and the pure-control contract of pyproject.toml."""
    out = subprocess.run([str(LINT), "--config", str(ROOT / "pyproject.toml")],
                         capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "2 kept, 0 broken" in out.stdout


def _cycles(graph: grimp.ImportGraph, package: str) -> list[list[str]]:
    """Strongly connected components of more than one module of ``package`` (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.find_modules_directly_imported_by(v)):
            if not w.startswith(package):
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for module in sorted(graph.modules):
        if module.startswith(package) and module not in index:
            visit(module)
    return found


def test_no_import_cycle_between_modules():
    assert _cycles(grimp.build_graph("taylor_npc"), "taylor_npc") == []


def test_cycle_finder_finds_a_cycle(tmp_path, monkeypatch):
    """The check above could fail: a two-module cycle is reported."""
    pkg = tmp_path / "cyc_pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from . import b\n")
    (pkg / "b.py").write_text("from . import a\n")
    (pkg / "c.py").write_text("from . import a\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert _cycles(grimp.build_graph("cyc_pkg"), "cyc_pkg") == [["cyc_pkg.a", "cyc_pkg.b"]]


@pytest.mark.parametrize("name, extra", [
    ("ArmReference", set()),
    ("ArmController", {"controllers", "observer", "law_arm", "gains", "scenarios", "plant"}),
])
def test_fmu_bundle_holds_only_imported_modules(build_module, name, extra):
    """``package_modules`` lists what an adapter imports, and nothing above control."""
    scripts = [build_module.ADAPTERS[name], *build_module.ADAPTER_BASES.get(name, ()),
               *build_module.COMMON_FILES]
    modules = set(build_module.package_modules(scripts))
    leaf = {m.split(".")[-1] for m in modules if m.startswith("taylor_npc.control.")}
    assert {"arm_model", "errors", "references"} <= leaf
    assert extra <= leaf
    if not extra:
        assert modules == {"taylor_npc", "taylor_npc.control", "taylor_npc.control.arm_model",
                           "taylor_npc.control.errors", "taylor_npc.control.references",
                           "taylor_npc.control.matrix_exp"}
    above = [m for m in modules if m.split(".")[1:2] and m.split(".")[1] not in ("control", "peers")]
    assert above == []


@pytest.mark.parametrize("name", ["ArmController", "UnicycleController", "ArmReference",
                                  "UnicycleReference", "TwoLinkArm", "Unicycle",
                                  "ComputedTorqueController", "KanayamaController",
                                  "NmpcController"])
def test_the_walker_finds_what_grimp_finds(build_module, name):
    """The build's one import walker (``runtime.collect_sources``, through
    ``package_modules``) against grimp's import graph: the same closure, and nothing of
    the layers above the core (``tests/fmi/test_fmu_build.py`` checks the bundles)."""
    import import_oracle

    scripts = [build_module.ADAPTERS[name], *build_module.support_files(name)]
    got = set(build_module.package_modules(scripts))
    assert got == import_oracle.closure(scripts)
    assert not any(m.startswith(("taylor_npc.studies", "taylor_npc.report", "taylor_npc.cli",
                                 "taylor_npc.cosim", "taylor_npc.archive")) for m in got)
