"""Twin parity over the whole declaration (issue 19, point 2).

Generated from each native FMU's model description, not from a list of names: every
parameter (causality ``parameter``, variability ``fixed`` or ``tunable``) gets a
non-default legal value (:func:`non_default`), and the closed loop it belongs to runs
through the fmpy master with the Python twins and with the native ones. Each FMU is
varied in one loop, its first shipped system (:data:`LOOPS`); every output of every
component is recorded.

Configurations
    C0: every non-Boolean parameter of the loop's varied FMUs at its non-default value,
    every Boolean at its start; then C0 with each Boolean flipped, and with each pair of
    Booleans of one FMU flipped (a Boolean may matter only with another one:
    ``printed_alpha`` with ``integral``).
Parity
    In every configuration both twins' signals agree within 1e-9, relative to the
    signal's largest magnitude (at least 1).
Coverage
    For every parameter the test finds two native runs that differ in that parameter
    alone and whose signals differ (bitwise): a non-Boolean put back to its start in a
    configuration, or, where nothing changes there (the non-default saturation can mask
    a weight), set alone on the start values; a Boolean flipped between two
    configurations. A parameter declared but not implemented in C gives the bits of its
    start value and fails here; in a pair found on the start values the Python twin
    must agree too, so an implementation that differs fails the parity. A few
    parameters matter only in a context the generated values do not reach
    (:data:`PROBES`, with the reason), and a few change nothing in either twin
    (:data:`NO_EFFECT`, with the reason; checked to change nothing).
"""
from __future__ import annotations

import ctypes
import itertools
import math
import subprocess
from dataclasses import replace
from pathlib import Path
from typing import Dict, FrozenSet, List, Optional, Tuple

import numpy as np
import pytest

pytest.importorskip("fmpy")
from fmpy import read_model_description  # noqa: E402

from conftest import report  # noqa: E402
from taylor_npc.fmi.native import CFLAGS, NATIVE, NATIVE_MODELS  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SYSTEMS = ROOT / "studies" / "systems"

#: shipped system -> the components whose parameters it varies (each FMU in one loop)
LOOPS = {
    "arm": ("reference", "controller", "plant"),
    "arm-computed-torque": ("controller",),
    "unicycle": ("reference", "controller", "plant"),
    "unicycle-kanayama": ("controller",),
}
#: (FMU, parameter) -> why it changes nothing in the closed loop of either twin
NO_EFFECT = {
    ("ArmController", "l2"): "the arm's dynamics (31) depend on link 2 through lc2 only "
                             "(the law's model is the nominal one)",
    ("ComputedTorqueController", "l2"): "as ArmController's l2",
    ("TwoLinkArm", "l2"): "(31) depends on link 2 through lc2 and delta_l2 (erratum 5)",
}
#: (FMU, parameter) -> (why, the other parameters of that FMU set on the start values,
#: the parameter's value there): the parameter matters only in that context.
_TIGHT = ("a 1 ms communication step of the smooth plant is one Dormand-Prince step "
          "at any tolerance the generated values give; tight tolerances make it sub-step")
PROBES = {
    ("TwoLinkArm", "rtol"): (_TIGHT, {"atol": 1e-16}, 1e-13),
    ("TwoLinkArm", "atol"): (_TIGHT, {"rtol": 1e-16}, 1e-13),
    ("Unicycle", "rtol"): (_TIGHT, {"atol": 1e-16}, 1e-13),
    ("Unicycle", "atol"): (_TIGHT, {"rtol": 1e-16}, 1e-13),
    ("TwoLinkArm", "coulomb_width"): ("the friction's tanh(q_dot / width) needs f_c > 0 "
                                      "and |q_dot| near width (it is 1.0 to the bit "
                                      "beyond 19 widths)", {"f_c": 2.0}, 0.02),
}
STOP = 0.05  # s: 50 communication steps, 25 samples at the non-default Ts = 2 ms
LIMIT = 1e-9

