"""The peer FMUs in the co-simulation master against the core, and as drop-in controllers.

Same reasoning and tolerance as test_cosim.py: the master and the core run the same
controller and plant code sampled at the same instants, so they agree to 1e-9 rad
(ten times the measured integration error), far below any sampling or ordering slip.
"""

from pathlib import Path
from xml.etree import ElementTree
import zipfile

import numpy as np
import pytest

from conftest import report
from taylor_npc import presets
from taylor_npc.peers.scenarios import peer_of
from taylor_npc.control.simulate import simulate

pytest.importorskip("fmpy")
from taylor_npc.cosim.master import run_system  # noqa: E402
from taylor_npc.cosim.system import load_system  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SYSTEMS = ROOT / "studies" / "systems"
TOL = 1e-9
MISMATCH = {"plant.delta_m2": 5.0, "plant.delta_l2": 0.3, "plant.delta_I2": 1 / 6,
            "plant.f_v": 10.0, "plant.f_c": 10.0}


@pytest.fixture(autouse=True)
def _fmu_env(fmus, monkeypatch):
    monkeypatch.setenv("TAYLOR_NPC_FMU_DIR", str(next(iter(fmus.values())).parent))


def variables(fmu: Path, causality: str) -> list[tuple[str, str | None]]:
    with zipfile.ZipFile(fmu) as zf:
        root = ElementTree.fromstring(zf.read("modelDescription.xml"))
    return [(v.get("name"), v.find("Real").get("unit") if v.find("Real") is not None else None)
            for v in root.find("ModelVariables") if v.get("causality") == causality]


@pytest.mark.parametrize("peer, product", [("ComputedTorqueController", "ArmController"),
                                           ("KanayamaController", "UnicycleController"),
                                           ("NmpcController", "ArmController")])
def test_peer_has_the_inputs_and_outputs_of_the_product(fmus, peer, product):
    for causality in ("input", "output"):
        assert variables(fmus[peer], causality) == variables(fmus[product], causality)


ARM_CASES = {
    "nominal, observer": ({}, "arm-nominal-tight", {}),
    "mismatch": (MISMATCH, "arm-mismatch-tight", {}),
    "integral action": ({**MISMATCH, "controller.integral": True}, "arm-integral-tight", {}),
    "measured velocities": ({"controller.observer": False}, "arm-nominal-tight", {"observer": False}),
}


@pytest.mark.parametrize("case", list(ARM_CASES))
def test_computed_torque_fmu_matches_the_core(case):
    overrides, preset, changes = ARM_CASES[case]
    r = run_system(load_system(SYSTEMS / "arm-computed-torque.yaml", overrides), stop=1.0)
    assert r.error is None
    core_sc = peer_of(presets.get(preset).with_(t_final=1.0, **changes), "computed_torque")
    if core_sc.Q0 is not None:
        # the FMU holds one Kp/Kd (the PD values) and Ki of (23): give the core the same
        pd = peer_of(presets.get("arm-nominal-tight"), "computed_torque").law()
        pid = core_sc.law()
        core_sc = core_sc.__class__(**{**core_sc.__dict__, "Kp": tuple(np.diag(pd.Kp)),
                                       "Kd": tuple(np.diag(pd.Kd)), "Ki": tuple(np.diag(pid.Ki))})
    core = simulate(core_sc)
    q = np.c_[r.signals["plant.q1"], r.signals["plant.q2"]]
    tau = np.c_[r.signals["controller.tau1"], r.signals["controller.tau2"]]
    dq = np.abs(q - core["q"]).max()
    dtau = np.abs(tau - core["tau"]).max() / np.abs(core["tau"]).max()
    report(f"computed torque FMU {case}: max |dq| [rad], relative torque difference", (dq, dtau))
    assert dq < TOL and dtau < TOL


