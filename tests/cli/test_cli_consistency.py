"""One CLI: the same concept has the same option in every subcommand, the same option
means the same thing wherever it appears, each subcommand is described and refuses what
it does not know with its own usage, and the hidden aliases still work.

The tests walk every subcommand of the real parser, so a new subcommand (or a new
option) that spells a shared concept differently fails them without being listed here.
"""

import argparse
import re
import subprocess
import sys
from pathlib import Path

import pytest

from taylor_npc import __version__, cli


def _subparsers():
    parser = cli.build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    helps = {c.dest: c.help for c in action._choices_actions}
    return parser, action.choices, helps


def _visible(p):
    return [a for a in p._actions if a.option_strings and a.help is not argparse.SUPPRESS]


def _options(p):
    return {s for a in _visible(p) for s in a.option_strings}


def _required_argv(p) -> list[str]:
    """Placeholder values for a parser's required arguments (enough to get past them)."""
    argv = []
    for a in p._actions:
        if not a.option_strings and a.nargs not in ("*", "?", argparse.REMAINDER) \
                and not isinstance(a, argparse._SubParsersAction):
            argv.append("x")
        elif a.option_strings and a.required:
            argv += [a.option_strings[0], "x"]
    return argv


def test_every_subcommand_has_a_help_line_and_a_description():
    _, subs, helps = _subparsers()
    for name, p in subs.items():
        assert helps.get(name), f"{name}: no help line in the command list"
        assert p.description and len(p.description.split()) >= 8, f"{name}: no description"


def test_no_developer_notes_in_the_top_level_help():
    text = cli.build_parser().format_help()
    assert "owned by its module" not in text and "--version" in text


# concept -> (the option, spellings that must not appear for it)
CONCEPTS = {"stop time": ("--stop", {"--t-final", "--tfinal", "--t-stop", "--until", "--end",
                                     "--stop-time", "--duration"}),
            "output": ("--out", {"--output", "--dest", "--out-dir", "--outdir", "-o"}),
            "no progress": ("--quiet", {"--silent", "--no-progress", "-q"}),
            "twins": ("--fmus", {"--twins", "--flavour", "--flavor", "--kind", "--fmu-kind"}),
            "workers": ("--workers", {"--jobs", "-j", "--processes", "--n-workers", "--nproc"})}


@pytest.mark.parametrize("concept", sorted(CONCEPTS))
def test_the_same_concept_has_the_same_option_everywhere(concept):
    _, subs, _ = _subparsers()
    option, others = CONCEPTS[concept]
    for name, p in subs.items():
        assert not (_options(p) & others), f"{name}: {concept} must be {option}"


def _meaning(a: argparse.Action) -> tuple:
    """What an option does, as far as a user can tell: how many values, which ones."""
    kind = getattr(a.type, "__name__", None)
    kind = "text" if kind in (None, "str", "Path") else kind
    return (type(a).__name__, a.nargs, tuple(a.choices) if a.choices else None, kind)


def test_the_same_option_means_the_same_everywhere():
    """``--fmus`` picks python/native twins wherever it is shown, ``--stop`` is a finite
    number of seconds, ``--workers`` a positive integer, ..."""
    _, subs, _ = _subparsers()
    seen: dict[str, tuple[str, tuple]] = {}
    for name, p in subs.items():
        for a in _visible(p):
            for s in a.option_strings:
                if s in ("-h", "--help"):
                    continue
                first = seen.setdefault(s, (name, _meaning(a)))
                assert first[1] == _meaning(a), (
                    f"{s} means {first[1]} in {first[0]} but {_meaning(a)} in {name}")


def test_the_same_destination_has_the_same_spelling_everywhere():
    """A value that two subcommands store under one name is asked for with one option."""
    _, subs, _ = _subparsers()
    seen: dict[str, tuple[str, set]] = {}
    for name, p in subs.items():
        for a in _visible(p):
            strings = set(a.option_strings)
            first = seen.setdefault(a.dest, (name, strings))
            assert first[1] == strings, (f"{a.dest} is {sorted(first[1])} in {first[0]} but "
                                        f"{sorted(strings)} in {name}")


