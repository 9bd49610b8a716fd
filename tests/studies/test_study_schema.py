"""Study file validation: one line per problem, with file, line and key path."""

from __future__ import annotations

import subprocess

import pytest

from study_helpers import cli, cli_env, write_study
from taylor_npc.studies.schema import StudyError, load_study


def errors_of(path) -> list[str]:
    with pytest.raises(StudyError) as exc:
        load_study(path)
    return exc.value.errors


def test_valid_study_loads(tmp_path):
    p = write_study(tmp_path, """\
        seed: 3
        parameters: {r: 2, noise: 0.0}
        design:
          product:
            - grid: {k: [1, 2]}
            - grid: {gains: [low, high]}
        metrics:
          e: {type: rms_error, signals: [plant.x], references: [reference.r]}
        """)
    s = load_study(p)
    assert s.name == "toy" and s.seed == 3
    assert s.parameters == {"r": 2.0, "noise": 0.0}
    assert "gains" in s.groups and s.metrics["e"]["type"] == "rms_error"


def test_float_without_dot_is_a_number(tmp_path):
    # Plain PyYAML reads 1e-8 as a string; a study file means a number.
    p = write_study(tmp_path, "parameters: {k: 1e-8}\ndesign: {grid: {r: [1e3]}}\n")
    s = load_study(p)
    assert s.parameters["k"] == 1e-8 and s.design["grid"]["r"] == [1000.0]


def test_unknown_key_wrong_type_empty_range_unknown_parameter(tmp_path):
    p = write_study(tmp_path, """\
        colour: blue
        seed: three
        design:
          product:
            - grid: {k: []}
            - grid: {not_a_parameter: [1, 2]}
        metrics:
          e: {type: rms_error, signals: [plant.x], references: [reference.r], windw: [0, 1]}
        """)
    errs = errors_of(p)
    f = str(p)
    assert errs == [
        f"{f}:3: colour: unknown key 'colour' (expected one of: description, design, "
        "executor, groups, limits, metrics, parameters, seed, study, system)",
        f"{f}:4: seed: expected an integer, got string 'three'",
        f"{f}:7: design.product[0].grid.k: empty list: at least one value is needed",
        f"{f}:8: design.product[1].grid.not_a_parameter: unknown parameter 'not_a_parameter'",
        f"{f}:10: metrics.e.windw: unknown key 'windw' (expected one of: description, "
        "references, signals, type, window)",
    ]


def test_each_unknown_key_gets_its_own_line(tmp_path):
    p = write_study(tmp_path, "design: {grid: {k: [1]}}\nfoo: 1\nbar: 2\n")
    errs = errors_of(p)
    assert [e.split(": ", 1)[0].rsplit(":", 1)[1] for e in errs] == ["4", "5"]
    assert "foo" in errs[0] and "bar" in errs[1]


@pytest.mark.parametrize("body, line, path, text", [
    ("design: {grid: {k: {start: 2, stop: 1, step: 0.5}}}\n", 3, "design.grid.k",
     "empty range: stop 1 < start 2"),
    ("design: {grid: {k: {start: 1, stop: 2, num: 0}}}\n", 3, "design.grid.k.num", "must be >= 1"),
    ("design: {grid: {k: {start: 1, stop: 2}}}\n", 3, "design.grid.k",
     "give exactly one of 'num' or 'step'"),
    ("design: {lhs: {n: 4, parameters: {k: {low: 3, high: 3}}}}\n", 3,
     "design.lhs.parameters.k", "empty range: high 3 <= low 3"),
    ("design: {zip: {k: [1, 2], r: [1, 2, 3]}}\n", 3, "design.zip",
     "zip needs lists of equal length"),
    ("design: {grid: {gains: [medium]}}\n", 3, "design.grid.gains[0]", "has no level 'medium'"),
    ("design: {grid: {gains: [[1, 2, 3]]}}\n", 3, "design.grid.gains[0]",
     "sets 2 parameters (gain_a, gain_b), got 3 values"),
    ("design: {grid: {k: [1]}, zip: {r: [1]}}\n", 3, "design", "exactly one of"),
    ("design: {product: [{grid: {k: [1]}}, {grid: {k: [2]}}]}\n", 3,
     "design.product[1].grid.k", "'k' is already set by design.product[0].grid.k"),
    ("design: {grid: {k: [1]}}\nmetrics: {e: {type: rms_error, signals: [plant.y], "
     "references: [reference.r]}}\n", 4, "metrics.e.signals[0]",
     "the system records no signal 'plant.y'"),
    ("design: {grid: {k: [1]}}\nmetrics: {e: {type: wobble}}\n", 4, "metrics.e.type",
     "expected one of: rms_error"),
    ("design: {grid: {k: [1]}}\nmetrics: {ok: {type: met_limits, limits: {nothing: {max: 1}}}}\n",
     4, "metrics.ok.limits.nothing", "no metric named 'nothing'"),
    ("design: {grid: {k: [1]}}\nparameters: {k: 1}\nparameters: {r: 1}\n", 5, "parameters",
     "duplicate key (first given on line 4)"),
    ("design: {grid: {k: [1]}}\nexecutor: {workers: 0}\n", 4, "executor.workers", "must be >= 1"),
])
def test_single_problem_messages(tmp_path, body, line, path, text):
    p = write_study(tmp_path, body)
    errs = errors_of(p)
    assert len(errs) == 1, errs
    prefix = f"{p}:{line}: {path}: "
    assert errs[0].startswith(prefix), errs[0]
    assert text in errs[0]


