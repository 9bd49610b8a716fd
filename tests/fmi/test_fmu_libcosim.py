"""The FMUs in OSP's libcosim (libcosimpy) give the same results as in fmpy.

libcosim keeps time in integer nanoseconds and hands the FMU ``t_k = ns_k / 1e9`` and
``dt = t_(k+1) - t_k`` (a difference of two such doubles, not ``step / 1e9``); the fmpy
runs below use the same doubles, so the comparison is exact. The step size is passed
explicitly to the execution (``from_step_size``).
"""
import math

import numpy as np
import pytest

pytest.importorskip("libcosimpy")
from libcosimpy.CosimEnums import CosimVariableType  # noqa: E402
from libcosimpy.CosimExecution import CosimExecution  # noqa: E402
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level  # noqa: E402
from libcosimpy.CosimObserver import CosimObserver  # noqa: E402
from libcosimpy.CosimSlave import CosimLocalSlave  # noqa: E402

from fmpy_tools import OK, Instance  # noqa: E402

STEP_NS = 1_000_000  # 1 ms
N = 200

SINGLE = {  # initial values (inputs held), observed outputs
    "TwoLinkArm": ({"tau1": 150.0, "tau2": 30.0, "f_v": 10.0, "f_c": 10.0},
                   ["q1", "q2", "q_dot1", "q_dot2"]),
    "ArmReference": ({}, ["q_ref1", "q_dot_ref2", "q_ddot_ref1", "r"]),
    "ArmController": ({"q1": 0.1, "q2": 0.1, "q_ref1": 0.3, "q_dot_ref1": 0.2},
                      ["tau1", "tau2", "q_hat1", "q_dot_hat1"]),
    "UnicycleController": ({"x": 0.0, "y": 4.0, "theta": -math.pi, "x_dot_ref": 15.0},
                           ["v", "w"]),
    "UnicycleReference": ({}, ["x_ref", "y_ref", "theta_ref"]),
    "Unicycle": ({"v": 2.0, "w": 0.5}, ["x", "y", "theta"]),
}


@pytest.fixture(autouse=True)
def quiet_libcosim():
    log_output_level(CosimLogLevel.ERROR)


def t_of(k: int) -> float:
    return (k * STEP_NS) / 1e9  # libcosim's time point as a double


def variable_refs(execution, index):
    return {v.name.decode(): v.reference for v in execution.slave_variables(index)}


def set_initial(execution, index, refs, values, types):
    for name, value in values.items():
        if types[name] == "Boolean":
            execution.boolean_initial_value(index, refs[name], bool(value))
        else:
            execution.real_initial_value(index, refs[name], float(value))


def run_libcosim(fmus, slaves, connections, observed, n=N):
    """``slaves``: {instance: (fmu name, initial values)}; ``connections``:
    [(from instance, output, to instance, input)]; ``observed``: {instance: [names]}.
    Returns {instance: array (n, len(names))}, rows after steps 1..n."""
    execution = CosimExecution.from_step_size(step_size=STEP_NS)
    index, refs = {}, {}
    for inst, (fmu, values) in slaves.items():
        slave = CosimLocalSlave(fmu_path=str(fmus[fmu]), instance_name=inst)
        index[inst] = execution.add_local_slave(local_slave=slave)
        refs[inst] = variable_refs(execution, index[inst])
        set_initial(execution, index[inst], refs[inst], values,
                    {name: ("Boolean" if isinstance(v, bool) else "Real")
                     for name, v in values.items()})
    for src, out, dst, inp in connections:
        assert 0 == execution.connect_real_variables(index[src], refs[src][out],
                                                     index[dst], refs[dst][inp])
    series = CosimObserver.create_time_series()
    execution.add_observer(observer=series)
    for inst, names in observed.items():
        for name in names:
            series.start_time_series(index[inst], refs[inst][name], CosimVariableType.REAL)
    assert execution.step(step_count=n)
    out = {}
    for inst, names in observed.items():
        cols = []
        for name in names:
            # from_step=1: libcosimpy 0.0.6 trims the buffer by counting zero step
            # numbers, which drops one real sample when step 0 is included.
            _, steps, values = series.time_series_real_samples(
                index[inst], refs[inst][name], from_step=1, sample_count=n)
            assert list(steps) == list(range(1, n + 1))
            cols.append(values)
        out[inst] = np.array(cols).T
    return out


@pytest.mark.parametrize("name", sorted(SINGLE))
def test_single_fmu_libcosim_equals_fmpy(fmus, name):
    values, outputs = SINGLE[name]
    cosim = run_libcosim(fmus, {"a": (name, values)}, [], {"a": outputs})["a"]
    inst = Instance(fmus[name], "a")
    assert inst.initialize(**values) == OK
    rows = []
    for k in range(N):
        assert inst.step(t_of(k), t_of(k + 1) - t_of(k)) == OK
        rows.append(inst.get(outputs))
    inst.free()
    np.testing.assert_array_equal(cosim, np.array(rows))
    assert np.all(np.isfinite(cosim))
    if name != "UnicycleController":  # law (30) has no memory: constant inputs, constant U
        assert np.ptp(cosim, axis=0).max() > 0.0


REFERENCE = ["q_ref1", "q_ref2", "q_dot_ref1", "q_dot_ref2", "q_ddot_ref1", "q_ddot_ref2"]
ARM_LINKS = ([("ref", n, "ctl", n) for n in REFERENCE]
             + [("arm", n, "ctl", n) for n in ("q1", "q2", "q_dot1", "q_dot2")]
             + [("ctl", "tau1", "arm", "tau1"), ("ctl", "tau2", "arm", "tau2")])


def fmpy_jacobi(fmus, slaves, connections, observed, n=N):
    """libcosim's fixed-step scheme replayed with fmpy: every instance gets the
    outputs its sources had after the previous step, then all step."""
    inst = {name: Instance(fmus[fmu], name) for name, (fmu, _) in slaves.items()}
    for name, (_, values) in slaves.items():
        assert inst[name].initialize(**values) == OK

    def transfer():  # read every output first, then set: as libcosim does after a step
        values = [(dst, inp, inst[src].get([out])[0]) for src, out, dst, inp in connections]
        for dst, inp, value in values:
            inst[dst].set(**{inp: value})

    rows = {name: [] for name in observed}
    transfer()
    for k in range(n):
        for i in inst.values():
            assert i.step(t_of(k), t_of(k + 1) - t_of(k)) == OK, i.messages
        for name, names in observed.items():
            rows[name].append(inst[name].get(names))
        transfer()
    for i in inst.values():
        i.free()
    return {name: np.array(r) for name, r in rows.items()}


def test_closed_loop_libcosim_equals_fmpy_jacobi(fmus):
    slaves = {"ref": ("ArmReference", {}), "ctl": ("ArmController", {}),
              "arm": ("TwoLinkArm", {})}
    observed = {"arm": ["q1", "q2"], "ctl": ["tau1", "tau2"]}
    cosim = run_libcosim(fmus, slaves, ARM_LINKS, observed)
    replay = fmpy_jacobi(fmus, slaves, ARM_LINKS, observed)
    for name in observed:
        np.testing.assert_array_equal(cosim[name], replay[name])
    # and the loop tracks: the arm approaches the 1.5 rad set-point's prefiltered path
    assert abs(cosim["arm"][-1, 0] - cosim["arm"][0, 0]) > 0.05
