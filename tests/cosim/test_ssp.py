"""SSP export: the SSD against the SSP 1.0 schemas and the system file, and libcosim
running the exported package against our master on the same FMUs.

libcosim runs in a subprocess (``tests/libcosim_runner.py``): libcosim aborts the
process on some malformed input, and an abort must fail a test, not end pytest.

The ordering, and the tolerance
-------------------------------
libcosim's fixed-step algorithm is Jacobi: ``slave_simulator::do_step`` sets the
inputs, calls ``fmi2DoStep`` and reads the outputs at once; only then are they
transferred.  A feedthrough output (the controller's torque) is therefore evaluated
at ``t_k`` with the inputs of ``t_{k-1}`` (controller state of ``t_k``, measurement
and reference one step old), and the plant integrates over ``[t_k, t_k+1]`` with it.
``run_system(..., exchange="jacobi")`` makes exactly these FMI calls in this order,
so the two runs execute the same FMU code on the same values; they can differ only
through time arithmetic: libcosim holds time in integer nanoseconds and passes
``k * 1e6 ns`` as a double, our master ``start + k * dt``.  Observed: at most 1.1e-14
of each signal's largest magnitude (velocities and torques; positions 1e-15).
``RTOL = 1e-9`` of that magnitude, the tolerance of the master against the core
(``test_cosim.py``), is five orders above the observed and far below anything
structural: a parameter not applied changes the trajectories by 2e-2 relative or more
(``test_parameters_reach_libcosim`` measures it), a missing connection by far more, and
our default Gauss-Seidel ordering differs from libcosim by about 1e-2 relative on the
arm and 0.05 to 0.8 on the unicycle (``test_gauss_seidel_differs_from_libcosim``).
"""
import re
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
import yaml

from conftest import report

pytest.importorskip("fmpy")
pytest.importorskip("libcosimpy")

from taylor_npc.cli import main as cli_main  # noqa: E402
from taylor_npc.cosim.master import run_system  # noqa: E402
from taylor_npc.fmi.description import describe_fmu  # noqa: E402
from taylor_npc.cosim.ssp import NS, PARAMETER_SET, SSD_NAME, export_ssp, ssd_name  # noqa: E402
from taylor_npc.cosim.system import system_from_dict  # noqa: E402

# one xdist worker runs this module: its module-scoped fixture is built once
pytestmark = pytest.mark.xdist_group("ssp")

ROOT = Path(__file__).resolve().parents[2]
SYSTEMS = ROOT / "studies" / "systems"
RUNNER = Path(__file__).resolve().parents[1] / "libcosim_runner.py"
HANG_GUARD = 900  # s; a hung subprocess fails, a slow one on a loaded machine does not
RTOL = 1e-9  # of each signal's largest magnitude; see the module docstring
SIGNALS = {
    "arm": ["plant.q1", "plant.q2", "plant.q_dot1", "plant.q_dot2", "controller.tau1", "controller.tau2"],
    "unicycle": ["plant.x", "plant.y", "plant.theta", "controller.v", "controller.w"],
}
SIGNALS["arm-multirate"] = SIGNALS["arm"]


def system_data(name: str, fmus: dict) -> dict:
    """A shipped system file with its FMUs looked up among the session's built FMUs."""
    data = yaml.safe_load((SYSTEMS / f"{name}.yaml").read_text())
    data["fmu_dir"] = str(next(iter(fmus.values())).parent)
    return data


def load(name: str, fmus: dict, overrides: dict | None = None):
    return system_from_dict(system_data(name, fmus), SYSTEMS / f"{name}.yaml", overrides=overrides)


def libcosim(ssp: Path, step: float, stop: float, names: list[str], tmp_path: Path,
             step_from_ssd: bool = False) -> dict:
    out = tmp_path / f"{ssp.stem}-libcosim{'-ssd-step' if step_from_ssd else ''}.npz"
    flag = ["--step-from-ssd"] if step_from_ssd else []
    proc = subprocess.run([sys.executable, str(RUNNER), *flag, str(ssp), repr(step), repr(stop), str(out), *names],
                          capture_output=True, text=True, timeout=HANG_GUARD)
    assert proc.returncode == 0, f"libcosim runner exited {proc.returncode}:\n{proc.stderr[-3000:]}"
    with np.load(out) as z:
        return {k: z[k] for k in z.files}


