"""FMUs a toolchain can trust (issue 12, points 2 and 4): reproducible builds and model
descriptions with ranges, types, display units, discrete sampled outputs and documentation.

Every FMU here is built by the real build (``build_fmu.build_all``) and read back from
its zip; the schema is the FMI 2.0 XSD that fmpy ships.
"""
import importlib
import math
import re
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest
import yaml

from conftest import report

pytest.importorskip("pythonfmu")
fmpy = pytest.importorskip("fmpy")

ROOT = Path(__file__).resolve().parents[2]
for folder in (ROOT / "fmu_src", ROOT / "plants"):
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))

from pythonfmu import Real  # noqa: E402
from pythonfmu.enums import Fmi2Causality  # noqa: E402

from taylor_npc.fmi.reproducible import ZIP_DATE, content_guid, fmu_entries  # noqa: E402

CONTROLLERS = ["ArmController", "UnicycleController", "ComputedTorqueController",
               "KanayamaController", "NmpcController"]
CONTINUOUS = ["ArmReference", "UnicycleReference", "TwoLinkArm", "Unicycle"]
ALL = CONTROLLERS + CONTINUOUS


def model_description(fmu: Path) -> ET.Element:
    with zipfile.ZipFile(fmu) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


def variables(root: ET.Element) -> dict:
    types = {t.get("name"): t[0].attrib for t in root.iterfind("TypeDefinitions/SimpleType")}
    out = {}
    for sv in root.iterfind("ModelVariables/ScalarVariable"):
        kind = sv[0]
        out[sv.get("name")] = dict(sv.attrib, type=kind.tag, **{"_" + k: v for k, v in kind.attrib.items()},
                                   _typedef=types.get(kind.get("declaredType")))
    return out


# --------------------------------------------------------------------- reproducibility
@pytest.fixture(scope="module")
def rebuilt_fmus(build_module, tmp_path_factory):
    """Every FMU built again, without the cache the session's ``fmus`` come from: a
    real rebuild, once for the tests below. The export library is compiled afresh too
    (not taken from what this process compiled for ``fmus``), so that gcc's output is
    compared across two compilations."""
    from taylor_npc.fmi import runtime

    runtime._EXPORT_BUILT.clear()
    return {p.stem: p for p in build_module.build_all(tmp_path_factory.mktemp("again"))}


@pytest.mark.slow
@pytest.mark.xdist_group("rebuild")  # one worker: one real rebuild for both tests
def test_two_builds_are_byte_identical(fmus, rebuilt_fmus):
    """A second build_all into another folder writes the same bytes, FMU by FMU (and so
    the cache, which the session's FMUs come from, gives what a rebuild gives)."""
    again = rebuilt_fmus
    assert sorted(again) == sorted(fmus)
    differ = [n for n in fmus if fmus[n].read_bytes() != again[n].read_bytes()]
    report("FMUs byte-identical across two builds", f"{len(fmus) - len(differ)}/{len(fmus)}")
    assert differ == []


@pytest.mark.parametrize("name", ALL)
def test_zip_members_sorted_dated_and_guid_from_content(fmus, name):
    fmu = fmus[name]
    with zipfile.ZipFile(fmu) as z:
        infos = z.infolist()
    names = [i.filename for i in infos]
    assert names[0] == "modelDescription.xml" and names[1:] == sorted(names[1:])
    assert {i.date_time for i in infos} == {ZIP_DATE}
    assert "documentation/index.html" in names
    root = model_description(fmu)
    assert "generationDateAndTime" not in root.attrib
    assert root.get("guid") == content_guid(fmu_entries(fmu))


def test_guid_changes_when_a_source_changes(build_module, fmu_cache, tmp_path):
    """The same adapter with one changed line in a bundled file gets another GUID (and
    hash); an unchanged rebuild from a copy of the core gets the same GUID and bytes.
    Light builds (the GUID is computed alike for every variant, and the core is bundled
    alike): the self-contained ones' byte identity is test_two_builds_are_byte_identical's."""
    b = build_module
    name = "ArmReference"
    support = [*b.COMMON_FILES, *b.ADAPTER_BASES.get(name, ())]
    built = b.build_fmu(b.ADAPTERS[name], tmp_path / "built", support, light=True,
                        cache=fmu_cache)
    core = tmp_path / "core" / "taylor_npc"
    shutil.copytree(b.CORE, core, ignore=shutil.ignore_patterns("__pycache__"))
    same = b.build_fmu(b.ADAPTERS[name], tmp_path / "same", support, light=True, core=core)
    refs = core / "control" / "references.py"
    refs.write_text(refs.read_text() + "\n# a changed line\n")
    changed = b.build_fmu(b.ADAPTERS[name], tmp_path / "changed", support, light=True,
                          core=core)
    guid = {p: model_description(p).get("guid") for p in (built, same, changed)}
    report("GUIDs (built, rebuilt, changed source)", list(guid.values()))
    assert guid[same] == guid[built]
    assert same.read_bytes() == built.read_bytes()
    assert guid[changed] != guid[same]
    assert changed.read_bytes() != same.read_bytes()


