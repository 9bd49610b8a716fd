"""Study file reading: load time of generated list designs of 10^3 to 10^5 cases.

A study whose design is a ``list`` of N cases (two parameters each, one line per case,
as a script writes it) is read N = 10^3 ... 10^5. Printed per N, as medians over
``--repeat`` runs: the YAML loader with line marks (libyaml's events; the pure-Python
parser up to ``--python-max``), the same without the C count of the limits that files of
256 kB or more get first (what that count costs on a file within the limits), the same
reading PyYAML's ``CParser`` events instead of the C event reader (the loader before
``common/libyaml_events.c``), PyYAML's ``CSafeLoader`` on the same text as the
baseline measured in the same run (no marks, no limits: the ratio is what the marks and
limits cost), the whole validation of ``load_study`` (loader, system, schema, design
checks: what ``taylor-npc run`` does before planning), and the planning of the runs
(``plan_runs``: run ids), which follows it before the first run starts. For each
column: microseconds per case and the slope of log(time) against log(N) over all N
(1.0 is linear; the aim is <= 1.1 and 10^5 cases validated in under 2 s).

Then the refusals, each timed from the call to the one-line error: files over the value
limit in three shapes (a one-line flow design of 11 MB, a block list of one case per
line, nested flow lists), with the loader's C count and, as the baseline in the same
run, the builder alone; and a file over the size limit.

    python benchmarks/yaml_load.py [--sizes 1000,3000,10000,30000,100000] [--repeat 3]
                                   [--python-max 10000]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

import yaml

from taylor_npc.common import libyaml, yaml_marks
from taylor_npc.studies.schema import StudyError, load_study

HEADER = """\
study: bench-yaml-load
description: a generated list design, one case per line
system: {backend: core, preset: arm-nominal-tight}
parameters: {experiment.stop: 0.5}
metrics:
  e_rms: {type: rms_error, signals: [plant.q1, plant.q2],
          references: [reference.q_ref1, reference.q_ref2]}
design:
  list:
