"""`taylor-npc simulate SYSTEM.yaml --out RUN.mcap`: one co-simulation, archived in MCAP."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path
from typing import Any

__all__ = ["add_parser", "add_system_arguments", "parse_assignments", "print_system_error", "simulate_to_mcap"]


def parse_assignments(items: list[str]) -> dict[str, Any]:
    """``["controller.theta=80", "controller.integral=true"]`` -> dict, YAML-typed values.

    Values are read as in a system file (:func:`~taylor_npc.common.yaml_marks.parse_yaml_value`):
    ``1e-12`` is a float, ``true`` a boolean.
    """
    from ..common.yaml_marks import parse_yaml_value

    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or "." not in key:
            raise ValueError(f"--set {item!r}: expected component.parameter=value")
        try:
            value = parse_yaml_value(text)
        except ValueError as exc:
            raise ValueError(f"--set {item!r}: {exc}") from None
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"--set {item!r}: expected a finite number, got {value!r}")
        if not isinstance(value, (bool, int, float, str)):
            raise ValueError(f"--set {item!r}: expected a number, true/false or a string, "
                             f"got {type(value).__name__}")
        out[key.strip()] = value
    return out


def check_out_file(out: Path, option: str = "--out") -> None:
    """A file to write: not an existing folder, its folder not a file. ValueError if not."""
    if out.is_dir():
        raise ValueError(f"{option} {out}: is a folder; give the file to write")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ValueError(f"{option} {out}: {parent} is not a folder")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise ValueError(f"{option} {out}: cannot write in {parent}")
            break


def add_system_arguments(p: argparse.ArgumentParser, out_help: str, set_help: str) -> None:
    """The arguments every system-file subcommand takes: SYSTEM, --out, --set."""
    p.add_argument("system", help="system file (YAML)")
    p.add_argument("--out", required=True, help=out_help)
    p.add_argument("--set", action="append", metavar="COMPONENT.PARAMETER=VALUE", help=set_help)
    p.add_argument("--quiet", action="store_true", help="no summary line on success")
    p.add_argument("--fmus", choices=("python", "native"), default=None,
                   help="run the pythonfmu FMUs or their native C twins (default: the file's "
                        "fmus key, else python)")
    p.set_defaults(out_is_file=True)


def print_system_error(system: str, exc: Exception) -> int:
    """One line per problem of a bad system file (or a bad --set) on stderr; exit status 2."""
    from ..cosim.system import SystemFileError

    if isinstance(exc, SystemFileError):
        lines = exc.errors
    elif str(exc).startswith("--"):  # an option's value: name the option, not the file
        lines = [f"taylor-npc: {exc}"]
    else:
        lines = [f"{system}: {exc}"]
    for line in lines:
        print(line, file=sys.stderr)
    return 2


def simulate_to_mcap(system_path: Path, out: Path, overrides: dict[str, Any], stop: float | None = None,
                     fmus: str | None = None, max_samples: int | None = None,
                     max_substeps: int | None = None):
    """Validate, run and archive; returns the :class:`~taylor_npc.cosim.master.CosimResult`.

    The run's samples and its controllers' samples times observer sub-steps are
    checked against ``max_samples`` and ``max_substeps`` (default
    :mod:`taylor_npc.common.limits`) before anything runs, as ``taylor-npc run`` does.
    """
    from ..archive.runs import provenance, write_run
    from ..common.files import read_regular
    from ..common.interrupts import last_interrupt, received
    from ..common.limits import MAX_SAMPLES, MAX_SUBSTEPS
    from ..fmi.description import fmu_model_description, fmu_sha256
    from ..cosim.master import run_system
    from ..cosim.system import cost_problems, load_system

    max_samples = max_samples or MAX_SAMPLES
    max_substeps = max_substeps or MAX_SUBSTEPS
    if stop is None:
        spec = load_system(system_path, overrides, fmus, max_samples, max_substeps)
    else:  # the file's own stop is not what runs: judge the costs at --stop instead
        spec = load_system(system_path, overrides, fmus, max_samples=2**62,
                           max_substeps=2**62)
        if not stop > spec.start:
            raise ValueError(f"--stop {stop:g}: must be greater than the start time "
                             f"{spec.start:g} s of {system_path}")
        if (stop - spec.start) / spec.step > max_samples:
            raise ValueError(f"--stop {stop:g}: {(stop - spec.start) / spec.step:.6g} samples "
                             f"of {spec.step:g} s, the limit is {max_samples} (raise it with "
                             "--max-samples)")
        for _, msg in cost_problems(spec, stop, max_substeps):
            raise ValueError(f"--stop {stop:g}: {msg}")
    signals_before = received()
    res = run_system(spec, stop=stop)
    if received() != signals_before:  # swallowed by an in-process FMU: not the run's failure
        raise last_interrupt()
    fmus = {name: c.fmu for name, c in spec.components.items()}
    meta = {
        "run": {
            "system": spec.name,
            "fmus": spec.fmus,
            "status": "ok" if res.error is None else "failed",
            "error": res.error or "",
            "parameters": json.dumps(overrides, sort_keys=True),
            "timings": json.dumps({k: v for k, v in res.info.items()}, sort_keys=True, default=float),
        },
        "provenance": provenance({name: fmu_sha256(p) for name, p in fmus.items()}),
    }
    attachments = {system_path.name: ("application/yaml", read_regular(system_path))}
    for name, p in fmus.items():
        attachments[f"{name}/modelDescription.xml"] = ("application/xml", fmu_model_description(p))
    out.parent.mkdir(parents=True, exist_ok=True)
    write_run(out, res, meta, attachments)
    return res


def _main(args: argparse.Namespace) -> int:
    try:
        overrides = parse_assignments(args.set or [])
        check_out_file(Path(args.out))
        res = simulate_to_mcap(Path(args.system), Path(args.out), overrides, args.stop, args.fmus,
                               args.max_samples, args.max_substeps)
    except ValueError as exc:  # SystemFileError, AlgebraicLoopError, a bad --set
        return print_system_error(args.system, exc)
    except OSError as exc:
        print(f"taylor-npc simulate: cannot write {exc.filename or args.out}: "
              f"{exc.strerror or exc}", file=sys.stderr)
        return 1
    n = len(res.t)
    if res.error is not None:
        print(f"{args.system}: run failed: {res.error}; {n} rows up to t = {res.t[-1] if n else float('nan'):g} "
              f"kept in {args.out}", file=sys.stderr)
        return 1
    wall = res.info["wall_s"]
    if not args.quiet:
        print(f"{args.system}: {n} rows to t = {res.t[-1]:g} s in {wall:.2f} s "
              f"({(res.t[-1] - res.t[0]) / wall:.1f}x real time) -> {args.out}")
    return 0


def add_parser(sub) -> None:
    """Add ``simulate`` to the CLI's subparsers."""
    from .options import add_limit_arguments, add_stop_argument

    p = sub.add_parser("simulate", help="co-simulate a system file and write one MCAP file",
                       description="Load the FMUs of a system file (docs/systems.md), "
                                   "co-simulate them with the fmpy master and write the run "
                                   "(signals, parameters, provenance, the system file and "
                                   "model descriptions) as one MCAP file. Exit 1 if the run "
                                   "failed (what was simulated is kept), 2 on a bad file.")
    add_system_arguments(p, "MCAP file to write", "override a parameter (repeatable)")
    add_stop_argument(p, "stop time, s (default: the system file's experiment.stop)")
    add_limit_arguments(p)
    p.set_defaults(func=_main)


