"""Studies written by scripts (issue 25): a list design of 10^5 cases validates, and a
bad case deep in a long list is reported at its own index and line."""

from __future__ import annotations

from pathlib import Path

import pytest

from taylor_npc.studies.schema import StudyError, load_study

HEADER = """\
study: generated
system: {backend: core, preset: arm-nominal-tight}
parameters: {experiment.stop: 0.5}
design:
  list:
"""
FIRST_CASE_LINE = HEADER.count("\n") + 1


def case(i: int) -> str:
    return f"    - {{controller.h: {0.005 + 1e-9 * i!r}, controller.theta: {25 + i % 50}}}\n"


def test_a_list_design_of_100000_cases_validates(tmp_path: Path):
    p = tmp_path / "big.yaml"
    p.write_text(HEADER + "".join(case(i) for i in range(100_000)))
    study = load_study(p)
    cases = study.design["list"]
    assert len(cases) == 100_000
    assert cases[99_999] == {"controller.h": 0.005 + 1e-9 * 99_999, "controller.theta": 74}
    assert study.marks.line(("design", "list", 99_999)) == FIRST_CASE_LINE + 99_999


def test_bad_cases_deep_in_a_long_list_are_reported_where_they_are(tmp_path: Path):
    rows = [case(i) for i in range(2000)]
    rows[7] = "    - {controller.h: fast}\n"
    rows[1500] = "    - {controller.nope: 1.0}\n"
    rows[1999] = "    - {controller.theta: [1, x]}\n"
    p = tmp_path / "bad.yaml"
    p.write_text(HEADER + "".join(rows))
    with pytest.raises(StudyError) as exc:
        load_study(p)
    f = str(p)
    assert exc.value.errors == [
        f"{f}:{FIRST_CASE_LINE + 7}: design.list[7].controller.h: parameter 'controller.h' "
        "takes a number, got string 'fast'",
        f"{f}:{FIRST_CASE_LINE + 1500}: design.list[1500].controller.nope: unknown "
        "parameter 'controller.nope'",
        f"{f}:{FIRST_CASE_LINE + 1999}: design.list[1999].controller.theta: parameter "
        "'controller.theta' takes a number, got a list",
        f"{f}:{FIRST_CASE_LINE + 1999}: design.list[1999].controller.theta[1]: expected a "
        "number, got string 'x'",
    ]
