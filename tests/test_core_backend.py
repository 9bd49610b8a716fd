"""The core backend: flat study parameters onto the core's scenarios, signals back."""

from __future__ import annotations

import math

import numpy as np
import pytest

from study_helpers import write_study
from taylor_npc import presets, simulate
from taylor_npc.archive import read_run
from taylor_npc.core_backend import CoreSystem
from taylor_npc.metrics import error_norm
from taylor_npc.study import run_study
from taylor_npc.study_schema import load_study


def test_parameters_are_the_presets_values():
    s = CoreSystem("arm-integral-printed")
    p = s.parameters()
    sc = presets.get("arm-integral-printed")
    assert p["h"] == sc.h and p["R"] == sc.R[0] and p["Q0"] == sc.Q0[0]
    assert p["integral"] == 1.0 and p["delta_m2"] == 5.0 and p["tau_max"] == math.inf
    assert s.scenario_for({}) == sc  # the defaults reproduce the preset exactly
    u = CoreSystem("unicycle")
    assert u.scenario_for({}) == presets.get("unicycle")
    assert u.groups() == {}


def test_mismatch_reaches_the_plant_only_and_switches_work():
    s = CoreSystem("arm-nominal-tight")
    sc = s.scenario_for({"delta_m2": 2.0, "m2": 6.0, "integral": 1, "Q0": 5e3, "observer": 0,
                         "tau_max": 300, "printed_alpha": 1, "h": 0.02})
    assert sc.plant.delta_m2 == 2.0 and sc.model.delta_m2 == 0.0
    assert sc.plant.m2 == sc.model.m2 == 6.0  # known to both
    assert sc.Q0 == (5e3, 5e3) and sc.observer is False and sc.tau_max == (300, 300)
    assert sc.coefficients == "printed" and sc.h == 0.02
    assert s.scenario_for({"integral": 0}).Q0 is None
    g = s.groups()["payload"]
    assert g.parameters == ("delta_m2", "delta_l2", "delta_I2")
    assert g.levels["paper"] == pytest.approx((5.0, 0.3, 1 / 6))


@pytest.mark.parametrize("preset", ["arm-nominal-tight", "unicycle"])
def test_signals_are_the_simulators_columns(preset):
    s = CoreSystem(preset)
    r = s.run({"t_final": 0.2}, seed=0)
    assert list(r.signals) == s.signal_names()
    direct = simulate(presets.get(preset).with_(t_final=0.2))
    np.testing.assert_array_equal(r.t, direct.t)
    if preset == "unicycle":
        np.testing.assert_array_equal(r.signals["plant.y"], direct["Z"][:, 1])
        np.testing.assert_array_equal(r.signals["controller.w"], direct["U"][:, 1])
    else:
        np.testing.assert_array_equal(r.signals["plant.q2"], direct["q"][:, 1])
        np.testing.assert_array_equal(r.signals["controller.tau1"], direct["tau"][:, 0])
        np.testing.assert_array_equal(r.signals["controller.q2_dot_hat"], direct["x_hat"][:, 3])


def test_core_study_end_to_end(tmp_path):
    header = "study: arm\nsystem: {backend: core, preset: arm-nominal-tight}\n"
    p = write_study(tmp_path, """\
        parameters: {t_final: 0.3}
        design:
          list: [{payload: nominal}, {payload: paper}, {h: -1}]
        metrics:
          e_max: {type: max_error, signals: [plant.q1, plant.q2],
                  references: [reference.q1_ref, reference.q2_ref]}
        """, header=header)
    s = load_study(p)
    res = run_study(s, tmp_path / "out", workers=2, stream=None)
    assert [r["status"] for r in res.runs] == ["ok", "ok", "failed"]
    assert "h must be" in res.runs[2]["error"]
    for r, case in zip(res.runs[:2], ("arm-nominal-tight", None)):
        back = read_run(tmp_path / "out" / r["file"])
        e = error_norm(back, ["plant.q1", "plant.q2"], ["reference.q1_ref", "reference.q2_ref"])
        assert r["metrics"]["e_max"] == pytest.approx(float(e.max()), rel=0, abs=0)
    sc = presets.get("arm-nominal-tight").with_(t_final=0.3, **{
        "plant.delta_m2": 5.0, "plant.delta_l2": 0.3, "plant.delta_I2": 1 / 6})
    direct = simulate(sc)
    e = np.linalg.norm(direct["q"] - direct["q_ref"], axis=1).max()
    assert res.runs[1]["metrics"]["e_max"] == e