Key = Tuple[str, str]  # (component, parameter)
Config = FrozenSet[Key]  # the flipped Booleans


def non_default(variable) -> object:
    """A legal value other than the start, from the declared type, start, min and max.

    Boolean: the other value. Integer: start + 1. Real: twice the start (2 where the
    start is 0; an integer stays an integer), moved halfway to a bound it would cross.
    """
    kind, start = variable.type, variable.start
    if kind == "Boolean":
        return not start_value(variable)
    lo = None if variable.min is None else float(variable.min)
    hi = None if variable.max is None else float(variable.max)
    s = float(start or 0.0)
    value = s + 1 if kind in ("Integer", "Enumeration") else (2.0 * s if s != 0.0 else 2.0)
    if hi is not None and value > hi:
        value = (s + hi) / 2.0
    if lo is not None and value < lo:
        value = (s + lo) / 2.0
    assert value != s, variable.name
    return int(value) if kind in ("Integer", "Enumeration") else value


def start_value(variable) -> object:
    if variable.type == "Boolean":
        return variable.start in (True, "true", "1", 1)
    return float(variable.start or 0.0)


def parameters(fmu: Path) -> list:
    """Every fixed or tunable parameter in the FMU's model description."""
    md = read_model_description(str(fmu))
    return [v for v in md.modelVariables
            if v.causality == "parameter" and v.variability in ("fixed", "tunable")]


class Outcome:
    """The signals of a run, or its error."""

    def __init__(self, result):
        self.error = result.error
        self.signals = {k: np.asarray(v, dtype=float) for k, v in result.signals.items()}

    def same(self, other: "Outcome") -> bool:
        """Bitwise the same run (the same error, or no error and the same signals)."""
        if (self.error is None) != (other.error is None):
            return False
        return all(np.array_equal(self.signals[k], other.signals[k], equal_nan=True)
                   for k in self.signals)

    def distance(self, other: "Outcome") -> Tuple[float, str]:
        """Largest difference of a signal relative to its largest magnitude (>= 1)."""
        assert self.error is None and other.error is None, (self.error, other.error)
        worst, where = 0.0, ""
        for k, mine in self.signals.items():
            scale = max(1.0, float(np.max(np.abs(mine))))
            d = float(np.max(np.abs(mine - other.signals[k]))) / scale
            if not d <= worst:  # NaN counts as the worst
                worst, where = (d if d == d else math.inf), k
        return worst, where


class Loop:
    """One shipped system, the parameters of its varied components, both twins' specs."""

    def __init__(self, system: str):
        from taylor_npc.cosim.system import load_system
        from taylor_npc.fmi.description import describe_fmu

        self.system = system
        path = SYSTEMS / f"{system}.yaml"
        native = load_system(path, fmus="native")
        self.model = {name: c.fmu.stem for name, c in native.components.items()}
        self.params = {comp: parameters(native.components[comp].fmu) for comp in LOOPS[system]}
        self.booleans = [(comp, v.name) for comp, vs in self.params.items() for v in vs
                         if v.type == "Boolean"]
        self.spec = {}
        for twins in ("python", "native"):
            # validated once, with the non-default values; every run is then a copy
            spec = load_system(path, self.overrides(frozenset()), fmus=twins)
            outputs = [(name, o) for name, c in spec.components.items()
                       for o in describe_fmu(c.fmu).outputs()]
            self.spec[twins] = replace(spec, record=list(dict.fromkeys(spec.record + outputs)))
        self.runs = 0

    def label(self, key: Key) -> str:
        return f"{self.model[key[0]]}.{key[1]}"

    def configurations(self) -> List[Config]:
        """The flipped Booleans: none (C0), each one, each pair within one FMU."""
        singles = [frozenset([b]) for b in self.booleans]
        pairs = [frozenset(pair) for comp in self.params for pair in
                 itertools.combinations([b for b in self.booleans if b[0] == comp], 2)]
        return [frozenset(), *singles, *pairs]

    def overrides(self, flipped: Config, reverted: Optional[Key] = None,
                  on_start: Optional[Dict[Key, object]] = None) -> dict:
        """Booleans: flipped if in ``flipped``, else at their start. The others: at their
        non-default value, ``reverted`` at its start; with ``on_start``, every one at its
        start but those of ``on_start``, at the value given there."""
        out = {}
        for comp, variables in self.params.items():
            for v in variables:
                key = (comp, v.name)
                if v.type == "Boolean":
                    value = non_default(v) if key in flipped else start_value(v)
                elif on_start is not None:
                    value = on_start.get(key, start_value(v))
                else:
                    value = start_value(v) if key == reverted else non_default(v)
                out[f"{comp}.{v.name}"] = value
        return out

    def run(self, twins: str, overrides: dict) -> Outcome:
        from taylor_npc.cosim.master import run_system

        self.runs += 1
        return Outcome(run_system(self.spec[twins].with_parameters(overrides), stop=STOP))