# ------------------------------------------------------------------- model descriptions
@pytest.fixture(scope="module")
def schema():
    lxml = pytest.importorskip("lxml.etree")
    xsd = Path(fmpy.__file__).parent / "schema" / "fmi2" / "fmi2ModelDescription.xsd"
    return lxml.XMLSchema(lxml.parse(str(xsd)))


@pytest.mark.parametrize("name", ALL)
def test_model_description_is_valid_against_the_fmi2_schema(fmus, name, schema):
    from lxml import etree

    with zipfile.ZipFile(fmus[name]) as z:
        doc = etree.fromstring(z.read("modelDescription.xml"))
    ok = schema.validate(doc)
    assert ok, "\n".join(str(e) for e in schema.error_log)


@pytest.mark.parametrize("name", ALL)
def test_every_angle_is_an_angle_shown_in_degrees(fmus, name):
    root = model_description(fmus[name])
    units = {u.get("name"): u for u in root.iterfind("UnitDefinitions/Unit")}
    rad = [n for n, v in variables(root).items() if v.get("_unit") == "rad"]
    assert rad, "every FMU has an angle"
    for n in rad:
        v = variables(root)[n]
        assert v["_declaredType"] == "Angle", n
        assert v["_typedef"] == {"quantity": "Angle", "unit": "rad", "displayUnit": "deg"}
    deg = units["rad"].find("DisplayUnit")
    assert deg.get("name") == "deg" and math.isclose(float(deg.get("factor")), 180 / math.pi)
    assert units["rad"].find("BaseUnit").attrib == {"rad": "1"}


@pytest.mark.parametrize("name", ALL)
def test_units_have_types_with_quantities(fmus, name):
    root = model_description(fmus[name])
    for n, v in variables(root).items():
        if v.get("_unit") in ("rad/s", "N.m", "m", "kg", "kg.m2", "s", "m/s"):
            assert v["_typedef"] is not None and v["_typedef"]["unit"] == v["_unit"], n
            assert v["_typedef"]["quantity"], n


@pytest.mark.parametrize("name", CONTROLLERS)
def test_sampled_controller_outputs_are_discrete(fmus, name):
    outs = {n: v for n, v in variables(model_description(fmus[name])).items()
            if v["causality"] == "output"}
    assert outs and {v["variability"] for v in outs.values()} == {"discrete"}


@pytest.mark.parametrize("name", CONTINUOUS)
def test_plant_and_reference_outputs_stay_continuous(fmus, name):
    outs = [v for v in variables(model_description(fmus[name])).values()
            if v["causality"] == "output"]
    assert outs and {v["variability"] for v in outs} == {"continuous"}


def _slave(name):
    cls = getattr(importlib.import_module(name), name)
    return cls(instance_name=f"range-{name}")


def _core_refuses(name, var, value, **flags) -> bool:
    s = _slave(name)
    for k, v in flags.items():
        setattr(s, k, v)
    setattr(s, var, value)
    try:
        s.configure()  # the core alone, without the declared ranges
        return False
    except Exception:
        return True


@pytest.mark.parametrize("name", [n for n in ALL if n != "NmpcController"])
def test_every_parameter_the_core_validates_has_a_declared_min(fmus, name):
    """Probe the core: a parameter it refuses just below 0 (-1e-3) must declare min; one
    it refuses at its min must declare the range open (and the declared check refuses the
    bound). Coupled constraints (I2 + delta_I2 >= 0) are the core's alone."""
    declared = variables(model_description(fmus[name]))
    s = _slave(name)
    flags = {f: True for f in ("integral",) if hasattr(s, f)}  # Q0/Ki are checked with it
    checked = 0
    for var in s.vars.values():
        if not (isinstance(var, Real) and var.causality == Fmi2Causality.parameter):
            continue
        if _core_refuses(name, var.name, -1e-3, **flags):
            checked += 1
            assert var.min is not None and "_min" in declared[var.name], var.name
            low = var.min
            assert _core_refuses(name, var.name, low - 1.0, **flags), var.name
            if _core_refuses(name, var.name, low, **flags):
                assert var.open_min, f"{var.name}: the core refuses {low}, declared inclusive"
                assert "itself is refused" in declared[var.name]["description"]
        if var.min is not None:  # the declaration itself refuses what it excludes
            t = _slave(name)
            setattr(t, var.name, var.min if var.open_min else var.min - 1.0)
            with pytest.raises(ValueError, match=re.escape(var.name)):
                t.check_ranges()
    report(f"{name}: parameters the core validates", checked)
    assert checked > 0