"""


def study_text(n: int) -> str:
    """A study of ``n`` distinct cases, written the way a script writes them."""
    rows = [f"    - {{controller.h: {0.005 + 1e-9 * i!r}, controller.theta: {25 + i % 50}}}\n"
            for i in range(n)]
    return HEADER + "".join(rows)


def median_s(fn: Callable[[], object], repeat: int) -> tuple[float, float]:
    """Median wall time and median CPU time of this process, seconds."""
    wall, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu)


def slope(ns: list[int], ts: list[float]) -> float:
    """Least-squares slope of log(t) against log(n)."""
    x = [math.log(n) for n in ns]
    y = [math.log(t) for t in ts]
    mx, my = statistics.fmean(x), statistics.fmean(y)
    return (sum((a - mx) * (b - my) for a, b in zip(x, y))
            / sum((a - mx) ** 2 for a in x))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1000,3000,10000,30000,100000")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--python-max", type=int, default=10000,
                    help="largest N read with the pure-Python parser too")
    args = ap.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",")]
    from taylor_npc.studies.runner import plan_runs

    print(f"libyaml: {yaml_marks.HAVE_LIBYAML}; C helpers (common/libyaml_*.c): "
          f"{libyaml.available()}; medians of {args.repeat}; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    print("each cell: wall ms (us per case) / CPU ms of this process; ratio: the loader "
          "(libyaml) / CSafeLoader, wall")
    cols = ["loader (libyaml)", "loader, no count", "loader, CParser", "loader (Python)",
            "CSafeLoader (base)", "load_study", "plan_runs"]
    times: dict[str, list[tuple[int, float]]] = {c: [] for c in cols}
    cpus: dict[str, list[tuple[int, float]]] = {c: [] for c in cols}
    print(f"{'N':>7} {'kB':>6} " + "".join(f"{c:>29}" for c in cols) + "  ratio")
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            text = study_text(n)
            path = Path(tmp) / f"list-{n}.yaml"
            path.write_text(text)
            row = {
                "loader (libyaml)": median_s(lambda: yaml_marks._load(text, "f", True),
                                             args.repeat),
                "loader, no count": median_s(
                    lambda: yaml_marks._load(text, "f", True, precount=False), args.repeat),
                "loader, CParser": median_s(
                    lambda: yaml_marks._load(text, "f", True, precount=False, helpers=False),
                    args.repeat),
                "CSafeLoader (base)": median_s(lambda: yaml.load(text, Loader=yaml.CSafeLoader),
                                               args.repeat),
                "load_study": median_s(lambda: load_study(path), args.repeat),
            }
            if n <= args.python_max:
                row["loader (Python)"] = median_s(lambda: yaml_marks._load(text, "f", False),
                                                  args.repeat)
            study = load_study(path)
            row["plan_runs"] = median_s(lambda: plan_runs(study), args.repeat)
            for c, (wall, cpu) in row.items():
                times[c].append((n, wall))
                cpus[c].append((n, cpu))
            cells = [f"{row[c][0] * 1e3:8.0f} ({row[c][0] / n * 1e6:5.1f}) /{row[c][1] * 1e3:7.0f}"
                     if c in row else f"{'-':>29}" for c in cols]
            ratio = row["loader (libyaml)"][0] / row["CSafeLoader (base)"][0]
            print(f"{n:>7} {len(text) / 1e3:6.0f} " + "".join(f"{c:>29}" for c in cells)
                  + f"  {ratio:5.2f}", flush=True)
        for label, table in (("slope wall", times), ("slope CPU", cpus)):
            print(f"{label:>14} " + "".join(
                f"{slope(*zip(*table[c])):29.2f}" if len(table[c]) > 1 else f"{'-':>29}"
                for c in cols))

        # Refusals: the time from the call to the one-line error, with the loader's C
        # count of large files (taylor_npc.common.libyaml) and, as the baseline in
        # the same run, without it (the builder alone checks the limits).
        print(f"refusals (C count of files >= {libyaml.PRECOUNT_BYTES // 1024} kB: "
              f"{'built' if libyaml.available() else 'NOT BUILT'}):")
        shapes = {
            "one-line flow design": "study: s\nsystem: {backend: core, preset: arm-nominal-tight}\n"
                                    "design: {list: [" + ", ".join(["{controller.h: 0.01}"] * 500_000)
                                    + "]}\n",
            "block list, one case per line": "study: s\ndesign:\n  list:\n"
                                             + "    - {a: 1, b: 2}\n" * 250_000,
            "nested flow lists": "x: [" + ", ".join(["[[1, 2], [3, [4]]]"] * 150_000) + "]\n",
        }
        for label, text in shapes.items():
            path = Path(tmp) / "refused.yaml"
            path.write_text(text)
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                load_study(path)
                msg = "accepted (!)"
            except StudyError as exc:
                msg = exc.errors[0].split(": ", 1)[1]
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            t0 = time.perf_counter()
            try:
                yaml_marks._load(text, "f", True, precount=False)
            except yaml_marks.YamlFileError:
                pass
            base = time.perf_counter() - t0
            print(f"  {label} ({len(text) / 1e6:.1f} MB): refused in {wall:.2f} s "
                  f"({cpu:.2f} s CPU; without the count {base:.2f} s: {base / wall:.1f}x): {msg}")
        huge = Path(tmp) / "huge.yaml"
        with open(huge, "wb") as f:
            f.truncate(yaml_marks.MAX_BYTES + 1)
        t0 = time.perf_counter()
        try:
            load_study(huge)
        except StudyError as exc:
            print(f"file over the size limit ({huge.stat().st_size / 1e6:.1f} MB): refused in "
                  f"{time.perf_counter() - t0:.3f} s: {exc.errors[0].split(': ', 1)[1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