@pytest.fixture(scope="module")
def loops(fmus, native_fmus):
    """Per loop: both twins' outcomes in every configuration."""
    fmu_dir = next(iter(fmus.values())).parent
    assert next(iter(native_fmus.values())).parent == fmu_dir / "native"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("TAYLOR_NPC_FMU_DIR", str(fmu_dir))
        out = {}
        for system in LOOPS:
            loop = Loop(system)
            runs = {}
            for flipped in loop.configurations():
                overrides = loop.overrides(flipped)
                runs[flipped] = {twins: loop.run(twins, overrides) for twins in ("python", "native")}
                for twins, outcome in runs[flipped].items():
                    assert outcome.error is None, (
                        f"{system} ({twins}), flipped {sorted(map(loop.label, flipped))}: "
                        f"{outcome.error}")
            out[system] = (loop, runs)
        yield out


def test_every_native_fmu_is_varied_in_exactly_one_loop(fmus, native_fmus, monkeypatch):
    from taylor_npc.cosim.system import load_system

    monkeypatch.setenv("TAYLOR_NPC_FMU_DIR", str(next(iter(fmus.values())).parent))
    varied = [load_system(SYSTEMS / f"{system}.yaml").components[comp].fmu.stem
              for system, comps in LOOPS.items() for comp in comps]
    assert sorted(varied) == sorted(NATIVE_MODELS)
    for model, name in [*NO_EFFECT, *PROBES]:
        assert name in {v.name for v in parameters(native_fmus[model])}, (model, name)


@pytest.mark.parametrize("system", list(LOOPS))
def test_twins_agree_with_every_parameter_at_a_non_default_value(system, loops):
    loop, runs = loops[system]
    failures, worst_all = [], 0.0
    for flipped, pair in runs.items():
        worst, where = pair["python"].distance(pair["native"])
        worst_all = max(worst_all, worst)
        if not worst <= LIMIT:
            failures.append(f"flipped {sorted(map(loop.label, flipped)) or 'none'}: "
                            f"{where} differs by {worst:.3g} (relative)")
    report(f"parity over the declaration, {system}, {len(runs)} configurations",
           f"worst relative difference {worst_all:.3g}")
    assert not failures, "\n".join(failures)