def _export_ssp(args: argparse.Namespace) -> int:
    from ..cosim.ssp import export_ssp
    from ..cosim.system import load_system

    try:
        overrides = parse_assignments(args.set or [])
        check_out_file(Path(args.out))
        spec = load_system(args.system, overrides, args.fmus)
        out = export_ssp(spec, args.out)
    except (ValueError, OSError) as exc:  # SystemFileError is a ValueError
        return print_system_error(args.system, exc)
    if not args.quiet:
        print(f"{args.system}: {len(spec.components)} FMUs, {len(spec.connections)} connections, "
              f"{sum(len(c.parameters) for c in spec.components.values())} parameter values -> {out}")
    return 0


def add_ssp_parser(sub) -> None:
    """Add ``export-ssp`` to the CLI's subparsers."""
    p = sub.add_parser("export-ssp", help="write a system file as an SSP 1.0 package (FMUs, SSD)",
                       description="Write a system file as an SSP 1.0 package: "
                                   "SystemStructure.ssd (components, connections, parameter "
                                   "values, start and stop time, the base step for libcosim "
                                   "and OMSimulator) and the FMUs under resources/, so "
                                   "libcosim, OMSimulator and ecos run the same closed loop "
                                   "with every parameter value applied (ecos: init with "
                                   "parameter_set=\"initialValues\"; docs/fmus.md).")
    add_system_arguments(p, "SSP file to write", "override a parameter (repeatable); written into the SSD")
    p.set_defaults(func=_export_ssp)
