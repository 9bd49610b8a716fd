"""`make demo` twice in a row: the second builds nothing and runs nothing (issue 23,
point 4), asserted from what it prints.

The real Makefile target runs twice, as a user types it, on a studies folder of one small
study (``DEMO_STUDIES``, ``DEMO_OUT``: the shipped studies take minutes; what is tested
is the target's two steps, not the studies). Its FMU step is the real one: all nine into
the checkout's ``build/fmus``, copied from the FMU cache the session filled or up to
date, so the first run costs seconds too. ``-o .venv/.installed`` keeps make from
reinstalling the environment the suite runs in when pyproject.toml is newer than it (a
developer's checkout after a pull); CI's ``make test`` has just made it.
"""
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
NAMES = ["ArmController", "UnicycleController", "ArmReference", "UnicycleReference",
         "TwoLinkArm", "Unicycle", "ComputedTorqueController", "KanayamaController",
         "NmpcController"]


def make_demo(studies: Path, out: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items()
           if k not in ("TAYLOR_NPC_FMU_DIR", "TAYLOR_NPC_FMU_CACHE", "MAKEFLAGS", "MFLAGS")}
    env["MPLBACKEND"] = "Agg"
    return subprocess.run(["make", "--no-print-directory", "-C", str(ROOT), "-o", ".venv/.installed",
                           "demo", f"DEMO_STUDIES={studies}", f"DEMO_OUT={out}"],
                          capture_output=True, text=True, env=env, timeout=900)


@pytest.mark.slow  # two `make demo`s: 50 s under a load average of 10
def test_make_demo_twice_the_second_builds_nothing_and_runs_nothing(fmus, tmp_path):
    if shutil.which("make") is None or not (ROOT / ".venv" / "bin" / "taylor-npc").is_file():
        pytest.skip("needs make and the project's .venv (make venv)")
    studies = tmp_path / "studies"
    studies.mkdir()
    (studies / "tiny.yaml").write_text(yaml.safe_dump({
        "study": "tiny", "system": str(ROOT / "studies" / "systems" / "arm.yaml"),
        "parameters": {"experiment.stop": 0.02},
        "design": {"grid": {"controller.theta": [40, 60]}},
        "metrics": {"e": {"type": "max_error", "signals": ["plant.q2"],
                          "references": ["reference.q_ref2"]}}}, sort_keys=False))
    out = tmp_path / "results"

    first = make_demo(studies, out)
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]
    assert "tiny" in first.stdout and "2 runs executed, 0 found archived" in first.stdout

    second = make_demo(studies, out)
    assert second.returncode == 0, second.stdout[-3000:] + second.stderr[-3000:]
    printed = second.stdout + second.stderr
    # builds nothing: every FMU up to date, no build line, no copy from the cache
    assert [line for line in second.stderr.splitlines() if ".fmu" in line] == \
        [f"{n}.fmu: up to date" for n in NAMES]
    assert not re.search(r"\bbuilt\b|from the cache|building", printed)
    # runs nothing: every run of the study found in the archive
    assert re.search(r"tiny\s+2 runs, 2 ok, 0 failed; 0 executed, 2 archived before", second.stdout)
    assert "1 study: 0 runs executed, 2 found archived" in second.stdout
    assert f"report written to {(out / 'report.md').resolve()}" in second.stdout