def test_kanayama_fmu_matches_the_core():
    limits = {"controller.v_max": 30.0, "controller.w_max": 20.0}
    r = run_system(load_system(SYSTEMS / "unicycle-kanayama.yaml", limits))
    assert r.error is None
    core = simulate(peer_of(presets.get("unicycle").with_(u_max=(30.0, 20.0)), "kanayama"))
    Z = np.c_[r.signals["plant.x"], r.signals["plant.y"], r.signals["plant.theta"]]
    U = np.c_[r.signals["controller.v"], r.signals["controller.w"]]
    report("Kanayama FMU: max |dZ|, relative input difference",
           (np.abs(Z - core["Z"]).max(), np.abs(U - core["U"]).max() / np.abs(core["U"]).max()))
    assert np.abs(Z - core["Z"]).max() < TOL
    assert np.abs(U - core["U"]).max() < TOL * np.abs(core["U"]).max()


def test_computed_torque_fmu_reports_a_bad_gain():
    r = run_system(load_system(SYSTEMS / "arm-computed-torque.yaml", {"controller.Kp_11": -1.0}),
                   stop=0.01)
    assert r.error is not None and "Kp" in r.error


# ------------------------------------- FMI behaviour, as the product FMUs'
# fmi2Reset and the FMU state round trip of every FMU, the peers' and the NMPC's included:
# tests/fmi/test_fmu_fmpy.py (one parametrised test each).
DT = 1e-3


BAD = [  # (FMU, values set in initialisation, inputs set before the step, message, fix)
    ("ComputedTorqueController", {"Kd_22": -1.0}, {}, "Kd_22 must be a finite number > 0",
     {"Kd_22": 250.0}),
    ("ComputedTorqueController", {"theta": 0.0}, {}, "theta must be a finite number > 0",
     {"theta": 50.0}),
    ("ComputedTorqueController", {}, {"q_ref2": float("nan")}, "input q_ref2 = nan is not finite",
     {"q_ref2": 0.0}),
    ("KanayamaController", {"Ky": 0.0}, {}, "Ky must be a finite number > 0", {"Ky": 64.0}),
    ("KanayamaController", {"d": -0.5}, {}, "d must be a finite number >= 0", {"d": 0.0}),
]


@pytest.mark.parametrize("name,init,inputs,message,fix", BAD,
                         ids=[f"{b[0]}-{b[3][:24]}" for b in BAD])
def test_peer_fmu_bad_value_is_an_error_with_one_clear_message(fmus, name, init, inputs,
                                                                 message, fix):
    from fmpy_tools import ERROR, OK, Instance

    inst = Instance(fmus[name], name)
    logged = len(inst.messages)
    status = inst.initialize(**init)
    if status == ERROR:  # a parameter the core refuses: fmi2ExitInitializationMode fails
        assert len(inst.errors()) == 1 and message in inst.errors()[0], inst.messages
        inst.set(**fix)
        assert inst.call(inst.slave.exitInitializationMode) == OK
    else:
        inst.set(**inputs)
        logged = len(inst.messages)
        assert inst.step(0.0, DT) == ERROR
        new = inst.messages[logged:]
        assert [s for s, _, _ in new] == [ERROR], new
        assert message in new[0][2], new
        inst.set(**fix)
    assert inst.step(0.0, DT) == OK, inst.messages[logged:]
    inst.free()


# --------------------------------------------------------- NMPC FMU (extra [peers])
@pytest.mark.parametrize("solver", ["ipopt", "rti"])
def test_nmpc_fmu_matches_the_core(fmus, solver):
    """IPOPT is bitwise repeatable; RTI agrees to rounding per sample (qpOASES hot start)."""
    pytest.importorskip("casadi")
    overrides = {"controller.rti": solver == "rti", "controller.tau_max1": 1000.0,
                 "controller.tau_max2": 1000.0}
    r = run_system(load_system(SYSTEMS / "arm-nmpc.yaml", overrides), stop=0.3)
    assert r.error is None
    sc = presets.get("arm-nominal-tight").with_(t_final=0.3, tau_max=(1000.0, 1000.0))
    core = simulate(peer_of(sc, f"nmpc_{solver}"))
    q = np.c_[r.signals["plant.q1"], r.signals["plant.q2"]]
    tau = np.c_[r.signals["controller.tau1"], r.signals["controller.tau2"]]
    dq = np.abs(q - core["q"]).max()
    dtau = np.abs(tau - core["tau"]).max() / np.abs(core["tau"]).max()
    report(f"NMPC FMU ({solver}) vs core: max |dq| [rad], relative torque difference", (dq, dtau))
    assert np.abs(tau).max() <= 1000.0 + 1e-6
    assert dq < TOL and dtau < TOL


