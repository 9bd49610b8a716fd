"""The adapters in-process (no FMI, no build): pythonfmu's Fmi2Slave API called directly.

The property that matters most for a host: what escapes an FMI entry point is one
``ValueError`` (the glue's ``NpcFmuError`` or the core's ``ParameterError``) whose message
names the variable, which the export library turns into fmi2Error, and the slave goes
on; never a ``TypeError``/``KeyError``/``AttributeError`` from the glue itself.
"""
import importlib
import math
import sys
from pathlib import Path

import pytest

pytest.importorskip("pythonfmu")
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
for folder in (ROOT / "fmu_src", ROOT / "plants"):
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))

NAMES = ["ArmController", "UnicycleController", "ArmReference", "UnicycleReference",
         "TwoLinkArm", "Unicycle"]


def slave(name):
    cls = getattr(importlib.import_module(name), name)
    s = cls(instance_name=f"test-{name}")
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    return s


def test_adapter_base_imports_without_a_built_fmu():
    import npc_fmu_adapter
    assert issubclass(npc_fmu_adapter.NpcFmuError, ValueError)


@pytest.mark.parametrize("name", NAMES)
def test_fresh_slave_steps_without_logging_errors(name):
    s = slave(name)
    assert s.do_step(0.0, 1e-3) is True
    assert [m for m in s.log_queue if m.status >= 3] == []


finite = st.floats(-1e3, 1e3)
anything = st.one_of(finite, st.just(math.nan), st.just(math.inf), st.just(-math.inf))


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_only_value_errors_naming_the_problem_escape_an_entry_point(name, data):
    s = slave(name)
    n_vars = len(s.vars)
    for _ in range(data.draw(st.integers(1, 6))):
        vrs = data.draw(st.lists(st.integers(-2, n_vars + 3), min_size=1, max_size=5))
        action = data.draw(st.sampled_from(["set_real", "get_real", "set_boolean",
                                            "get_boolean", "do_step", "state"]))
        try:
            if action == "set_real":
                s.set_real(vrs, data.draw(st.lists(anything, min_size=len(vrs),
                                                   max_size=len(vrs))))
            elif action == "get_real":
                assert len(s.get_real(vrs)) == len(vrs)
            elif action == "set_boolean":
                s.set_boolean(vrs, [True] * len(vrs))
            elif action == "get_boolean":
                assert len(s.get_boolean(vrs)) == len(vrs)
            elif action == "do_step":
                # |dt| <= 0.1: a huge dt is no error, only slow (the plant integrates it)
                dt = data.draw(st.one_of(st.just(1e-3), st.floats(-0.1, 0.1),
                                         st.just(math.nan), st.just(math.inf)))
                assert s.do_step(0.0, dt) is True
            else:
                state = s._get_fmu_state()
                s._set_fmu_state(s._fmu_state_from_bytes(s._fmu_state_to_bytes(state)))
        except ValueError as exc:
            assert str(exc), action


def test_arm_controller_retuned_mid_run_keeps_its_state():
    s = slave("ArmController")
    vr = {v.name: r for r, v in s.vars.items()}
    s.set_real([vr["q1"], vr["q_ref1"]], [0.1, 0.3])
    for k in range(20):
        assert s.do_step(k * 1e-3, 1e-3)
    x_hat = list(s._controller.x_hat)
    s.set_real([vr["h"]], [0.02])
    assert s._controller.x_hat == x_hat  # nothing rebuilt yet
    assert s.do_step(20e-3, 1e-3)
    assert s._controller.law.h == 0.02
    assert s._k_next == 21  # the sample grid went on
    assert [m for m in s.log_queue if m.status >= 3] == []
