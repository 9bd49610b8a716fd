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
from taylor_npc.peer_scenarios import peer_of
from taylor_npc.simulate import simulate

pytest.importorskip("fmpy")
from taylor_npc.cosim import run_system  # noqa: E402
from taylor_npc.system import load_system  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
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
                                           ("KanayamaController", "UnicycleController")])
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
