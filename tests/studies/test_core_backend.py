"""The core backend: study parameters onto the core's scenarios, signals back, and the
same names (and defaults) as the co-simulated system files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from study_helpers import write_study
from taylor_npc import presets, simulate
from taylor_npc.archive.runs import read_run
from taylor_npc.studies.core_backend import CoreSystem
from taylor_npc.studies.metrics import error_norm
from taylor_npc.studies.runner import run_study
from taylor_npc.studies.schema import load_study

SYSTEMS = Path(__file__).resolve().parents[2] / "studies" / "systems"
Q = ["plant.q1", "plant.q2"]
QREF = ["reference.q_ref1", "reference.q_ref2"]


@pytest.mark.parametrize("name", sorted(presets.PRESETS))
def test_defaults_reproduce_every_preset(name):
    assert CoreSystem(name).scenario_for({}) == presets.get(name)


def test_parameters_are_the_presets_values():
    p = CoreSystem("arm-integral-printed").parameters()
    sc = presets.get("arm-integral-printed")
    assert p["controller.h"] == sc.h and p["controller.R_11"] == sc.R[0]
    assert p["controller.Q0_22"] == sc.Q0[1] and p["controller.integral"] == 1.0
    assert p["plant.delta_m2"] == 5.0 and p["controller.tau_max1"] == 0.0  # 0: no limit
    assert p["experiment.stop"] == sc.t_final
    assert CoreSystem("unicycle").groups() == {}


def test_mismatch_reaches_the_plant_only_and_switches_work():
    s = CoreSystem("arm-nominal-tight")
    sc = s.scenario_for({"plant.delta_m2": 2.0, "plant.m2": 6.0, "controller.integral": 1,
                         "controller.Q0_11": 5e3, "controller.observer": 0,
                         "controller.tau_max1": 300, "controller.printed_alpha": 1,
                         "controller.h": 0.02, "controller.ping": 1,
                         "reference.printed_reading": 1})
    assert sc.plant.delta_m2 == 2.0 and sc.model.delta_m2 == 0.0
    assert sc.plant.m2 == 6.0 and sc.model.m2 == 5.0  # the controller's model is separate
    assert sc.Q0 == (5e3, 1e4) and sc.observer is False and sc.tau_max == (300, None)
    assert sc.coefficients == "printed" and sc.h == 0.02 and sc.method == "ping"
    assert sc.reference.reading == "printed"
    assert s.scenario_for({"controller.integral": 0}).Q0 is None
    g = s.groups()["payload"]
    assert g.parameters == ("plant.delta_m2", "plant.delta_l2", "plant.delta_I2")
    assert g.levels["paper"] == pytest.approx((5.0, 0.3, 1 / 6))


@pytest.mark.parametrize("preset", ["arm-nominal-tight", "unicycle"])
def test_signals_are_the_simulators_columns(preset):
    s = CoreSystem(preset)
    r = s.run({"experiment.stop": 0.2}, seed=0)
    assert list(r.signals) == s.signal_names()
    direct = simulate(presets.get(preset).with_(t_final=0.2))
    np.testing.assert_array_equal(r.t, direct.t)
    if preset == "unicycle":
        np.testing.assert_array_equal(r.signals["plant.y"], direct["Z"][:, 1])
        np.testing.assert_array_equal(r.signals["controller.w"], direct["U"][:, 1])
        np.testing.assert_array_equal(r.signals["controller.e_x"],
                                      direct["Z"][:, 0] - direct["Z_ref"][:, 0])
    else:
        np.testing.assert_array_equal(r.signals["plant.q2"], direct["q"][:, 1])
        np.testing.assert_array_equal(r.signals["controller.tau1"], direct["tau"][:, 0])
        np.testing.assert_array_equal(r.signals["controller.q_dot_hat2"], direct["x_hat"][:, 3])


@pytest.mark.parametrize("system, preset", [("arm.yaml", "arm-nominal-tight"),
                                            ("unicycle.yaml", "unicycle")])
def test_same_names_and_defaults_as_the_cosimulated_system(fmus, monkeypatch, system, preset):
    from taylor_npc.studies.backends import resolve_system

    monkeypatch.setenv("TAYLOR_NPC_FMU_DIR", str(next(iter(fmus.values())).parent))
    cosim = resolve_system(str(SYSTEMS / system), SYSTEMS)
    core = CoreSystem(preset)
    assert cosim.parameters() == core.parameters()
    assert sorted(cosim.signal_names()) == sorted(core.signal_names())
    # the cosimulated system also has the group fmus (which twins run: issue 14)
    groups = {k: g.parameters for k, g in cosim.groups().items()}
    assert groups.pop("fmus") == ("system.fmus",)
    assert groups == {k: g.parameters for k, g in core.groups().items()}


def test_core_study_end_to_end(tmp_path):
    header = "study: arm\nsystem: {backend: core, preset: arm-nominal-tight}\n"
    p = write_study(tmp_path, """\
        parameters: {experiment.stop: 0.3}
        design:
          list: [{payload: nominal}, {payload: paper}, {controller.h: -1}]
        metrics:
          e_max: {type: max_error, signals: [plant.q1, plant.q2],
                  references: [reference.q_ref1, reference.q_ref2]}
        """, header=header)
    res = run_study(load_study(p), tmp_path / "out", workers=2, stream=None)
    assert [r["status"] for r in res.runs] == ["ok", "ok", "failed"]
    assert "h must be" in res.runs[2]["error"]
    for r in res.runs[:2]:
        back = read_run(tmp_path / "out" / r["file"])
        assert r["metrics"]["e_max"] == float(error_norm(back, Q, QREF).max())
    sc = presets.get("arm-nominal-tight").with_(t_final=0.3, **{
        "plant.delta_m2": 5.0, "plant.delta_l2": 0.3, "plant.delta_I2": 1 / 6})
    direct = simulate(sc)
    assert res.runs[1]["metrics"]["e_max"] == np.linalg.norm(direct["q"] - direct["q_ref"],
                                                             axis=1).max()
