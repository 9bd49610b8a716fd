"""`taylor-npc demo`: the paper's studies, archived and reported; or the core presets.

With study files in ``--studies`` (default ``studies/``), each runs into
``OUT/<study name>/`` (``taylor-npc run``; finished runs are kept, so a second demo only
reports) and ``taylor-npc report OUT`` writes the figures and ``OUT/report.md``. When
none is there or none is valid, or with ``--presets``, the core simulator runs the
named presets directly and writes ``fig1..fig8`` and ``summary.csv`` (no archive).
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import numpy as np

from ..control import presets
from ..common.wording import plural
from ..control.simulate import SimResult, simulate

__all__ = ["add_parser", "run_demo", "run_studies", "summarise"]


def summarise(name: str, r: SimResult, wall: float) -> dict:
    """Headline figures of one run (errors after the first 0.5 s, where the transient is over)."""
    row: dict = {"preset": name, "status": "ok" if r.error is None else f"failed: {r.error}", "wall_s": round(wall, 3)}
    late = r.t >= 0.5
    if "q" in r.signals:
        e = r["q"] - r["q_ref"]
        row.update(
            max_e1_after_0p5s=np.abs(e[late, 0]).max(),
            max_e2_after_0p5s=np.abs(e[late, 1]).max(),
            final_e2=e[-1, 1],
            max_abs_tau1=np.abs(r["tau"][:, 0]).max(),
            max_abs_tau2=np.abs(r["tau"][:, 1]).max(),
        )
    else:
        row.update(final_e_r=r["e_r"][-1], max_abs_v=np.abs(r["U"][:, 0]).max(), max_abs_w=np.abs(r["U"][:, 1]).max())
    return row


def run_demo(out: Path, stream=sys.stderr) -> list[dict]:
    """Run every core preset, write ``fig1..fig8`` and ``summary.csv`` into ``out``."""
    from ..report import plots
    from .progress import Progress

    out.mkdir(parents=True, exist_ok=True)
    runs: dict[str, SimResult] = {}
    rows = []
    progress = Progress(len(presets.PRESETS), stream)
    for name in presets.PRESETS:
        t0 = time.perf_counter()
        runs[name] = simulate(presets.get(name))
        rows.append(summarise(name, runs[name], time.perf_counter() - t0))
        progress.step(f"{name}: {rows[-1]['status']} ({rows[-1]['wall_s']} s)")
    u = runs["unicycle"]
    figs = {
        "fig1_unicycle_path.png": plots.fig1_unicycle_path(u.t, u.signals),
        "fig2_unicycle_error.png": plots.fig2_unicycle_error(u.t, u.signals),
        "fig3_unicycle_inputs.png": plots.fig3_unicycle_inputs(u.t, u.signals),
    }
    nominal = {"tight": runs["arm-nominal-tight"].signals, "printed weights": runs["arm-nominal-printed"].signals}
    t_arm = runs["arm-nominal-tight"].t
    figs["fig4_arm_positions.png"] = plots.fig4_arm_positions(t_arm, nominal)
    figs["fig5_arm_velocities.png"] = plots.fig5_arm_velocities(t_arm, nominal)
    figs["fig6_observer_error.png"] = plots.fig6_observer_error(t_arm, runs["arm-nominal-tight"].signals)
    figs["fig7_torques.png"] = plots.fig7_torques(t_arm, nominal)
    mis = {
        "(a) no integral": runs["arm-mismatch-tight"].signals,
        "(b) integral, exact alpha": runs["arm-integral-tight"].signals,
        "(b') integral, printed alpha": runs["arm-integral-tight-printed-alpha"].signals,
    }
    figs["fig8_mismatch.png"] = plots.fig8_mismatch(runs["arm-mismatch-tight"].t, mis)
    for fname, fig in figs.items():
        plots.save(fig, out / fname)
    keys = sorted({k for r in rows for k in r}, key=lambda k: (k != "preset", k != "status", k))
    with open(out / "summary.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    return rows


def run_studies(files: list[Path], out: Path, workers: int | None = None,
                stream=sys.stderr) -> list[str]:
    """Run each study file into ``out/<study name>``; returns the names of those that ran.

    An invalid study file is reported and skipped; failed runs are kept in the archive
    (the report shows them). Each study's line says how many runs were executed now and
    how many were found archived (a second demo executes none), and a last line adds
    them up.
    """
    from ..studies.runner import StudyDirError, run_study
    from ..studies.schema import StudyError, load_study

    ran = []
    executed = archived = 0
    for f in files:
        try:
            study = load_study(f)
        except StudyError as exc:
            more = f"\n    ({len(exc.errors) - 3} more)" if len(exc.errors) > 3 else ""
            print(f"  {f.name}: invalid, skipped:\n    " + "\n    ".join(exc.errors[:3]) + more)
            continue
        t0 = time.perf_counter()
        try:
            outcome = run_study(study, out / study.name, workers=workers, stream=stream)
        except StudyDirError as exc:
            print(f"  {f.name}: {exc}, skipped")
            continue
        n_ok = sum(r["status"] == "ok" for r in outcome.runs)
        kept = len(outcome.runs) - outcome.executed
        print(f"  {study.name:28s} {plural(len(outcome.runs), 'run'):>8s}, {n_ok} ok, "
              f"{outcome.n_failed} failed; {outcome.executed} executed, {kept} archived "
              f"before ({time.perf_counter() - t0:.1f} s)")
        executed, archived = executed + outcome.executed, archived + kept
        ran.append(study.name)
    if ran:
        print(f"{plural(len(ran), 'study')}: {plural(executed, 'run')} executed, "
              f"{archived} found archived")
    return ran


def _main(args: argparse.Namespace) -> int:
    out = Path(args.out)
    files = [] if args.presets else sorted(Path(args.studies).glob("*.yaml"))
    if files:
        print(f"running {plural(len(files), 'study')} from {args.studies}/ into {out}/")
        out.mkdir(parents=True, exist_ok=True)
        stream = None if args.quiet else sys.stderr
        if run_studies(files, out, args.workers, stream):
            from ..report.document import build_report, report_steps
            from .progress import Progress

            path = build_report(out, progress=Progress(report_steps(out), stream).step)
            print(f"report written to {path.resolve()}")
            return 0
        print("no study ran; falling back to the core presets")
    elif not args.presets:
        print(f"no study files in {args.studies}/; falling back to the core presets")
    print(f"running {len(presets.PRESETS)} paper scenarios on the core simulator")
    run_demo(out, None if args.quiet else sys.stderr)
    print(f"figures and summary.csv written to {out.resolve()}")
    return 0


def add_parser(sub) -> None:
    """Add ``demo`` to the CLI's subparsers."""
    from .options import positive_int

    p = sub.add_parser("demo", help="run the paper's studies and write the report to --out",
                       description="Run every study file in --studies into OUT/<study>/ "
                                   "(finished runs are kept, so a second demo only reports), "
                                   "then write OUT/report.md with the paper's figures. With "
                                   "no study file, or --presets, run the core presets only "
                                   "(fig1..fig8 and summary.csv, no archive).")
    p.add_argument("--out", default="results", help="output folder (default: results)")
    p.add_argument("--studies", default="studies",
                   help="folder of study files to run (default: studies)")
    p.add_argument("--workers", type=positive_int, metavar="N", help="worker processes per study")
    p.add_argument("--presets", action="store_true",
                   help="run the core presets only (no studies, no archive)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=_main)
