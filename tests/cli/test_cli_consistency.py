"""One CLI: the same concept has the same option in every subcommand, each subcommand
is described, and the hidden aliases still work."""

import argparse
import subprocess
import sys

import pytest

from taylor_npc import __version__, cli
from taylor_npc.cli.options import DEPRECATED_ALIASES


def _subparsers():
    parser = cli.build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    helps = {c.dest: c.help for c in action._choices_actions}
    return parser, action.choices, helps


def _options(p):
    return {s for a in p._actions for s in a.option_strings if a.help is not argparse.SUPPRESS}


def test_every_subcommand_has_a_help_line_and_a_description():
    _, subs, helps = _subparsers()
    for name, p in subs.items():
        assert helps.get(name), f"{name}: no help line in the command list"
        assert p.description and len(p.description.split()) >= 8, f"{name}: no description"


def test_no_developer_notes_in_the_top_level_help():
    text = cli.build_parser().format_help()
    assert "owned by its module" not in text and "--version" in text


# concept -> (the option, spellings that must not appear for it)
CONCEPTS = {"stop time": ("--stop", {"--t-final", "--tfinal", "--t-stop", "--until"}),
            "output": ("--out", {"--output", "--dest", "--out-dir", "-o"}),
            "no progress": ("--quiet", {"--silent", "--no-progress", "-q"})}


@pytest.mark.parametrize("concept", sorted(CONCEPTS))
def test_the_same_concept_has_the_same_option_everywhere(concept):
    _, subs, _ = _subparsers()
    option, others = CONCEPTS[concept]
    for name, p in subs.items():
        assert not (_options(p) & others), f"{name}: {concept} must be {option}"


def test_out_and_quiet_wherever_a_command_writes_or_reports_progress():
    _, subs, _ = _subparsers()
    for name in ("demo", "run", "report", "simulate", "export-ssp", "peers"):
        assert {"--out", "--quiet"} <= _options(subs[name]), name
    for name in ("simulate", "peers"):
        assert "--stop" in _options(subs[name]), name


def test_a_deprecated_alias_still_works_and_says_so(capsys):
    _, subs, _ = _subparsers()
    for old, new in DEPRECATED_ALIASES.items():
        users = [n for n, p in subs.items() if old in {s for a in p._actions for s in a.option_strings}]
        assert users, old
        for n in users:
            base = {"peers": ["--out", "x"], "simulate": ["s.yaml", "--out", "x.mcap"]}[n]
            args = subs[n].parse_args([*base, old, "0.25"])
            assert args.stop == 0.25
    assert "deprecated, use --stop" in capsys.readouterr().err


def test_version_prints_the_package_version():
    out = subprocess.run([sys.executable, "-m", "taylor_npc.cli", "--version"],
                         capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == f"taylor-npc {__version__}"


def test_build_fmu_with_a_wrong_name_is_one_line_not_a_traceback():
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, str(root / "build_fmu.py"), "NoSuchFmu"],
                         capture_output=True, text=True)
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "NoSuchFmu" in lines[0] and "ArmController" in lines[0]


def test_report_writes_into_out_and_reports_progress_with_an_eta(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    from study_helpers import write_study

    study = write_study(tmp_path, """\
        design: {grid: {k: [1.0, 2.0]}}
        metrics: {e: {type: rms_error, signals: [plant.x], references: [reference.r]}}
        """)
    assert cli.main(["run", str(study), "--out", str(tmp_path / "archive"), "--quiet"]) == 0
    capsys.readouterr()
    assert cli.main(["report", str(tmp_path / "archive"), "--out", str(tmp_path / "rep")]) == 0
    captured = capsys.readouterr()
    assert (tmp_path / "rep" / "report.md").is_file()
    assert not (tmp_path / "archive" / "report.md").exists()
    lines = [line for line in captured.err.splitlines() if line.startswith("[")]
    assert lines and lines[-1].startswith("[5/5]") and all("ETA" in line for line in lines)
    md = (tmp_path / "rep" / "report.md").read_text()
    assert md.index("## Studies") < md.index("## The paper's figures")  # what is there first
    assert cli.main(["report", str(tmp_path / "archive"), "--out", str(tmp_path / "rep2"),
                     "--quiet"]) == 0
    assert capsys.readouterr() == ("", "")