@pytest.mark.parametrize("case, preset, changes, fmu, controller", [
    ("mismatch", "arm-mismatch-tight", {}, MISMATCH, "computed_torque"),
    ("measured velocities", "arm-nominal-tight", {"observer": False},
     {"controller.observer": False}, "npc"),
    ("limited", "unicycle", {"u_max": (30.0, 20.0)},
     {"controller.v_max": 30.0, "controller.w_max": 20.0}, "kanayama"),
])
def test_report_via_master_equals_the_report_via_core(case, preset, changes, fmu, controller):
    from taylor_npc.report.peers import run_case

    core = run_case(case, preset, changes, controller, t_final=0.8)
    master = run_case(case, preset, changes, controller, t_final=0.8, fmu_parameters=fmu,
                      via="master")
    assert master["status"] == core["status"] == "ok"
    for key in ("rms_error", "max_error_settled", "max_u"):
        np.testing.assert_allclose(master[key], core[key], rtol=1e-9, err_msg=key)
    assert master["steps"] == core["steps"] and master["loop_us"] > 0


def test_shipped_fmu_peer_study_is_valid():
    from taylor_npc.studies.runner import plan_runs
    from taylor_npc.studies.schema import load_study

    assert len(plan_runs(load_study(ROOT / "studies" / "peers" / "computed-torque-fmu.yaml"))) == 4


def test_computed_torque_fmu_study_equals_the_core_peer_study(fmus, tmp_path):
    """The shipped cosim study, shortened, gives the core peer study's metrics."""
    import csv

    import yaml

    from taylor_npc.studies.peer_backend import PeerSystem
    from taylor_npc.studies.runner import run_study
    from taylor_npc.studies.schema import load_study

    fmu_dir = str(next(iter(fmus.values())).parent)
    system = yaml.safe_load((SYSTEMS / "arm-computed-torque.yaml").read_text())
    system["fmu_dir"] = fmu_dir  # worker processes resolve the FMUs from the file alone
    (tmp_path / "systems").mkdir()
    (tmp_path / "peers").mkdir()
    (tmp_path / "systems" / "arm-computed-torque.yaml").write_text(yaml.safe_dump(system))
    study = yaml.safe_load((ROOT / "studies" / "peers" / "computed-torque-fmu.yaml").read_text())
    study["parameters"] = {"experiment.stop": 0.6}
    study["metrics"]["e_max_settled"]["window"] = [0.5, 0.6]
    (tmp_path / "peers" / "study.yaml").write_text(yaml.safe_dump(study, sort_keys=False))
    outcome = run_study(load_study(tmp_path / "peers" / "study.yaml"), tmp_path / "out", workers=1,
                        stream=None)
    assert outcome.n_failed == 0
    rows = list(csv.DictReader(open(tmp_path / "out" / "summary.csv")))
    assert len(rows) == 4
    core = PeerSystem("arm-nominal-tight", "computed_torque")
    from taylor_npc.studies.metrics import compute_metrics

    (row,) = [r for r in rows if r["mismatch"] == "paper"]
    mismatch = dict(zip(core.groups()["mismatch"].parameters, core.groups()["mismatch"].levels["paper"]))
    result = core.run({**mismatch, "experiment.stop": 0.6}, 0)
    expected = compute_metrics(study["metrics"], result)
    for key in ("e_rms", "e_max_settled", "tau_max_abs"):
        assert float(row[key]) == pytest.approx(expected[key], rel=1e-9), key