@pytest.mark.parametrize("system", list(LOOPS))
def test_every_parameter_changes_the_native_closed_loop(system, loops):
    loop, runs = loops[system]
    configs = list(runs)
    on_start: Dict[Tuple[Config, tuple], Dict[str, Outcome]] = {}

    def from_start(flipped: Config, values: Dict[Key, object], twins: str) -> Outcome:
        key = (flipped, tuple(sorted(values.items())))
        cached = on_start.setdefault(key, {})
        if twins not in cached:
            cached[twins] = loop.run(twins, loop.overrides(flipped, on_start=values))
        return cached[twins]

    def effect_on_start(flipped_a: Config, values_a, flipped_b: Config, values_b) -> bool:
        """The native runs differ, and the Python twin agrees in both (parity)."""
        a, b = from_start(flipped_a, values_a, "native"), from_start(flipped_b, values_b, "native")
        if a.same(b) or a.error or b.error:
            return False
        for flipped, values, native in ((flipped_a, values_a, a), (flipped_b, values_b, b)):
            worst, where = from_start(flipped, values, "python").distance(native)
            assert worst <= LIMIT, (f"{system}, from the start values {values}, flipped "
                                    f"{sorted(map(loop.label, flipped))}: {where} differs "
                                    f"by {worst:.3g}")
        return True

    missing, how = [], {}
    for comp, variables in loop.params.items():
        for v in variables:
            key, label = (comp, v.name), loop.label((comp, v.name))
            model_key = (loop.model[comp], v.name)
            found = None
            if v.type == "Boolean":  # between two configurations that differ by it
                steps = [c for c in configs if key not in c and c | {key} in runs]
                found = next((f"flipped in {sorted(map(loop.label, c))}" for c in steps
                              if not runs[c]["native"].same(runs[c | {key}]["native"])), None)
                found = found or next((f"flipped on the start values, in {sorted(map(loop.label, c))}"
                                       for c in steps if effect_on_start(c, {}, c | {key}, {})), None)
            elif model_key in PROBES:
                _, context, value = PROBES[model_key]
                base = {(comp, name): val for name, val in context.items()}
                if effect_on_start(frozenset(), base, frozenset(), {**base, key: value}):
                    found = f"probe {value:g} with {context}"
            else:  # C0 first, then each Boolean flipped alone
                for c in [c for c in configs if len(c) <= 1]:
                    if not loop.run("native", loop.overrides(c, reverted=key)).same(runs[c]["native"]):
                        found = f"reverted in {sorted(map(loop.label, c))}"
                    elif effect_on_start(c, {}, c, {key: non_default(v)}):
                        found = f"alone on the start values, in {sorted(map(loop.label, c))}"
                    if found or model_key in NO_EFFECT:  # NO_EFFECT: checked in C0 only
                        break
                if model_key in NO_EFFECT and found is None:
                    python = loop.run("python", loop.overrides(frozenset(), reverted=key))
                    assert python.same(runs[frozenset()]["python"]), \
                        f"{label} is in NO_EFFECT but changes the Python twin's loop"
            if model_key in NO_EFFECT:
                assert found is None, f"{label} is in NO_EFFECT but changes the native loop"
            elif found is None:
                missing.append(label)
            else:
                how[label] = found
    report(f"coverage of the declaration, {system}",
           f"{len(how)} parameters change the loop, {loop.runs} runs; "
           + "; ".join(f"{k}: {w}" for k, w in how.items() if not w.startswith("reverted in []")))
    assert not missing, ("declared parameters that change nothing in the native closed "
                         f"loop ({system}): {', '.join(missing)}")


# ------------------------------------------------ the observer's options, one sample
@pytest.fixture(scope="module")
def core(tmp_path_factory):
    """``npc_core.c`` as a shared library, with the native build's flags (and a stand-in
    for the glue's npc_fail)."""
    out = tmp_path_factory.mktemp("npc_core")
    stub = out / "stub.c"
    stub.write_text('#include "npc_status.h"\nint npc_fail(npc_instance *c, const char *f, '
                    '...) { (void)c; (void)f; return 1; }\n')
    lib = out / "libnpc_core.so"
    subprocess.run(["gcc", *CFLAGS, "-Werror", "-fPIC", "-shared", f"-I{NATIVE / 'src'}",
                    str(NATIVE / "src" / "npc_core.c"), str(stub), "-o", str(lib), "-lm"],
                   check=True)
    return ctypes.CDLL(str(lib))


