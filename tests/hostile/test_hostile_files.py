"""Hostile files (issue 24 and issue 25): input files that are FIFOs or devices, a run
file that is a FIFO when a study resumes, and a generated one-line design of 11 MB over
the value limit. Each is refused or skipped in one line, never waited on; the FIFOs are
real (``os.mkfifo``), with no writer, so a read that waited on one would never end (the
``no_hang`` fixture turns that into a failure)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from study_helpers import cli_env, write_study
from taylor_npc.cli import main
from taylor_npc.common.yaml_marks import MAX_NODES

FIFO_IS = "cannot read: it is a FIFO (named pipe), not a regular file"


def refused(capsys, argv: list[str]) -> list[str]:
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err
    return err.strip().splitlines()


@pytest.mark.parametrize("command,name,out", [("run", "study.yaml", "out"),
                                              ("simulate", "system.yaml", "run.mcap")])
def test_a_study_or_system_file_that_is_a_fifo(tmp_path, capsys, no_hang, command, name, out):
    fifo = tmp_path / name
    os.mkfifo(fifo)
    assert refused(capsys, [command, str(fifo), "--out", str(tmp_path / out)]) == [
        f"{fifo}:1: (top level): {FIFO_IS}"]
    assert not (tmp_path / out).exists()


def test_a_study_file_that_is_a_device(tmp_path, capsys, no_hang):
    out = tmp_path / "out"
    assert refused(capsys, ["run", "/dev/zero", "--out", str(out)]) == [
        "/dev/zero:1: (top level): cannot read: it is a character device, not a regular file"]
    assert not out.exists()


def test_a_study_naming_a_system_file_that_is_a_fifo(tmp_path, capsys, no_hang):
    os.mkfifo(tmp_path / "system.yaml")
    study = tmp_path / "study.yaml"
    study.write_text("study: s\nsystem: system.yaml\ndesign: {list: [{}]}\n")
    (line,) = refused(capsys, ["run", str(study), "--out", str(tmp_path / "out")])
    assert line.startswith(f"{study}:2: system: cannot load the system: ")
    assert line.endswith(f"system.yaml:1: (top level): {FIFO_IS}"), line


def test_a_one_line_design_over_the_value_limit_is_refused_before_it_is_parsed_whole(
        tmp_path, capsys):
    """11 MB on one line, under the 16 MiB size limit: 500,000 cases of three values
    each. It ends with a syntax error that a parser reading the whole file would report;
    the refusal names the value limit instead, so the parser stopped where the limit was
    crossed."""
    study = tmp_path / "generated.yaml"
    cases = ", ".join(["{controller.h: 0.01}"] * 500_000)
    study.write_text("study: generated\nsystem: {backend: core, preset: arm-nominal-tight}\n"
                     f"design: {{list: [{cases}]]]]}}\n")
    assert 10e6 < study.stat().st_size < 16 * 2**20
    assert refused(capsys, ["run", str(study), "--out", str(tmp_path / "out")]) == [
        f"{study}:3: (top level): more than {MAX_NODES} values, counting every use of an "
        "alias (the limit)"]
    assert not (tmp_path / "out").exists()


BODY = """\
design: {grid: {k: [1, 2]}}
metrics:
  e_rms: {type: rms_error, signals: [plant.x], references: [reference.r]}
"""


def test_a_run_file_that_is_a_fifo_is_set_aside_and_run_again(tmp_path, no_hang):
    """On resume the runner reads every run file's record: a FIFO in their place is not
    a finished run. It is renamed ``*.unreadable`` (as a damaged file is) and the run
    is done again; a FIFO in place of the folder's copy of the study is replaced. Nothing
    waits on either."""
    study = write_study(tmp_path, BODY)
    out = tmp_path / "out"
    run = [sys.executable, "-m", "taylor_npc.cli", "run", str(study), "--out", str(out),
           "--quiet", "--workers", "1"]
    first = subprocess.run(run, capture_output=True, text=True, env=cli_env(), timeout=900)
    assert first.returncode == 0, first.stderr
    runs = sorted((out / "runs").glob("*.mcap"))
    assert len(runs) == 2
    runs[0].unlink()
    os.mkfifo(runs[0])
    (out / "study.yaml").unlink()  # the copy of the study the runner compares with
    os.mkfifo(out / "study.yaml")
    again = subprocess.run(run, capture_output=True, text=True, env=cli_env(), timeout=900)
    assert again.returncode == 0, again.stderr
    assert (out / "study.yaml").read_text() == study.read_text()  # replaced, not read
    assert runs[0].is_file() and runs[0].stat().st_size > 0
    set_aside = runs[0].with_suffix(".mcap.unreadable")
    assert set_aside.exists() and not set_aside.is_file()  # the FIFO, renamed
