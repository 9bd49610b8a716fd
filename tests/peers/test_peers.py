"""Peers in the core: computed torque, Kanayama, their controllers, the report, no casadi.

The NMPC tests live in test_peers_nmpc.py (they need the extra taylor-npc[peers]).
"""

import json
import math
from pathlib import Path
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from conftest import report
from taylor_npc import presets
from taylor_npc.control.arm_model import ArmParameters, coriolis, gravity, inertia
from taylor_npc.control.errors import ParameterError
from taylor_npc.control.law_arm import ArmLaw
from taylor_npc.peers.computed_torque import ComputedTorqueLaw
from taylor_npc.peers.kanayama import KanayamaLaw
from taylor_npc.peers.controllers import ComputedTorqueController, KanayamaController
from taylor_npc.peers.scenarios import ComputedTorqueScenario, KanayamaScenario, peer_of
from taylor_npc.report.peers import markdown_table, run_case
from taylor_npc.peers.controllers import simulate_timed
from taylor_npc.control.simulate import simulate


def random_points(rng, n=20):
    for _ in range(n):
        yield (tuple(rng.uniform(-2, 2, 4)), tuple(rng.uniform(-1, 1, 2)),
               tuple(rng.uniform(-2, 2, 2)), tuple(rng.uniform(-5, 5, 2)))


# ------------------------------------------------------------------ computed torque
@pytest.mark.parametrize("h", [0.005, 0.01, 0.05])
def test_paper_law_with_r0_q2_0_equals_computed_torque(h, rng):
    """Law (11) with R = 0, Q2 -> 0 is ComputedTorqueLaw with Kp = 10/(3h^2), Kd = 5/(2h)."""
    p = ArmParameters()
    paper = ArmLaw(p, h, 2e2, 1e-12, 0.0)
    ct = ComputedTorqueLaw(p, 10 / (3 * h**2), 5 / (2 * h))
    for x, qr, qdr, qddr in random_points(rng):
        # Q2 = 1e-12 moves alpha_2, alpha_3 by ~1e-14 relative: far below 1e-9
        np.testing.assert_allclose(paper.torque(x, qr, qdr, qddr, None),
                                   ct.torque(x, qr, qdr, qddr), rtol=1e-9, atol=1e-9)