@pytest.mark.parametrize("name", ALL)
def test_documentation_lists_every_variable_and_the_call_order(fmus, name):
    with zipfile.ZipFile(fmus[name]) as z:
        page = z.read("documentation/index.html").decode("utf-8")
    for n in variables(model_description(fmus[name])):
        assert f"<td>{n}</td>" in page, n
    assert "fmi2DoStep" in page and "from fmpy" in page
    if name in CONTROLLERS:
        assert "Gauss-Seidel" in page and "Jacobi" in page
    if name == "ArmController":
        assert "(11)" in page and "(23)" in page and "(33)" in page


def test_documentation_example_runs(fmus, tmp_path, monkeypatch):
    """The page's minimal fmpy example, run as printed against the built FMU."""
    import html

    with zipfile.ZipFile(fmus["TwoLinkArm"]) as z:
        page = z.read("documentation/index.html").decode("utf-8")
    code = html.unescape(page.split("<pre>")[-1].split("</pre>")[0])
    shutil.copy(fmus["TwoLinkArm"], tmp_path / "TwoLinkArm.fmu")
    scope = {}
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("TMPDIR", str(tmp_path))  # where fmpy's extract() unzips
    monkeypatch.setattr(tempfile, "tempdir", None)  # so that tempfile reads TMPDIR again
    exec(compile(code, "index.html", "exec"), scope)  # noqa: S102
    assert len(scope["y"]) == len(scope["outputs"]) and scope["t"] > 0.09
    # the example removes the FMU it unzipped: nothing of it is left in TMPDIR
    assert not Path(scope["unzipdir"]).exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["TwoLinkArm.fmu"]


# -------------------------------------------------------------- a second demo recomputes nothing
@pytest.mark.slow
@pytest.mark.xdist_group("rebuild")
def test_rebuilt_fmus_keep_run_ids_and_a_second_study_run_executes_nothing(fmus, rebuilt_fmus,
                                                                           tmp_path):
    """The demo's study path (run_studies -> run_study) twice with a rebuild in between."""
    from taylor_npc.studies.runner import run_study
    from taylor_npc.studies.schema import load_study

    fmu_dir = tmp_path / "fmus"
    names = ["ArmReference", "ArmController", "TwoLinkArm"]
    fmu_dir.mkdir()
    for name in names:  # the session's build (from the cache) ...
        shutil.copy(fmus[name], fmu_dir)
    system = yaml.safe_load((ROOT / "studies" / "systems" / "arm.yaml").read_text())
    system["fmu_dir"] = str(fmu_dir)
    (tmp_path / "arm.yaml").write_text(yaml.safe_dump(system, sort_keys=False))
    study = tmp_path / "study.yaml"
    study.write_text(yaml.safe_dump({
        "study": "rebuild", "system": "arm.yaml", "parameters": {"experiment.stop": 0.02},
        "design": {"grid": {"controller.theta": [40, 60]}},
        "metrics": {"e": {"type": "max_error", "signals": ["plant.q2"],
                          "references": ["reference.q_ref2"]}}}, sort_keys=False))
    out = tmp_path / "out"
    first = run_study(load_study(study), out, workers=1)
    archived = sorted(p.name for p in out.glob("runs/*.mcap"))
    shutil.rmtree(fmu_dir)
    fmu_dir.mkdir()
    for name in names:  # ... then a fresh build, as `make demo` after `make clean` does
        shutil.copy(rebuilt_fmus[name], fmu_dir)
    second = run_study(load_study(study), out, workers=1)
    report("study runs executed (first, second after a rebuild)",
           (first.executed, second.executed))
    assert first.executed == 2 and first.n_ok == 2
    assert second.executed == 0
    assert sorted(p.name for p in out.glob("runs/*.mcap")) == archived
    assert [r["id"] for r in second.runs] == [r["id"] for r in first.runs]