def test_every_hidden_option_is_an_alias_of_a_shown_one():
    _, subs, _ = _subparsers()
    for name, p in subs.items():
        shown = {a.dest for a in _visible(p)}
        for a in p._actions:
            if a.option_strings and a.help is argparse.SUPPRESS:
                assert a.dest in shown, f"{name}: hidden {a.option_strings} is no alias"


def test_out_and_quiet_wherever_a_command_writes_or_reports_progress():
    _, subs, _ = _subparsers()
    for name, p in subs.items():
        if name == "presets":  # prints a table at once, writes nothing
            continue
        assert {"--out", "--quiet"} <= _options(p), name
    for name in ("simulate", "peers", "cross-check"):
        assert "--stop" in _options(subs[name]), name


@pytest.mark.parametrize("name", sorted(_subparsers()[1]))
def test_an_unknown_option_prints_the_subcommands_usage(name, capsys):
    _, subs, _ = _subparsers()
    rc = cli.main([name, *_required_argv(subs[name]), "--frobnicate"])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith(f"usage: taylor-npc {name} "), err
    assert err.strip().splitlines()[-1] == (f"taylor-npc {name}: error: unrecognized "
                                            "arguments: --frobnicate")
    assert "Traceback" not in err


@pytest.mark.parametrize("name", sorted(n for n in _subparsers()[1] if n != "presets"))
def test_no_option_is_taken_by_a_prefix(name, capsys):
    """``cross-check --stop 1`` was silently ``--stop-time 1``: an abbreviation is refused."""
    _, subs, _ = _subparsers()
    option = next(s for a in _visible(subs[name]) for s in a.option_strings
                  if s.startswith("--") and len(s) > 5 and a.nargs == 0)
    rc = cli.main([name, *_required_argv(subs[name]), option[:-1]])
    err = capsys.readouterr().err
    assert rc == 2 and f"unrecognized arguments: {option[:-1]}" in err, err


def test_a_deprecated_alias_still_works_and_says_so(capsys):
    _, subs, _ = _subparsers()
    aliases = [(n, a) for n, p in subs.items() for a in p._actions
               if a.option_strings and a.help is argparse.SUPPRESS
               and type(a).__name__ == "_Deprecated"]
    assert {s for _, a in aliases for s in a.option_strings} >= {"--t-final", "--stop-time",
                                                                 "--fmus"}
    for n, a in aliases:
        value = "0.25" if a.dest == "stop" else "a.fmu"
        args = cli.parse(cli.build_parser(), [n, *_required_argv(subs[n]), a.option_strings[0],
                                              value])
        assert getattr(args, a.dest) in (0.25, [Path("a.fmu")]), (n, a.option_strings)
        assert f"{a.option_strings[0]} is deprecated, use {a.new}" in capsys.readouterr().err


def test_version_prints_the_package_version():
    out = subprocess.run([sys.executable, "-m", "taylor_npc.cli", "--version"],
                         capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == f"taylor-npc {__version__}"


def test_build_fmu_with_a_wrong_name_is_one_line_not_a_traceback():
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


def test_one_run_is_one_run_not_1_runs(tmp_path, capsys):
    from study_helpers import write_study

    study = write_study(tmp_path, """\
        design: {list: [{k: 1.0}]}
        metrics: {e: {type: rms_error, signals: [plant.x], references: [reference.r]}}
        """)
    out = str(tmp_path / "archive")
    assert cli.main(["run", str(study), "--out", out]) == 0
    first = capsys.readouterr()
    assert "\n1 run: 1 ok, 0 failed;" in first.out
    assert "1/1 run done" in first.err
    assert cli.main(["run", str(study), "--out", out]) == 0
    assert "nothing to run: the 1 run of 'toy' is in" in capsys.readouterr().err
    for text in (first.out, first.err):  # a count of 1 (not a rate such as "0.61 runs/s")
        assert not re.search(r"(?<![\d.])1 runs", text), text