def test_computed_torque_is_the_textbook_formula(rng):
    p = ArmParameters()
    Kp, Kd = np.array([400.0, 900.0]), np.array([40.0, 60.0])
    law = ComputedTorqueLaw(p, Kp, Kd)
    for x, qr, qdr, qddr in random_points(rng):
        q, qd = np.array(x[:2]), np.array(x[2:])
        v = np.array(qddr) - Kp * (q - qr) - Kd * (qd - qdr)
        expected = inertia(q, p) @ v + coriolis(q, qd, p) @ qd + gravity(q, p)
        np.testing.assert_allclose(law.torque(x, qr, qdr, qddr), expected, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("h", [0.002, 0.01, 0.1])
def test_matching_gains_are_the_closed_forms(h):
    law = ComputedTorqueLaw.matching(ArmParameters(), h, Q1=2e2)
    np.testing.assert_allclose(np.diag(law.Kp), 10 / (3 * h**2), rtol=1e-13)
    np.testing.assert_allclose(np.diag(law.Kd), 5 / (2 * h), rtol=1e-13)
    assert law.Ki is None
    # with Q0 (law (23), exact alpha_k of erratum 1, Q2 = 0): K_k = alpha_k / alpha_3
    q0, q1 = 1e4, 2e2
    a3 = h**7 / 252 * q0 + h**5 / 20 * q1
    pid = ComputedTorqueLaw.matching(ArmParameters(), h, Q1=q1, Q0=q0)
    np.testing.assert_allclose(np.diag(pid.Ki), h**4 / 24 * q0 / a3, rtol=1e-12)
    np.testing.assert_allclose(np.diag(pid.Kp), (h**5 / 30 * q0 + h**3 / 6 * q1) / a3, rtol=1e-12)
    np.testing.assert_allclose(np.diag(pid.Kd), (h**6 / 72 * q0 + h**4 / 8 * q1) / a3, rtol=1e-12)


def test_integral_law_with_r0_q2_0_equals_pid_computed_torque(rng):
    p, h = ArmParameters(), 0.01
    paper = ArmLaw(p, h, 2e2, 1e-12, 0.0, Q0=1e4)
    pid = ComputedTorqueLaw.matching(p, h, 2e2, 1e4)
    for x, qr, qdr, qddr in random_points(rng):
        e0 = tuple(rng.uniform(-0.1, 0.1, 2))
        np.testing.assert_allclose(paper.torque(x, qr, qdr, qddr, e0),
                                   pid.torque(x, qr, qdr, qddr, e0), rtol=1e-9, atol=1e-9)


def test_computed_torque_error_follows_its_characteristic_polynomial():
    """Nominal plant, measured velocities: e'' + Kd e' + Kp e = 0 (here Kp = 400, Kd = 40).

    Sampled with a zero-order hold the closed loop differs from the continuous one by
    O(Ts |lambda|) relative (|lambda| = 20 1/s, Ts = 1e-4: 2e-3), i.e. below
    2e-3 * 0.1 rad = 2e-4 rad on an initial error of 0.1 rad.
    """
    Kp, Kd, Ts = 400.0, 40.0, 1e-4
    sc = ComputedTorqueScenario(Kp=(Kp, Kp), Kd=(Kd, Kd), observer=False, Ts=Ts, t_final=0.5)
    sc = sc.with_(**{"reference.amplitude": 0.0})  # q_ref = 0: the error is q itself
    r = simulate(sc)
    assert r.error is None
    # critically damped, double root -20: e(t) = e0 (1 + 20 t) exp(-20 t)
    analytic = 0.1 * (1 + 20 * r.t) * np.exp(-20 * r.t)
    dev = np.abs(r["q"] - analytic[:, None]).max()
    report("computed torque vs e0 (1 + 20 t) exp(-20 t), max deviation [rad]", dev)
    assert dev < 2e-4


def test_computed_torque_validates_its_gains():
    with pytest.raises(ParameterError, match="Kp"):
        ComputedTorqueLaw(ArmParameters(), -1.0, 1.0)
    with pytest.raises(ParameterError, match="Kd"):
        ComputedTorqueLaw(ArmParameters(), 1.0, [1.0, 2.0, 3.0])
    with pytest.raises(ParameterError, match="h"):
        ComputedTorqueLaw.matching(ArmParameters(), 0.0)
    with pytest.raises(ParameterError, match="Kp and Kd"):
        ComputedTorqueScenario(Kp=(1.0, 1.0)).law()


def test_computed_torque_saturates():
    law = ComputedTorqueLaw(ArmParameters(), 1e4, 1e2, tau_max=(100.0, 50.0))
    assert law.torque((1.0, 1.0, 0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)) == [-100.0, -50.0]


# ------------------------------------------------------------------------- Kanayama
def test_kanayama_is_the_published_law(rng):
    Kx, Ky, Kt = 10.0, 64.0, 16.0
    law = KanayamaLaw(Kx, Ky, Kt)
    for _ in range(20):
        Z, Zr = rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3)
        vr, wr = rng.uniform(-5, 5, 2)
        Zr_dot = [vr * math.cos(Zr[2]), vr * math.sin(Zr[2]), wr]
        T = np.array([[math.cos(Z[2]), math.sin(Z[2]), 0], [-math.sin(Z[2]), math.cos(Z[2]), 0],
                      [0, 0, 1]])
        xe, ye, te = T @ (Zr - Z)  # Kanayama et al. (1990), eq. (3)
        expected = [vr * math.cos(te) + Kx * xe, wr + vr * (Ky * ye + Kt * math.sin(te))]
        np.testing.assert_allclose(law.control(Z, Zr, Zr_dot), expected, rtol=1e-12, atol=1e-12)