def max_rel_diff(ours, theirs, names):
    """``{name: max |ours - theirs| / max |ours|}``; row k of ``theirs`` is ours at k + 1."""
    out = {}
    for n in names:
        a, b = ours.signals[n][1:], theirs[n]
        assert a.shape == b.shape, n
        out[n] = float(np.max(np.abs(a - b)) / max(np.max(np.abs(a)), 1e-300))
    return out


def multirate_arm(fmus):
    """The arm with the controller sampling at 2 ms, every second 1 ms base step."""
    data = system_data("arm", fmus)
    data["components"]["controller"]["step"] = 2
    data["components"]["controller"]["parameters"]["Ts"] = 0.002
    data["experiment"]["stop"] = 1.0
    return system_from_dict(data, SYSTEMS / "arm.yaml")


@pytest.fixture(scope="module")
def exported(fmus, tmp_path_factory):
    """The shipped systems (and a multirate arm) exported once: name -> (spec, ssp path)."""
    d = tmp_path_factory.mktemp("ssp")
    specs = {name: load(name, fmus) for name in ("arm", "unicycle")}
    specs["arm-multirate"] = multirate_arm(fmus)
    return {name: (spec, export_ssp(spec, d / f"{name}.ssp")) for name, spec in specs.items()}


def q(tag: str) -> str:
    prefix, _, local = tag.partition(":")
    return f"{{{NS[prefix]}}}{local}"


# ------------------------------------------------------------------------ the package
@pytest.mark.parametrize("name", list(SIGNALS))
def test_ssd_valid_against_ssp_schemas(exported, name):
    """The SSD validates against SSP 1.0's SystemStructureDescription.xsd, and each inline
    ssv:ParameterSet (lax content there) against SystemStructureParameterValues.xsd."""
    from lxml import etree
    import fmpy

    schemas = Path(fmpy.__file__).parent / "ssp" / "schema"
    spec, ssp = exported[name]
    with zipfile.ZipFile(ssp) as z:
        doc = etree.fromstring(z.read(SSD_NAME))
    ssd_schema = etree.XMLSchema(etree.parse(str(schemas / "SystemStructureDescription.xsd")))
    ssv_schema = etree.XMLSchema(etree.parse(str(schemas / "SystemStructureParameterValues.xsd")))
    assert ssd_schema.validate(doc), ssd_schema.error_log
    sets = doc.findall(f".//{q('ssv:ParameterSet')}")
    assert len(sets) == sum(1 for c in spec.components.values() if c.parameters)
    for pset in sets:
        assert ssv_schema.validate(etree.ElementTree(pset)), ssv_schema.error_log
        assert pset.get("name") == PARAMETER_SET  # one name: ecos applies one set per init


