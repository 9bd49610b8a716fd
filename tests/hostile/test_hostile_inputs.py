"""Hostile inputs (issue 13): generated mutants of every shipped study and system file and
of every command-line argument.

Each case asserts the exit status (2), the shape of every line on stderr
(``FILE:LINE: key.path: message`` for a file, the option's name for the command line),
that no traceback is printed and that nothing is written. The cases run in-process
through :func:`taylor_npc.cli.main`; a sample also runs as a real subprocess.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any, Callable

import pytest
import yaml

from taylor_npc.cli import main

REPO = Path(__file__).resolve().parents[2]
STUDIES = sorted(p.relative_to(REPO / "studies").as_posix()
                 for p in [*(REPO / "studies").glob("*.yaml"), *(REPO / "studies" / "peers").glob("*.yaml")])
SYSTEMS = sorted(p.name for p in (REPO / "studies" / "systems").glob("*.yaml"))
FILE_LINE = re.compile(r"^\S+\.yaml:\d+: \S.*")


# --- mutations -------------------------------------------------------------------------------

def _bomb() -> str:
    lines = ['lol0: &l0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, 9):
        lines.append(f"lol{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * 9) + "]")
    return "\n".join(lines) + "\n"


# Text-level mutants: (name, function text -> bytes)
TEXT_MUTANTS: list[tuple[str, Callable[[str], bytes]]] = [
    ("invalid-utf8", lambda t: t.encode() + b"# caf\xe9 \xff\xfe\n"),
    ("unknown-tag", lambda t: (t + "extra: !foo 1\n").encode()),
    ("list-as-key", lambda t: (t + "? [a, b]\n: 1\n").encode()),
    ("merge-scalar", lambda t: (t + "extra:\n  <<: 5\n").encode()),
    ("deep-nesting", lambda t: (t + "extra: " + "[" * 10000 + "]" * 10000 + "\n").encode()),
    ("deep-block-nesting", lambda t: (t + "".join("  " * i + f"k{i}:\n" for i in range(150))
                                      + "  " * 150 + "1\n").encode()),
    ("alias-bomb", lambda t: (t + _bomb()).encode()),
    ("unclosed-flow", lambda t: (t + "extra: [1, 2\n").encode()),
    ("duplicate-key", lambda t: (t + t.splitlines()[_first_key_line(t)] + "\n").encode()),
    ("top-level-list", lambda t: b"- a\n- b\n"),
    ("empty-file", lambda t: b""),
    ("timestamp-out-of-range", lambda t: (t + "extra: 2020-13-45\n").encode()),
]


def _first_key_line(text: str) -> int:
    for i, line in enumerate(text.splitlines()):
        if line and not line.startswith(("#", " ")) and ":" in line:
            return i
    raise AssertionError("no top-level key")


def _with(data: dict, **keys: Any) -> dict:
    out = dict(data)
    out.update(keys)
    return out


def _param_of(data: dict, info: dict) -> dict:
    return dict(data.get("parameters") or {})


def _study_mutants(info: dict) -> list[tuple[str, Callable[[dict], dict]]]:
    """Data-level mutants of a study, given what the valid study is (its Real parameter P,
    a Boolean parameter B, a metric with a window, a sampled controller C with or
    without an observer)."""
    P, B, W = info["real"], info["boolean"], info["windowed"]
    C, O = info.get("sampled"), info.get("observer")
    m = [
        ("unknown-key", lambda d: _with(d, colour="blue")),
        ("runs-limit-grid", lambda d: _with(d, design={"grid": {P: {"start": 0.0, "stop": 1.0, "num": 10**7}}})),
        ("runs-limit-product", lambda d: _with(d, design={"product": [
            {"grid": {P: {"start": 0.0, "stop": 1.0, "num": 10**4}}},
            {"grid": {"seed": {"start": 0, "stop": 9999, "num": 10**4}}}]})),
        ("runs-limit-step", lambda d: _with(d, design={"grid": {P: {"start": 0.0, "stop": 1.0, "step": 1e-12}}})),
        ("runs-limit-random", lambda d: _with(d, design={"random": {"n": 10**9, "parameters": {P: {"low": 0.0, "high": 1.0}}}})),
        ("runs-limit-study-key", lambda d: _with(d, limits={"runs": 1},
                                               design={"grid": {P: [0.1, 0.2]}})),
        ("range-step-zero", lambda d: _with(d, design={"grid": {P: {"start": 0.0, "stop": 1.0, "step": 0}}})),
        ("range-empty", lambda d: _with(d, design={"grid": {P: {"start": 1.0, "stop": 0.0, "step": 0.1}}})),
        ("range-nan", lambda d: _with(d, design={"grid": {P: {"start": math.nan, "stop": 1.0, "num": 3}}})),
        ("value-inf", lambda d: _with(d, design={"grid": {P: [1.0, math.inf]}})),
        ("stop-nan", lambda d: _with(d, parameters={**_param_of(d, info), "experiment.stop": math.nan})),
        ("stop-inf", lambda d: _with(d, parameters={**_param_of(d, info), "experiment.stop": math.inf})),
        ("stop-negative", lambda d: _with(d, parameters={**_param_of(d, info), "experiment.stop": -1.0})),
        ("stop-zero", lambda d: _with(d, parameters={**_param_of(d, info), "experiment.stop": 0.0})),
        ("samples-limit", lambda d: _with(d, parameters={**_param_of(d, info), "experiment.stop": 1.0e9})),
        ("seed-negative", lambda d: _with(d, seed=-1)),
        ("seed-float", lambda d: _with(d, seed=1.5)),
        ("workers-zero", lambda d: _with(d, executor={"workers": 0})),
        ("run-timeout-negative", lambda d: _with(d, executor={"run_timeout": -5})),
        ("limits-zero", lambda d: _with(d, limits={"runs": 0})),
        ("design-empty", lambda d: _with(d, design={})),
        ("design-two-kinds", lambda d: _with(d, design={"grid": {P: [1.0]}, "list": [{}]})),
        ("study-empty-name", lambda d: _with(d, study="")),
        ("system-missing-file", lambda d: _with(d, system="no/such/system.yaml")),
        ("system-unknown-backend", lambda d: _with(d, system={"backend": "warp-drive"})),
        ("unknown-parameter", lambda d: _with(d, design={"grid": {"no_such.parameter": [1.0]}})),
        ("design-is-list", lambda d: _with(d, design=[1, 2])),
        ("metric-unknown-type", lambda d: _with(d, metrics={"m": {"type": "psychic"}})),
    ]
    if W is not None:
        m += [
            ("window-nan", lambda d: _with(d, metrics={**d["metrics"], W: {**d["metrics"][W], "window": [math.nan, 1.0]}})),
            ("window-outside-run", lambda d: _with(d, metrics={**d["metrics"], W: {**d["metrics"][W], "window": [1.0e6, 1.0e7]}})),
            ("window-reversed", lambda d: _with(d, metrics={**d["metrics"], W: {**d["metrics"][W], "window": [2.0, 1.0]}})),
        ]
    if C is not None:  # unbounded work per sample: refused before anything runs
        m += [("substeps-limit-Ts", lambda d: _with(d, parameters={**_param_of(d, info), f"{C}.Ts": 1e-12}))]
    if O is not None:
        m += [
            ("substeps-limit-theta", lambda d: _with(d, parameters={**_param_of(d, info), f"{O}.theta": 1e9})),
            ("substeps-limit-fixed", lambda d: _with(d, design={"grid": {f"{O}.observer_substeps": [0, 1e9]}})),
        ]
    if B is not None:
        m += [
            ("boolean-two", lambda d: _with(d, parameters={**_param_of(d, info), B: 2})),
            ("boolean-half", lambda d: _with(d, design={"grid": {B: [0, 0.5]}})),
        ]
    return m


def _system_mutants() -> list[tuple[str, Callable[[dict], dict]]]:
    def exp(**kw):
        return lambda d: _with(d, experiment={**d["experiment"], **kw})

    def comp_bool(d):
        comps = {k: dict(v) for k, v in d["components"].items()}
        for c in comps.values():
            for k, v in (c.get("parameters") or {}).items():
                if isinstance(v, bool):
                    c["parameters"] = {**c["parameters"], k: 2}
                    return _with(d, components=comps)
        raise LookupError("no Boolean parameter")

    def controller(**kw):
        def mutate(d):
            comps = {k: dict(v) for k, v in d["components"].items()}
            c = comps.get("controller")
            if c is None or ("theta" in kw and "Arm" not in c["fmu"]):
                raise LookupError("no arm controller with an observer")
            c["parameters"] = {**(c.get("parameters") or {}), **kw}
            return _with(d, components=comps)
        return mutate

    return [
        ("substeps-limit-theta", controller(theta=1e9)),
        ("substeps-limit-fixed", controller(theta=50.0, observer_substeps=1e9)),
        ("substeps-limit-Ts", controller(Ts=1e-12)),
        ("stop-nan", exp(stop=math.nan)),
        ("stop-inf", exp(stop=math.inf)),
        ("stop-negative", exp(stop=-1.0)),
        ("stop-equals-start", exp(stop=0.0)),
        ("start-nan", exp(start=math.nan)),
        ("step-zero", exp(step=0)),
        ("step-negative", exp(step=-0.001)),
        ("samples-limit", exp(step=1e-12)),
        ("step-string", exp(step="fast")),
        ("boolean-two", comp_bool),
        ("unknown-key", lambda d: _with(d, colour="blue")),
        ("bad-connection", lambda d: _with(d, connections=[*d["connections"], "plant.q1 ->"])),
        ("unknown-record", lambda d: _with(d, record=["nobody.x"])),
        ("missing-fmu", lambda d: _with(d, components={**d["components"], "extra": {"fmu": "Nope.fmu"}})),
        ("components-list", lambda d: _with(d, components=[1])),
        ("no-experiment", lambda d: {k: v for k, v in d.items() if k != "experiment"}),
    ]


# --- fixtures ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def tree(tmp_path_factory, fmus):
    """A copy of studies/ whose system files find the FMUs built for this session."""
    root = tmp_path_factory.mktemp("hostile")
    shutil.copytree(REPO / "studies", root / "studies")
    os.environ["TAYLOR_NPC_FMU_DIR"] = str(next(iter(fmus.values())).parent)
    yield root / "studies"
    os.environ.pop("TAYLOR_NPC_FMU_DIR", None)


_INFO: dict[str, dict] = {}


def study_info(tree: Path, rel: str) -> dict:
    """What a valid shipped study offers to mutate: a Real and a Boolean parameter, a
    metric with a window."""
    if rel not in _INFO:
        from taylor_npc.studies.schema import load_study

        st = load_study(tree / rel)
        params = st.system.parameters()
        types = getattr(st.system, "parameter_types", lambda: {})()
        real = next(k for k in sorted(params) if types.get(k, "Real") == "Real"
                    and k != "experiment.stop")
        boolean = next((k for k in sorted(params) if types.get(k) == "Boolean"), None)
        windowed = next((k for k, m in st.metrics.items() if "window" in m), None)
        sampled = next((k[:-3] for k in sorted(params) if k.endswith(".Ts")), None)
        observer = next((k[:-6] for k in sorted(params) if k.endswith(".theta")
                         and {f"{k[:-6]}.Ts", f"{k[:-6]}.observer_substeps"} <= set(params)), None)
        _INFO[rel] = {"real": real, "boolean": boolean, "windowed": windowed,
                      "sampled": sampled, "observer": observer}
    return _INFO[rel]


def check_refused(capsys, argv: list[str], out: Path, shape: Callable[[str], bool]) -> list[str]:
    rc = main(argv)
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert rc == 2, (argv, cap.err)
    assert lines, "no message"
    assert "Traceback" not in cap.err and "Exception ignored" not in cap.err, cap.err
    bad = [ln for ln in lines if not shape(ln)]
    assert not bad, f"lines not in the expected shape: {bad}"
    assert not out.exists(), f"{out} was written"
    return lines


def _dump(data: Any) -> str:
    return yaml.safe_dump(data, sort_keys=False, width=200)


# --- the cases ---------------------------------------------------------------------------------

STUDY_CASES = [(s, n) for s in STUDIES for n, _ in TEXT_MUTANTS]


@pytest.mark.parametrize("study,mutant", STUDY_CASES)
def test_study_file_text_mutant(tree, tmp_path, capsys, study, mutant):
    src = tree / study
    fn = dict(TEXT_MUTANTS)[mutant]
    bad = src.with_name(f"hostile-{mutant}.yaml")
    bad.write_bytes(fn(src.read_text()))
    out = tmp_path / "out"
    lines = check_refused(capsys, ["run", str(bad), "--out", str(out)], out,
                          lambda ln: FILE_LINE.match(ln) is not None)
    assert lines[0].startswith(f"{bad}:")


# Every data mutant on the co-simulated arm and unicycle and on a python-backend study, a third
# of them on each other study (a different third per file): every file and every
# mutant are covered, in a third of the time of the full cross product.
_ALL_ON = {"arm-sweep-h.yaml", "unicycle.yaml", "peers/arm.yaml"}
_NAMES = [n for n, _ in _study_mutants({"real": "P", "boolean": "B", "windowed": "W",
                                          "sampled": "C", "observer": "O"})]
STUDY_DATA_CASES = [(s, n) for j, s in enumerate(STUDIES) for i, n in enumerate(_NAMES)
                    if s in _ALL_ON or (i + j) % 3 == 0]


@pytest.mark.parametrize("study,mutant", STUDY_DATA_CASES)
def test_study_file_data_mutant(tree, tmp_path, capsys, study, mutant):
    src = tree / study
    info = study_info(tree, study)
    mutants = dict(_study_mutants(info))
    if mutant not in mutants:
        pytest.skip(f"{study} has no {'Boolean parameter' if 'boolean' in mutant else 'sampled controller' if 'substeps' in mutant else 'windowed metric'}")
    data = yaml.safe_load(src.read_text())
    bad = src.with_name(f"hostile-{mutant}.yaml")
    bad.write_text(_dump(mutants[mutant](data)))
    out = tmp_path / "out"
    lines = check_refused(capsys, ["run", str(bad), "--out", str(out)], out,
                          lambda ln: FILE_LINE.match(ln) is not None)
    assert lines[0].startswith(f"{bad}:")
    if mutant.startswith(("runs-limit", "samples-limit", "substeps-limit")):
        assert re.search(r"the limit is \d+", lines[0]), lines
    if mutant == "substeps-limit-Ts" and "samples per run" in lines[0]:
        pass  # the core's Ts is its integration step too: the samples limit refuses it first
    elif mutant.startswith("substeps-limit"):
        key = {"Ts": ".Ts", "theta": ".theta", "fixed": ".observer_substeps"}[mutant.split("-")[-1]]
        assert key in lines[0] and "raise it with limits.substeps or --max-substeps" in lines[0]


SYSTEM_CASES = ([(s, "text:" + n) for s in SYSTEMS for n, _ in TEXT_MUTANTS]
                + [(s, n) for s in SYSTEMS for n, _ in _system_mutants()])


@pytest.mark.parametrize("system,mutant", SYSTEM_CASES)
def test_system_file_mutant(tree, tmp_path, capsys, system, mutant):
    src = tree / "systems" / system
    bad = src.with_name(f"hostile-{mutant.replace(':', '-')}.yaml")
    if mutant.startswith("text:"):
        bad.write_bytes(dict(TEXT_MUTANTS)[mutant[5:]](src.read_text()))
    else:
        try:
            data = dict(_system_mutants())[mutant](yaml.safe_load(src.read_text()))
        except LookupError as exc:
            pytest.skip(f"{system}: {exc}")
        bad.write_text(_dump(data))
    out = tmp_path / "run.mcap"
    lines = check_refused(capsys, ["simulate", str(bad), "--out", str(out)], out,
                          lambda ln: FILE_LINE.match(ln) is not None)
    assert lines[0].startswith(f"{bad}:")
    if mutant.startswith("substeps-limit"):
        assert re.search(r"the limit is \d+ sub-steps", lines[0]), lines


def _option_shape(option: str) -> Callable[[str], bool]:
    def ok(line: str) -> bool:
        return option in line and "Traceback" not in line
    return ok


CLI_CASES: list[tuple[str, list[str], str]] = [
    # (name, argv with {study} {system} {out} {file} placeholders, the option named)
    ("run-workers-zero", ["run", "{study}", "--out", "{out}", "--workers", "0"], "--workers"),
    ("run-workers-text", ["run", "{study}", "--out", "{out}", "--workers", "two"], "--workers"),
    ("run-timeout-negative", ["run", "{study}", "--out", "{out}", "--run-timeout", "-1"], "--run-timeout"),
    ("run-timeout-nan", ["run", "{study}", "--out", "{out}", "--run-timeout", "nan"], "--run-timeout"),
    ("run-timeout-inf", ["run", "{study}", "--out", "{out}", "--run-timeout", "inf"], "--run-timeout"),
    ("run-max-runs-zero", ["run", "{study}", "--out", "{out}", "--max-runs", "0"], "--max-runs"),
    ("run-max-runs-one", ["run", "{study}", "--out", "{out}", "--max-runs", "1"], "the limit is 1"),
    ("run-max-samples-ten", ["run", "{study}", "--out", "{out}", "--max-samples", "10"], "the limit is 10"),
    ("run-out-missing", ["run", "{study}"], "--out"),
    ("run-out-under-a-file", ["run", "{study}", "--out", "{file}/sub"], "not a folder"),
    ("run-out-is-a-file", ["run", "{study}", "--out", "{file}"], "not a folder"),
    ("run-study-missing", ["run", "{out}.yaml", "--out", "{out}"], "cannot read"),
    ("run-unknown-option", ["run", "{study}", "--out", "{out}", "--frobnicate"], "--frobnicate"),
    ("simulate-stop-negative", ["simulate", "{system}", "--out", "{out}", "--stop", "-1"], "--stop"),
    ("simulate-stop-zero", ["simulate", "{system}", "--out", "{out}", "--stop", "0"], "--stop"),
    ("simulate-stop-inf", ["simulate", "{system}", "--out", "{out}", "--stop", "inf"], "--stop"),
    ("simulate-stop-nan", ["simulate", "{system}", "--out", "{out}", "--stop", "nan"], "--stop"),
    ("simulate-stop-huge", ["simulate", "{system}", "--out", "{out}", "--stop", "1e12"], "--stop"),
    ("simulate-stop-text", ["simulate", "{system}", "--out", "{out}", "--stop", "soon"], "--stop"),
    ("simulate-set-bad-yaml", ["simulate", "{system}", "--out", "{out}", "--set", "controller.h={"], "--set"),
    ("simulate-set-no-equals", ["simulate", "{system}", "--out", "{out}", "--set", "controller.h"], "--set"),
    ("simulate-set-unknown-variable", ["simulate", "{system}", "--out", "{out}", "--set", "plant.nope=3"], "--set plant.nope"),
    ("simulate-set-unknown-component", ["simulate", "{system}", "--out", "{out}", "--set", "nobody.h=3"], "--set nobody.h"),
    ("simulate-set-nan", ["simulate", "{system}", "--out", "{out}", "--set", "controller.h=.nan"], "--set"),
    ("simulate-set-list", ["simulate", "{system}", "--out", "{out}", "--set", "controller.h=[1, 2]"], "--set"),
    ("simulate-set-wrong-type", ["simulate", "{system}", "--out", "{out}", "--set", "controller.observer=2"], "--set controller.observer"),
    ("simulate-out-is-a-folder", ["simulate", "{system}", "--out", "{dir}"], "--out"),
    ("simulate-out-under-a-file", ["simulate", "{system}", "--out", "{file}/run.mcap"], "--out"),
    ("export-ssp-out-is-a-folder", ["export-ssp", "{system}", "--out", "{dir}"], "--out"),
    ("export-ssp-set-bad-yaml", ["export-ssp", "{system}", "--out", "{out}", "--set", "controller.h=]"], "--set"),
    ("unknown-subcommand", ["frobnicate"], "frobnicate"),
    # unbounded work per sample, through the command line (issue 24, point 3)
    ("simulate-theta-huge", ["simulate", "{system}", "--out", "{out}", "--set", "controller.theta=1.0e+9"],
     "--set controller.theta: controller.theta = 1e+09 1/s"),
    ("simulate-substeps-huge", ["simulate", "{system}", "--out", "{out}", "--set",
                                "controller.observer_substeps=1.0e+9"], "limits.substeps or --max-substeps"),
    ("simulate-stop-with-costly-theta", ["simulate", "{system}", "--out", "{out}", "--stop", "2000",
                                         "--set", "controller.theta=30000.0"], "--stop 2000: controller.theta"),
    ("simulate-max-substeps-ten", ["simulate", "{system}", "--out", "{out}", "--max-substeps", "10"],
     "the limit is 10 sub-steps"),
    ("simulate-max-samples-ten", ["simulate", "{system}", "--out", "{out}", "--max-samples", "10"],
     "the limit is 10"),
    ("run-max-substeps-ten", ["run", "{study}", "--out", "{out}", "--max-substeps", "10"],
     "the limit is 10 sub-steps"),
    # cross-check's values checked before any allocation or build (issue 24, point 5)
    ("cross-check-stop-nan", ["cross-check", "--out", "{out}", "--stop", "nan"], "--stop"),
    ("cross-check-stop-negative", ["cross-check", "--out", "{out}", "--stop", "-1"], "--stop -1"),
    ("cross-check-stop-zero", ["cross-check", "--out", "{out}", "--stop", "0"], "--stop 0"),
    ("cross-check-stop-huge", ["cross-check", "--out", "{out}", "--stop", "1e9"], "the limit is"),
    ("cross-check-stop-time-huge", ["cross-check", "--out", "{out}", "--stop-time", "1e9"], "the limit is"),
    # --scheduler checked at once, without contacting anything (issue 24, point 5)
    ("run-scheduler-nonsense", ["run", "{study}", "--out", "{out}", "--scheduler", "nonsense"],
     "argument --scheduler: 'nonsense' is not HOST:PORT"),
    ("run-scheduler-ucx", ["run", "{study}", "--out", "{out}", "--scheduler", "ucx://h:8786"],
     "argument --scheduler: unsupported scheme 'ucx'"),
    ("run-scheduler-inproc", ["run", "{study}", "--out", "{out}", "--scheduler", "inproc://x/1/2"],
     "argument --scheduler: unsupported scheme 'inproc'"),
    ("run-scheduler-port", ["run", "{study}", "--out", "{out}", "--scheduler", "tcp://h:99999"],
     "argument --scheduler: port 99999"),
    # paths the OS cannot hold (issue 25): exit 2 before anything is written
    ("run-out-long-name", ["run", "{study}", "--out", "{out}/" + "a" * 300], "(NAME_MAX)"),
    ("run-out-past-path-max", ["run", "{study}", "--out", "{out}/" + ("a" * 200 + "/") * 21], "(PATH_MAX)"),
    ("simulate-out-long-name", ["simulate", "{system}", "--out", "{out}/" + "a" * 300 + ".mcap"], "(NAME_MAX)"),
    ("report-out-past-path-max", ["report", "{dir}", "--out", "{out}/" + ("a" * 200 + "/") * 21], "(PATH_MAX)"),
    ("cross-check-out-long-name", ["cross-check", "--out", "{out}/" + "b" * 256], "(NAME_MAX)"),
]


@pytest.mark.parametrize("name,argv,named", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_command_line_argument(tree, tmp_path, capsys, name, argv, named):
    a_file = tmp_path / "a-file"
    a_file.write_text("not a folder")
    a_dir = tmp_path / "a-dir"
    a_dir.mkdir()
    out = tmp_path / "out"
    subst = {"{study}": str(tree / "arm-sweep-h.yaml"), "{system}": str(tree / "systems" / "arm.yaml"),
             "{out}": str(out), "{file}": str(a_file), "{dir}": str(a_dir)}
    args = []
    for a in argv:
        for k, v in subst.items():
            a = a.replace(k, v)
        args.append(a)
    rc = main(args)
    cap = capsys.readouterr()
    assert rc == 2, cap.err
    assert named in cap.err, cap.err
    assert "Traceback" not in cap.err
    assert not out.exists() and a_file.read_text() == "not a folder"
    assert list(a_dir.iterdir()) == []


@pytest.mark.parametrize("mutant", ["deep-nesting", "alias-bomb", "invalid-utf8"])
def test_a_sample_in_a_real_subprocess(tree, tmp_path, mutant):
    """The same refusals from the installed command: exit 2, one line, nothing else."""
    src = tree / "arm-sweep-h.yaml"
    bad = tmp_path / f"{mutant}.yaml"
    shutil.copytree(tree / "systems", tmp_path / "systems", dirs_exist_ok=True)
    bad.write_bytes(dict(TEXT_MUTANTS)[mutant](src.read_text()))
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "taylor_npc.cli", "run", str(bad), "--out", str(out)],
                          capture_output=True, text=True, timeout=900, env=dict(os.environ))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and FILE_LINE.match(lines[0]) and lines[0].startswith(f"{bad}:"), proc.stderr
    assert not out.exists()


def test_limits_answer_fast_and_allocate_nothing(tree, tmp_path):
    """A 10^9-run design and a billion-laughs file are refused in a subprocess whose
    address space is capped at 2 GiB: the refusal allocates nothing of that size."""
    src = tree / "arm-sweep-h.yaml"
    data = yaml.safe_load(src.read_text())
    data["design"] = {"random": {"n": 10**9, "parameters": {"controller.h": {"low": 0.01, "high": 0.02}}}}
    bad = src.with_name("hostile-huge.yaml")
    bad.write_text(_dump(data))
    code = ("import resource, sys; resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30));"
            "from taylor_npc.cli import main; sys.exit(main(sys.argv[1:]))")
    proc = subprocess.run([sys.executable, "-c", code, "run", str(bad), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=900, env=dict(os.environ))
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f"{bad}:{_line_of(bad, 'design')}: design: 1e+09 runs, the limit is 100000 "
        "(raise it with limits.runs or --max-runs)"]


def _line_of(path: Path, key: str) -> int:
    for i, line in enumerate(path.read_text().splitlines(), 1):
        if line.startswith(key + ":"):
            return i
    raise AssertionError(key)


# --- issue 25: the C and the pure-Python parser agree on every mutant ---------------------------

def _both_outcomes(text: str) -> tuple[Any, Any]:
    from taylor_npc.common import yaml_marks as ym

    def outcome(use_c: bool) -> Any:
        try:
            data, marks, errors = ym._load(text, "f.yaml", use_c)
        except ym.YamlFileError as exc:
            return ("refused", exc.errors)
        return (repr(data), marks.table(), marks.first_nonfinite, errors)

    return outcome(True), outcome(False)


@pytest.mark.parametrize("rel", [f"studies/{s}" for s in STUDIES]
                         + [f"studies/systems/{s}" for s in SYSTEMS])
def test_both_parsers_agree_on_every_mutant(rel):
    """libyaml's events and the pure-Python parser's give the same data, marks and
    messages on every text and data mutant of every shipped file (the parameter names
    of the data mutants are stand-ins: the loader does not know them)."""
    from taylor_npc.common.yaml_marks import HAVE_LIBYAML

    if not HAVE_LIBYAML:
        pytest.skip("PyYAML was built without libyaml here")
    text = (REPO / rel).read_text()
    data = yaml.safe_load(text)
    # deep-nesting (10,000 levels) is the same on every file and takes PyYAML's scanner
    # most of a second: tests/common/test_yaml_marks.py has it once on both parsers
    texts = {name: fn(text).decode("utf-8", "replace") for name, fn in TEXT_MUTANTS
             if name != "deep-nesting"}
    if "systems/" in rel:
        mutants = _system_mutants()
    else:
        windowed = next((k for k, m in (data.get("metrics") or {}).items() if "window" in m), None)
        mutants = _study_mutants({"real": "controller.h", "boolean": "controller.integral",
                                  "windowed": windowed})
    for name, fn in mutants:
        try:
            texts["data:" + name] = _dump(fn(data))
        except LookupError:
            continue
    refused = set()
    for name, t in texts.items():
        c, py = _both_outcomes(t)
        assert c == py, name
        if c[0] == "refused":
            refused.add(name)
    assert refused >= {"unknown-tag", "list-as-key", "merge-scalar", "deep-block-nesting",
                       "alias-bomb", "unclosed-flow"}, refused


def test_set_reads_a_number_without_a_dot_as_a_float(tree, tmp_path, capsys):
    """``--set controller.R_22=1e-12`` as users type it (YAML 1.1 reads 1e-12 as a
    string, which an FMU's Real refuses): the run takes it as the number."""
    from taylor_npc.archive.runs import read_run_metadata

    out = tmp_path / "run.mcap"
    rc = main(["simulate", str(tree / "systems" / "arm.yaml"), "--out", str(out), "--stop",
               "0.01", "--quiet", "--set", "controller.R_22=1e-12", "--set",
               "controller.R_11=1E-12"])
    assert rc == 0, capsys.readouterr().err
    import json
    assert json.loads(read_run_metadata(out)["run"]["parameters"]) == {
        "controller.R_11": 1e-12, "controller.R_22": 1e-12}