def test_kanayama_axle_reading_puts_the_centre_on_the_reference():
    """d = plant d: the axle centre tracks exactly, the measured point ends d away."""
    base = presets.get("unicycle").with_(x0=(0.3, -0.2, 0.1), t_final=2.0)
    r = simulate(peer_of(base, "kanayama", d_law=base.plant.d))
    assert r.error is None
    Z, Zr = r["Z"], r["Z_ref"]
    centre = Z[:, :2] - base.plant.d * np.c_[np.cos(Z[:, 2]), np.sin(Z[:, 2])]
    err_centre = np.hypot(*(centre - Zr[:, :2]).T)
    report("Kanayama d = 0.5: centre error at 2 s [m], measured point error [m]",
           (err_centre[-1], r["e_r"][-1]))
    assert err_centre[-1] < 1e-6
    assert abs(r["e_r"][-1] - base.plant.d) < 1e-6


def test_kanayama_measured_point_reading_leaves_a_residual_from_d():
    """d = 0 on the off-axis plant: a residual that vanishes when the plant has d = 0."""
    base = presets.get("unicycle").with_(x0=(0.3, -0.2, 0.1), t_final=2.0)
    off = simulate(peer_of(base, "kanayama"))
    on_axis = simulate(peer_of(base.with_(**{"plant.d": 0.0}), "kanayama"))
    report("Kanayama d = 0: residual at 2 s on the d = 0.5 plant, on the d = 0 plant [m]",
           (off["e_r"][-1], on_axis["e_r"][-1]))
    assert on_axis["e_r"][-1] < 1e-6
    assert 1e-3 < off["e_r"][-1] < base.plant.d


def test_kanayama_validates_its_gains():
    for kw, name in (({"Kx": 0.0}, "Kx"), ({"Ky": -1.0}, "Ky"), ({"Ktheta": math.nan}, "Ktheta"),
                     ({"d": -0.1}, "d")):
        with pytest.raises(ParameterError, match=name):
            KanayamaLaw(**kw)


# ---------------------------------------------------------------------- controllers
def test_computed_torque_controller_evaluate_is_pure_and_state_round_trips():
    sc = peer_of(presets.get("arm-integral-tight"), "computed_torque")
    c = sc.controller()
    assert isinstance(c, ComputedTorqueController) and c.law.integral
    ref = sc.reference.sampler(sc.Ts)
    y = [0.1, 0.1]
    for k in range(5):
        c.step(y, *ref.at(k))
        y = [y[0] + 1e-3, y[1] - 1e-3]
    state = c.get_state()
    a = c.evaluate(y, *ref.at(5))
    assert c.evaluate(y, *ref.at(5)) == a and c.get_state() == state
    tau = c.step(y, *ref.at(5))
    after = c.get_state()
    c.set_state(state)
    assert c.step(y, *ref.at(5)) == tau and c.get_state() == after


def test_computed_torque_controller_refuses_other_laws():
    with pytest.raises(TypeError, match="ComputedTorqueLaw"):
        ComputedTorqueController(presets.get("arm-nominal-tight").law(), 1e-3)


def test_kanayama_controller_convention():
    sc = KanayamaScenario()
    c = sc.controller()
    assert isinstance(c, KanayamaController)
    Zr, Zrd = sc.reference.evaluate(0.0)
    U, e = c.evaluate([0.0, 4.0, -math.pi], Zr, Zrd)
    assert c.get_state() == ((0.0, 0.0, 0.0),)
    assert c.step([0.0, 4.0, -math.pi], Zr, Zrd) == U
    assert c.get_state() == (tuple(e),)
    c.set_state(((1.0, 2.0, 3.0),))
    assert c.e == [1.0, 2.0, 3.0]