def test_system_errors_name_the_system_key(tmp_path):
    header = "study: s\nsystem:\n  backend: core\n  preset: no-such-preset\n"
    p = write_study(tmp_path, "design: {grid: {controller.h: [0.01]}}\n", header=header)
    errs = errors_of(p)
    assert errs[0].startswith(f"{p}:4: system.preset: expected one of: arm-integral-printed")
    header = "study: s\nsystem: {backend: nope}\n"
    p = write_study(tmp_path, "design: {grid: {h: [0.01]}}\n", header=header)
    errs = errors_of(p)
    assert len(errs) == 1 and errs[0].startswith(f"{p}:2: system.backend: expected one of:")


def test_core_system_knows_its_parameters(tmp_path):
    header = "study: s\nsystem: {backend: core, preset: arm-nominal-tight}\n"
    p = write_study(tmp_path, "design: {grid: {controller.h: [0.01], payload: [paper], "
                    "controller.hh: [1]}}\n", header=header)
    errs = errors_of(p)
    assert errs == [f"{p}:3: design.grid.controller.hh: unknown parameter 'controller.hh'"]


def test_not_yaml(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("study: [unclosed\n")
    errs = errors_of(p)
    assert len(errs) == 1 and errs[0].startswith(f"{p}:2: not valid YAML")


def test_cli_invalid_study_exit_2_and_nothing_written(tmp_path):
    p = write_study(tmp_path, "design: {grid: {k: []}}\n")
    out = tmp_path / "out"
    proc = subprocess.run(cli("run", str(p), "--out", str(out)), env=cli_env(),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip() == (f"{p}:3: design.grid.k: empty list: at least one value "
                                   "is needed")
    assert not out.exists()


def test_cli_invalid_study_leaves_existing_results_alone(tmp_path):
    ok = write_study(tmp_path, "design: {grid: {k: [1, 2]}}\n", name="ok.yaml")
    out = tmp_path / "out"
    proc = subprocess.run(cli("run", str(ok), "--out", str(out), "--workers", "1", "--quiet"),
                          env=cli_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    before = {p.name: p.stat().st_mtime_ns for p in out.rglob("*")}
    bad = write_study(tmp_path, "design: {grid: {k: [1, 2]}}\nmetrics: 3\n", name="bad.yaml")
    proc = subprocess.run(cli("run", str(bad), "--out", str(out)), env=cli_env(),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "metrics: expected a mapping, got number 3" in proc.stderr
    assert {p.name: p.stat().st_mtime_ns for p in out.rglob("*")} == before


def test_missing_system_file_is_one_clear_line(tmp_path):
    header = "study: s\nsystem: systems/arm.yaml\n"
    p = write_study(tmp_path, "design: {grid: {h: [0.01]}}\n", header=header)
    assert errors_of(p) == [
        f"{p}:2: system: cannot load the system: {tmp_path}/systems/arm.yaml: "
        "system file not found"]


def test_fixed_parameters_may_name_a_group(tmp_path):
    p = write_study(tmp_path, "parameters: {gains: high, r: 3}\ndesign: {grid: {k: [1]}}\n")
    assert load_study(p).parameters == {"gain_a": 2.0, "gain_b": 4.0, "r": 3.0}
    p = write_study(tmp_path, "parameters: {gains: loud, r: x}\ndesign: {grid: {k: [1]}}\n")
    errs = errors_of(p)
    assert errs == [f"{p}:3: parameters.gains: group 'gains' has no level 'loud' (levels: high, low)",
                    f"{p}:3: parameters.r: parameter 'r' takes a number, got string 'x'"]


@pytest.mark.parametrize("n, warned", [(3, "n a power of 2"), (2, "corners"), (8, None)])
def test_doubtful_sobol_design_is_run_with_a_warning(tmp_path, n, warned):
    """A Sobol design of n = 3 is valid, but not silently: the study says what it loses."""
    path = write_study(tmp_path, f"""\
        design:
          sobol: {{n: {n}, seed: 1, parameters: {{k: {{low: 1, high: 3}},
                                               noise: {{low: 0, high: 0.1}},
                                               r: {{low: 0.5, high: 1.5}}}}}}
        """)
    study = load_study(path)
    if warned is None:
        assert study.warnings == []
    else:
        (line,) = study.warnings
        assert line.startswith(f"{path}:4: design.sobol.n: warning:") and warned in line