def test_observer_options_in_c_equal_the_core_to_the_bit(core, rng):
    """One sample of the observer (33), sub-steps fixed or automatic, the line or the
    cubic, with 2 to 4 measurements: ``npc_observer_polynomial`` and
    ``npc_observer_advance`` against ``GauthierObserver.advance_history``. The gains
    L = S^-1 C^T are set to the core's (its linear solve differs from the closed form
    [2 theta, theta^2] in the last bit), so that this compares the discretisation."""
    from taylor_npc.control.arm_model import ArmParameters
    from taylor_npc.control.observer import GauthierObserver

    class Params(ctypes.Structure):
        _fields_ = [(n, ctypes.c_double) for n in ArmParameters.names()]

    class Observer(ctypes.Structure):
        _fields_ = [("L1", ctypes.c_double), ("L2", ctypes.c_double),
                    ("substeps", ctypes.c_int), ("cubic", ctypes.c_int),
                    ("model", ctypes.c_double * 8)]

    doubles = lambda v: (ctypes.c_double * len(v))(*v)  # noqa: E731
    model = ArmParameters()
    params = Params(*[getattr(model, n) for n in ArmParameters.names()])
    cases = 0
    for _ in range(60):
        theta, Ts = 10 ** rng.uniform(1, 2.7), 10 ** rng.uniform(-4, -2)
        t0 = rng.uniform(0, 3)
        hist = [[0.1 + np.sin(2 * (t0 + k * Ts)), 0.1 + np.cos(3 * (t0 + k * Ts))]
                for k in range(int(rng.integers(2, 5)))]
        x_hat = [*(np.array(hist[-2]) + rng.normal(0, 1e-3, 2)), *rng.normal(0, 2, 2)]
        tau = rng.normal(0, 300, 2).tolist()
        for substeps in (0, 1, 3, 7):
            for cubic in (False, True):
                py = GauthierObserver(model, theta, substeps=substeps,
                                      interpolation="cubic" if cubic else "linear")
                expected = py.advance_history(x_hat, hist, tau, Ts)
                o = Observer()
                assert core.npc_observer_init(None, ctypes.byref(o), ctypes.c_double(theta),
                                              ctypes.c_double(Ts), ctypes.byref(params)) == 0
                assert core.npc_observer_options(None, ctypes.byref(o),
                                                 ctypes.c_double(substeps), int(cubic)) == 0
                assert o.substeps == py.substeps(Ts) and o.cubic == int(cubic)
                o.L1, o.L2 = py.L1, py.L2
                poly, out = (ctypes.c_double * 8)(), (ctypes.c_double * 4)()
                core.npc_observer_polynomial(doubles([v for y in hist for v in y]),
                                             len(hist), int(cubic), poly)
                expected_poly = py.measurement_polynomial(hist, py.interpolation)
                assert list(poly) == [c for joint in expected_poly for c in joint]
                assert core.npc_observer_advance(None, ctypes.byref(o), doubles(x_hat), poly,
                                                 doubles(tau), ctypes.c_double(Ts), out) == 0
                assert list(out) == expected, (theta, Ts, substeps, cubic, len(hist))
                cases += 1
    report("observer samples equal to the bit (C against the core)", cases)


@pytest.mark.parametrize("twins", ["python", "native"])
@pytest.mark.parametrize("value, words", [
    (2.5, "observer_substeps must be an integer >= 0 and <= 1000, got 2.5"),
    (1e6, "observer_substeps must be an integer >= 0 and <= 1000, got 1000000")])
def test_a_bad_observer_substeps_fails_initialisation_naming_it(fmus, native_fmus, twins,
                                                                value, words):
    """Both twins refuse a fractional count and one above the declared maximum with the
    same words: the FMI glue checks the declared range (issue 24: a million sub-steps
    per sample is no longer a hang of the Python twin)."""
    from fmpy_tools import ERROR, Instance

    fmu = Instance((native_fmus if twins == "native" else fmus)["ArmController"], "substeps")
    assert fmu.initialize(observer_substeps=value) == ERROR
    assert fmu.errors()[-1] == f"fmi2ExitInitializationMode: {words}", fmu.errors()
    fmu.free()