def test_peer_of_keeps_everything_but_the_controller():
    base = presets.get("arm-mismatch-tight")
    ct = peer_of(base, "computed_torque")
    assert ct.plant == base.plant and ct.reference == base.reference and ct.Ts == base.Ts
    assert ct.observer and ct.theta == base.theta
    with pytest.raises(ParameterError, match="controller"):
        peer_of(base, "kanayama")
    with pytest.raises(ParameterError, match="no field"):
        peer_of(base, "computed_torque", colour=1)


def test_timed_simulation_is_the_plain_simulation():
    sc = peer_of(presets.get("arm-nominal-tight").with_(t_final=0.2), "computed_torque")
    plain = simulate(sc)
    timed, times = simulate_timed(sc)
    assert np.array_equal(plain["q"], timed["q"]) and np.array_equal(plain["tau"], timed["tau"])
    assert len(times) == plain.t.size and min(times) > 0.0


def test_report_rows_and_table():
    rows = [run_case("nominal", "arm-nominal-tight", {}, c, t_final=0.6)
            for c in ("npc", "computed_torque")]
    rows.append(run_case("mismatch, integral action", "arm-integral-tight", {}, "nmpc_rti", 0.6))
    rows.append(run_case("paper", "unicycle", {}, "kanayama", 0.6))
    assert [r["status"] for r in rows[:2]] == ["ok", "ok"]
    assert rows[2]["status"].startswith("n/a")
    npc, ct = rows[0], rows[1]
    # R = 0 tracks tighter than R = 1e-12 at a higher torque peak (same h)
    assert ct["max_error_settled"] < npc["max_error_settled"]
    assert ct["max_u"] > npc["max_u"]
    table = markdown_table(rows)
    lines = table.splitlines()
    assert any(l.startswith("| nominal | computed_torque |") for l in lines)
    assert "### Unicycle" in table
    widths = {l.count("|") for l in lines if l.startswith("|")}
    assert len(widths) == 1  # no stray pipes inside cells