@pytest.mark.parametrize("name", list(SIGNALS))
def test_ssd_has_every_fmu_connection_and_parameter(exported, name):
    from fmpy import read_model_description

    spec, ssp = exported[name]
    with zipfile.ZipFile(ssp) as z:
        root = ET.fromstring(z.read(SSD_NAME))
        files = {i.filename: z.read(i.filename) for i in z.infolist()}
    assert root.tag == q("ssd:SystemStructureDescription") and root.get("version") == "1.0"
    assert root.get("name") == root.find(q("ssd:System")).get("name") == ssd_name(spec.name)
    comps = {c.get("name"): c for c in root.iter(q("ssd:Component"))}
    units = {u.get("name"): u.find(q("ssc:BaseUnit")).attrib for u in root.iter(q("ssc:Unit"))}
    assert list(comps) == list(spec.components)
    for cname, comp in spec.components.items():
        el = comps[cname]
        assert el.get("type") == "application/x-fmu-sharedlibrary"
        assert files[el.get("source")] == comp.fmu.read_bytes()  # the FMU, byte for byte
        desc = describe_fmu(comp.fmu)
        md = read_model_description(str(comp.fmu))
        connectors = {c.get("name"): (c.get("kind"), [(t.tag, t.get("unit")) for t in c])
                      for c in el.iter(q("ssd:Connector"))}
        expected = {v.name: (v.causality, [(q(f"ssc:{v.type}"), v.unit)]) for v in md.modelVariables
                    if v.causality in ("input", "output", "parameter")}
        assert connectors == expected
        assert any(unit for _, [(_, unit)] in connectors.values())
        for u in md.unitDefinitions:  # each unit defined as the FMU defines it
            if any(unit == u.name for _, [(_, unit)] in connectors.values()):
                base = units[u.name]
                assert {k: int(base.get(k, 0)) for k in "kg m s A K mol cd rad".split()} == \
                    {k: getattr(u.baseUnit, k) for k in "kg m s A K mol cd rad".split()}
        values = {}
        for p in el.iter(q("ssv:Parameter")):
            (typed,) = list(p)
            values[p.get("name")] = (typed.tag, typed.get("value"))
        want = {}
        for pname, value in comp.parameters.items():
            fmi_type = desc.variables[pname].type
            text = ("true" if value else "false") if fmi_type == "Boolean" else None
            want[pname] = (q(f"ssv:{fmi_type}"), text)
        assert {k: t for k, (t, _) in values.items()} == {k: t for k, (t, _) in want.items()}
        for pname, value in comp.parameters.items():
            text = values[pname][1]
            if want[pname][1] is not None:
                assert text == want[pname][1]
            else:
                assert float(text) == float(value)  # exact: repr round-trips the double
        hint = el.find(f"{q('ssd:Annotations')}/{q('ssc:Annotation')}/{q('osp:StepSizeHint')}")
        if comp.step == 1:  # the base step is every importer's default; OMSimulator refuses the hint
            assert el.find(q("ssd:Annotations")) is None
        else:
            assert float(hint.get("value")) == comp.step * spec.step
    conns = [(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
             for c in root.iter(q("ssd:Connection"))]
    assert conns == [(c.src, c.output, c.dst, c.input) for c in spec.connections]
    exp = root.find(q("ssd:DefaultExperiment"))
    assert (float(exp.get("startTime")), float(exp.get("stopTime"))) == (spec.start, spec.stop)
    ann = exp.find(f"{q('ssd:Annotations')}/{q('ssc:Annotation')}")
    assert ann.get("type") == "com.opensimulationplatform"
    algo = ann.find(f"{q('osp:Algorithm')}/{q('osp:FixedStepAlgorithm')}")
    assert float(algo.get("baseStepSize")) == spec.step


#: What OMSimulator's classic importer (oms_importFile, the OMSimulator command) accepts
#: as children, from its sources: Model::importFromSnapshot (the SSD's root),
#: System::importFromSnapshot (a system), ComponentFMUCS::NewComponent (an FMU); anything
#: else is "wrong xml schema detected" and the import fails.
OMS_CHILDREN = {
    "root": {"ssd:System", "ssd:Units", "ssd:Enumerations", "ssd:DefaultExperiment"},
    "system": {"ssd:ElementGeometry", "ssd:ParameterBindings", "ssd:Connections", "ssd:Connectors",
               "ssd:Elements", "ssd:Annotations"},
    "component": {"ssd:Connectors", "ssd:ElementGeometry", "ssd:ParameterBindings"},
}
IDENT = re.compile(r"^[a-zA-Z][a-zA-Z0-9_]*$")  # OMSimulator's ComRef::isValidIdent


def omsimulator_refusals(root: ET.Element) -> list[str]:
    """Why OMSimulator's classic importer would refuse the SSD ``root`` (empty: it would not)."""
    local = {f"{{{uri}}}": f"{prefix}:" for prefix, uri in NS.items()}

    def tag(el):
        for uri, prefix in local.items():
            if el.tag.startswith(uri):
                return prefix + el.tag[len(uri):]
        return el.tag

    refusals = [f"root: {tag(c)}" for c in root if tag(c) not in OMS_CHILDREN["root"]]
    system = root.find(q("ssd:System"))
    refusals += [f"system: {tag(c)}" for c in system if tag(c) not in OMS_CHILDREN["system"]]
    for comp in system.iter(q("ssd:Component")):
        refusals += [f"{comp.get('name')}: {tag(c)}" for c in comp if tag(c) not in OMS_CHILDREN["component"]]
    names = [root.get("name"), system.get("name"), *(c.get("name") for c in system.iter(q("ssd:Component")))]
    refusals += [f"name {n!r}" for n in names if not IDENT.match(n)]
    # Model::getSystemType: the system's *first* ssc:Annotation, of type org.openmodelica,
    # with oms:Annotations/oms:SimulationInformation; else no type ("[NewSystem] internal error").
    first = system.find(f"{q('ssd:Annotations')}/{q('ssc:Annotation')}")
    if first is None or first.get("type") != "org.openmodelica" or \
            first.find(f"{q('oms:Annotations')}/{q('oms:SimulationInformation')}") is None:
        refusals.append("system: no org.openmodelica SimulationInformation first")
    return refusals


@pytest.mark.parametrize("name", list(SIGNALS))
def test_ssd_is_what_every_importer_reads(exported, name):
    """OMSimulator's classic importer: only the children it knows, identifiers, its system
    annotation first with the fixed-step master at the base step (and oms3's solver of the
    same settings); a multirate component's step hint is the one thing it refuses.
    libcosim: every default-experiment annotation has a type, OSP's has its algorithm."""
    spec, ssp = exported[name]
    with zipfile.ZipFile(ssp) as z:
        root = ET.fromstring(z.read(SSD_NAME))
    multirate = [c for c, comp in spec.components.items() if comp.step != 1]
    assert omsimulator_refusals(root) == [f"{c}: ssd:Annotations" for c in multirate]
    info = root.find(f"{q('ssd:System')}/{q('ssd:Annotations')}/{q('ssc:Annotation')}/"
                     f"{q('oms:Annotations')}/{q('oms:SimulationInformation')}")
    master = info.find(q("oms:FixedStepMaster"))
    assert master.get("description") == "oms-ma" and float(master.get("stepSize")) == spec.step
    assert float(master.get("relativeTolerance")) > 0  # OMSimulator passes it to fmi2SetupExperiment
    assert (info.get("name"), info.get("method"), float(info.get("fixedStepSize"))) == \
        ("oms_ma_default", "oms_ma", spec.step)
    annotations = root.findall(f"{q('ssd:DefaultExperiment')}/{q('ssd:Annotations')}/{q('ssc:Annotation')}")
    assert all(a.get("type") for a in annotations)
    osp = [a for a in annotations if a.get("type") == "com.opensimulationplatform"]
    assert len(osp) == 1 and osp[0].find(f"{q('osp:Algorithm')}/{q('osp:FixedStepAlgorithm')}") is not None


def test_refusals_are_found():
    """The check above finds what OMSimulator refuses: the export before issue 21."""
    root = ET.fromstring(f"""<ssd:SystemStructureDescription xmlns:ssd="{NS['ssd']}" xmlns:ssc="{NS['ssc']}"
        xmlns:osp="{NS['osp']}" name="arm-1" version="1.0"><ssd:System name="arm-1"><ssd:Elements>
        <ssd:Component name="plant" source="resources/TwoLinkArm.fmu"><ssd:Annotations>
        <ssc:Annotation type="com.opensimulationplatform"><osp:StepSizeHint value="0.001"/></ssc:Annotation>
        </ssd:Annotations></ssd:Component></ssd:Elements></ssd:System></ssd:SystemStructureDescription>""")
    assert omsimulator_refusals(root) == ["plant: ssd:Annotations", "name 'arm-1'", "name 'arm-1'",
                                          "system: no org.openmodelica SimulationInformation first"]


def test_ssd_name_is_an_identifier():
    assert [ssd_name(n) for n in ("arm", "two-references", "3arm", "arm v2")] == \
        ["arm", "two_references", "s_3arm", "arm_v2"]


def test_initialisation_mode_outputs_are_the_initial_values(fmus):
    """libcosim propagates initial values only in initialisation mode: there an FMU's
    outputs must already be its initial values (FMI 2.0 InitialUnknowns), not 0.0."""
    from fmpy_tools import Instance

    plant = Instance(fmus["Unicycle"], "plant")
    try:
        plant.slave.setupExperiment(startTime=0.0)
        plant.set(x_0=0.25, y_0=2.5, theta_0=-1.0)
        plant.slave.enterInitializationMode()
        assert plant.get(["x", "y", "theta"]) == [0.25, 2.5, -1.0]
        plant.set(y_0=3.0)  # a parameter set in initialisation mode counts too
        assert plant.get(["y"]) == [3.0]
    finally:
        plant.free()


def test_every_fmu_has_its_initial_outputs_in_initialisation_mode(fmus):
    """Outputs read in initialisation mode are those read right after it (every FMU)."""
    from fmpy_tools import Instance

    for stem, path in fmus.items():
        inst = Instance(path, stem)
        try:
            outputs = [v.name for v in inst.model_description.modelVariables
                       if v.causality == "output" and v.type == "Real"]
            inst.slave.setupExperiment(startTime=0.0)
            inst.slave.enterInitializationMode()
            during = inst.get(outputs)
            inst.slave.exitInitializationMode()
            after = inst.get(outputs)
            assert during == after, stem
            assert not inst.errors(), (stem, inst.errors())
        finally:
            inst.free()


def test_unknown_exchange_refused(exported):
    spec, _ = exported["arm"]
    with pytest.raises(ValueError, match="exchange"):
        run_system(spec, stop=0.01, exchange="parallel")


# ---------------------------------------------------------------------------- libcosim
@pytest.mark.parametrize("name", list(SIGNALS))
def test_libcosim_matches_master_with_its_ordering(exported, name, tmp_path):
    spec, ssp = exported[name]
    theirs = libcosim(ssp, spec.step, spec.stop, SIGNALS[name], tmp_path)
    ours = run_system(spec, exchange="jacobi")
    assert ours.error is None
    np.testing.assert_allclose(theirs["t"], ours.t[1:], rtol=0, atol=1e-12)
    diffs = max_rel_diff(ours, theirs, SIGNALS[name])
    report(f"{name}: libcosim vs master (jacobi), max |diff| / max |signal|",
           {k: f"{v:.1e}" for k, v in diffs.items()})
    for n, d in diffs.items():
        assert d <= RTOL, f"{n}: {d:.3e}"


def test_one_fmu_two_components(fmus, tmp_path):
    """An FMU used by two components is packed once; each instance gets its own values."""
    data = {"system": "two-references", "fmu_dir": str(fmus["ArmReference"].parent),
            "experiment": {"stop": 0.05, "step": 0.001},
            "components": {"a": {"fmu": "ArmReference.fmu"},
                           "b": {"fmu": "ArmReference.fmu", "parameters": {"amplitude": 3.0}}},
            "record": ["a.q_ref1", "b.q_ref1"]}
    spec = system_from_dict(data, tmp_path / "two.yaml")
    ssp = export_ssp(spec, tmp_path / "two.ssp")
    with zipfile.ZipFile(ssp) as z:
        assert sorted(z.namelist()) == [SSD_NAME, "resources/ArmReference.fmu"]
        root = ET.fromstring(z.read(SSD_NAME))
    assert {c.get("source") for c in root.iter(q("ssd:Component"))} == {"resources/ArmReference.fmu"}
    names = ["a.q_ref1", "b.q_ref1"]
    theirs = libcosim(ssp, spec.step, spec.stop, names, tmp_path)
    ours = run_system(spec)
    for n, d in max_rel_diff(ours, theirs, names).items():
        assert d <= RTOL, f"{n}: {d:.3e}"
    amplitude = describe_fmu(fmus["ArmReference"]).variables["amplitude"].start
    np.testing.assert_allclose(theirs["b.q_ref1"], theirs["a.q_ref1"] * 3.0 / float(amplitude), rtol=1e-12)


def test_libcosim_takes_the_base_step_from_the_ssd(exported, tmp_path):
    """Without ``step_size``, libcosim reads OSP's FixedStepAlgorithm annotation: same run."""
    spec, ssp = exported["arm"]
    names, stop = SIGNALS["arm"][:2], 0.2
    given = libcosim(ssp, spec.step, stop, names, tmp_path)
    from_ssd = libcosim(ssp, spec.step, stop, names, tmp_path, step_from_ssd=True)
    np.testing.assert_allclose(from_ssd["t"], np.arange(1, round(stop / spec.step) + 1) * spec.step,
                               rtol=0, atol=1e-12)
    for n in ["t", *names]:
        np.testing.assert_array_equal(from_ssd[n], given[n])


@pytest.mark.parametrize("name", ["arm", "unicycle"])
def test_gauss_seidel_differs_from_libcosim(exported, name, tmp_path):
    """Our default ordering is not libcosim's: the difference is the one-step-old
    measurement and reference in the torque, a modelling difference, quantified here;
    it must exceed the comparison tolerance by far, or that test would prove nothing."""
    spec, ssp = exported[name]
    stop = 1.0
    theirs = libcosim(ssp, spec.step, stop, SIGNALS[name], tmp_path)
    ours = run_system(spec, stop=stop)
    diffs = max_rel_diff(ours, theirs, SIGNALS[name])
    report(f"{name}: libcosim vs master (gauss-seidel) to t = {stop:g}, max |diff| / max |signal|",
           {k: f"{v:.1e}" for k, v in diffs.items()})
    assert max(diffs.values()) > 1e3 * RTOL


def test_parameters_reach_libcosim(fmus, tmp_path):
    """The payload (Real) and integral action (Boolean), written by the CLI's --set:
    libcosim's run matches ours with them and differs from the nominal one."""
    names = SIGNALS["arm"]
    src = tmp_path / "arm.yaml"
    src.write_text(yaml.safe_dump(system_data("arm", fmus)))
    ssp = tmp_path / "arm-payload.ssp"
    sets = ["plant.delta_m2=5.0", "controller.integral=true"]
    assert cli_main(["export-ssp", str(src), "--out", str(ssp), *sum((["--set", s] for s in sets), [])]) == 0
    stop = 1.0
    spec = load("arm", fmus, {"plant.delta_m2": 5.0, "controller.integral": True})
    theirs = libcosim(ssp, spec.step, stop, names, tmp_path)
    ours = run_system(spec, stop=stop, exchange="jacobi")
    for n, d in max_rel_diff(ours, theirs, names).items():
        assert d <= RTOL, f"{n}: {d:.3e}"
    nominal = run_system(load("arm", fmus), stop=stop, exchange="jacobi")
    effect = max_rel_diff(nominal, theirs, names)
    report("arm: payload + integral action vs nominal, max |diff| / max |signal|",
           {k: f"{v:.1e}" for k, v in effect.items()})
    assert effect["plant.q2"] > 1e-3


# ------------------------------------------------------------------------------ errors
def test_cli_missing_fmu(fmus, tmp_path, capsys):
    data = system_data("arm", fmus)
    data["components"]["plant"]["fmu"] = "NoSuchArm.fmu"
    src = tmp_path / "broken.yaml"
    src.write_text(yaml.safe_dump(data))
    out = tmp_path / "broken.ssp"
    assert cli_main(["export-ssp", str(src), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "NoSuchArm.fmu" in err[0] and "components.plant.fmu" in err[0]
    assert not out.exists()


@pytest.mark.parametrize("setting, words", [
    ("plant.no_such_parameter=1", ["no variable", "no_such_parameter"]),
    ("nobody.delta_m2=1", ["no component", "nobody"]),
    ("plant.delta_m2", ["expected component.parameter=value"]),
    ("controller.integral=3", ["Boolean"]),
])
def test_cli_bad_setting(fmus, tmp_path, capsys, setting, words):
    src = tmp_path / "arm.yaml"
    src.write_text(yaml.safe_dump(system_data("arm", fmus)))
    out = tmp_path / "arm.ssp"
    assert cli_main(["export-ssp", str(src), "--out", str(out), "--set", setting]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and all(w in err[0] for w in words), err
    assert not out.exists()


def test_cli_missing_system_file(tmp_path, capsys):
    assert cli_main(["export-ssp", str(tmp_path / "nope.yaml"), "--out", str(tmp_path / "x.ssp")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope.yaml" in err[0] and "not found" in err[0]


def test_cli_needs_no_fmpy_until_an_export_runs():
    """Registering export-ssp must not import fmpy: the core's CLI runs without it."""
    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('fmpy', 'pythonfmu', 'libcosimpy'):\n"
        "            raise ImportError('blocked: ' + name)\n"
        "sys.meta_path.insert(0, Block())\n"
        "from taylor_npc.cli import main\n"
        "assert main(['presets']) == 0\n"
        "assert not any(k.split('.')[0] in ('fmpy', 'pythonfmu') for k in sys.modules)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=HANG_GUARD)
    assert proc.returncode == 0, proc.stderr[-2000:]