# --------------------------------------------------------------------- no casadi
def test_core_and_classic_peers_run_without_casadi():
    code = textwrap.dedent(
        """
        import sys
        class Block:
            def find_spec(self, name, path=None, target=None):
                if name.split('.')[0] == 'casadi':
                    raise ImportError('blocked: ' + name)
        sys.meta_path.insert(0, Block())
        import importlib
        for m in ['peers.computed_torque', 'peers.kanayama', 'peers.controllers', 'peers.scenarios',
                  'report.peers', 'studies.peer_backend', 'peers', 'cli', 'studies.core_backend']:
            importlib.import_module('taylor_npc.' + m)
        from taylor_npc import presets, simulate
        from taylor_npc.peers.scenarios import peer_of
        r = simulate(peer_of(presets.get('arm-nominal-tight').with_(t_final=0.05), 'computed_torque'))
        assert r.error is None
        try:
            peer_of(presets.get('arm-nominal-tight'), 'nmpc_rti').controller()
        except ImportError as exc:
            assert 'casadi' in str(exc), exc
        else:
            raise AssertionError('NMPC built without casadi')
        assert 'casadi' not in sys.modules
        print('ok')
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


# ------------------------------------------------------------------- shipped studies
# studies/peers/, not studies/: they run on the python backend (or, the -fmu one,
# tested in test_peers_fmu.py, on peer FMUs), which test_shipped_studies.py's cosim/core
# twin check of studies/*.yaml does not cover.
STUDIES = sorted(p for p in (Path(__file__).resolve().parents[2] / "studies" / "peers").glob("*.yaml")
                 if not p.stem.endswith("-fmu"))


def test_three_core_peer_studies_are_shipped():
    assert [p.name for p in STUDIES] == ["arm-integral.yaml", "arm.yaml", "unicycle.yaml"]


@pytest.mark.parametrize("path", STUDIES, ids=lambda p: p.name)
def test_shipped_peer_study_is_valid(path):
    from taylor_npc.studies.runner import plan_runs
    from taylor_npc.studies.schema import load_study

    runs = plan_runs(load_study(path))
    assert len(runs) == {"arm.yaml": 25, "arm-integral.yaml": 2, "unicycle.yaml": 4}[path.name]


def test_peer_study_runs_with_the_study_runner(tmp_path):
    """The unicycle study, shortened, through the runner: one archived run per case."""
    import csv

    from taylor_npc.studies.runner import run_study
    from taylor_npc.studies.schema import load_study

    text = next(p for p in STUDIES if p.name == "unicycle.yaml").read_text()
    text = text.replace("design:", "parameters: {experiment.stop: 0.6}\ndesign:").replace(
        "window: [0.5, 3.0]", "window: [0.5, 0.6]")
    study_file = tmp_path / "peers-unicycle.yaml"
    study_file.write_text(text)
    outcome = run_study(load_study(study_file), tmp_path / "out", workers=1, stream=None)
    assert outcome.n_failed == 0
    rows = list(csv.DictReader(open(tmp_path / "out" / "summary.csv")))
    assert sorted(r["controller"] for r in rows) == ["kanayama", "kanayama", "npc", "npc"]
    direct = run_case("limited", "unicycle", {"u_max": (30.0, 20.0)}, "kanayama", t_final=0.6)
    (row,) = [r for r in rows
              if r["controller"] == "kanayama" and float(r["controller.v_max"]) == 30.0]
    assert float(row["e_max_settled"]) == pytest.approx(direct["max_error_settled"], rel=1e-12)


def test_peer_system_rejects_a_bad_controller_index():
    from taylor_npc.common.records import RunFailure
    from taylor_npc.studies.peer_backend import PeerSystem

    s = PeerSystem("arm-nominal-tight")
    assert s.groups()["controller"].levels["nmpc_rti"] == (4.0,)
    with pytest.raises(RunFailure, match="controller must be an index"):
        s.run({"controller.peer": 7.0, "experiment.stop": 0.01}, 0)
    with pytest.raises(ValueError, match="controller must be one of"):
        PeerSystem("unicycle", "computed_torque")


def test_peers_cli_writes_the_table(tmp_path):
    from taylor_npc.cli import main

    out = tmp_path / "peers"
    assert main(["peers", "--out", str(out), "--t-final", "0.6", "--only", "unicycle",
                 "--quiet"]) == 0
    md = (out / "peers.md").read_text()
    rows = json.loads((out / "peers.json").read_text())
    assert [(r["case"], r["controller"]) for r in rows] == [
        ("paper", "npc"), ("paper", "kanayama"),
        ("v_max = 30 m/s, w_max = 20 rad/s", "npc"), ("v_max = 30 m/s, w_max = 20 rad/s", "kanayama")]
    assert "| paper | kanayama |" in md and "### Two-link arm" not in md


def test_report_says_when_casadi_is_missing(monkeypatch):
    import importlib.util

    from taylor_npc.report import peers as peers_report

    real = importlib.util.find_spec
    monkeypatch.setattr(peers_report.importlib.util, "find_spec",
                        lambda name, *a: None if name == "casadi" else real(name, *a))
    row = run_case("nominal", "arm-nominal-tight", {}, "nmpc_rti", t_final=0.1)
    assert row["status"] == "n/a (pip install taylor-npc[peers])"


def test_hyphenated_nmpc_names_of_0_1_0_are_still_accepted():
    from taylor_npc.peers.scenarios import ARM_PEERS, DEPRECATED_NAMES, peer_of

    assert all("-" not in n for n in ARM_PEERS)
    sc = presets.get("arm-nominal-tight")
    for old, new in DEPRECATED_NAMES.items():
        assert peer_of(sc, old) == peer_of(sc, new)
