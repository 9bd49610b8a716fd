"""Instructions per short study run, which the load of the machine does not move.

Usage::

    python benchmarks/master_instructions.py [--runs 50] [--baseline REV ...]

``execute_run`` of the study of ``benchmarks/master.py``'s section 5 (runs of 0.2 s on
the native twins of ``studies/systems/arm.yaml``) under ``valgrind --tool=callgrind``:
after 10 runs the counters are zeroed, after ``--runs`` more they are dumped
(``callgrind_control`` on the measured process itself), so the count is that of the
runs alone, without the interpreter's start, the imports or the FMUs' loading. First
for this checkout, then for each ``--baseline`` revision, its ``src/`` extracted with
``git archive`` (given this checkout's compiled libraries where it has their loaders).
Prints the instructions per run and each baseline's over this checkout's. Needs
valgrind; takes a few minutes per tree (callgrind runs about 50 times slower).
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

#: the measured process: N runs between zeroing and dumping its own counters
CHILD = """\
import os, subprocess, sys
from pathlib import Path
from threadpoolctl import threadpool_limits
threadpool_limits(limits=1)  # as a study's worker (local_executor.one_blas_thread)
try:
    from taylor_npc.studies.execute import execute_run
    from taylor_npc.studies.plan import plan_runs
except ImportError:  # before the runner was split into modules
    from taylor_npc.studies.runner import execute_run, plan_runs
from taylor_npc.studies import runner
from taylor_npc.studies.schema import load_study
study, out, n = load_study(Path(sys.argv[1])), Path(sys.argv[2]), int(sys.argv[3])
(out / "runs").mkdir(parents=True)
tasks = runner._make_tasks(study, plan_runs(study), out / "runs")
for task in tasks[:10]:
    execute_run(task)
subprocess.run(["callgrind_control", "-z", str(os.getpid())], check=True, capture_output=True)
for task in tasks[10:10 + n]:
    execute_run(task)
subprocess.run(["callgrind_control", "-d", str(os.getpid())], check=True, capture_output=True)
"""


def measure(src: Path, study: Path, tmp: Path, n: int, tag: str) -> int:
    """Instructions per ``execute_run`` with the package of ``src`` first on the path."""
    where = tmp / f"cg-{tag}"
    where.mkdir()
    env = {**os.environ, "PYTHONPATH": str(src)}
    proc = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={where}/cg.out",
                           sys.executable, "-c", CHILD, str(study), str(where / "out"), str(n)],
                          env=env, capture_output=True, text=True)
    parts = sorted(where.glob("cg.out.*"))
    if proc.returncode != 0 or not parts:
        raise SystemExit(f"{tag}: the measured process failed: {proc.stderr.strip()[-800:]}")
    for line in parts[0].read_text().splitlines():
        if line.startswith(("summary:", "totals:")):
            return int(line.split()[1]) // n
    raise SystemExit(f"{tag}: no count in {parts[0]}")


def tree(rev: str, tmp: Path) -> Path:
    """``src/`` of ``rev``, with this checkout's compiled libraries beside their loaders."""
    dest = tmp / f"src-{rev}"
    dest.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "src"], capture_output=True)
    if archive.returncode != 0:
        raise SystemExit(f"{rev}: {archive.stderr.decode().strip()}")
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive.stdout, check=True)
    pkg = ROOT / "src" / "taylor_npc"
    for lib in [*pkg.glob("cosim/_kernel*.so"), *pkg.glob("archive/_messages*.so")]:
        target = dest / "src" / lib.relative_to(ROOT / "src")
        if (target.parent / ("kernel.py" if "_kernel" in lib.name else "messages.py")).exists():
            shutil.copy2(lib, target)
    return dest / "src"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=50, help="runs counted (after 10 not counted)")
    ap.add_argument("--baseline", action="append", default=[],
                    help="a git revision to count as well (repeatable), e.g. 326ad00")
    args = ap.parse_args(argv)
    if shutil.which("valgrind") is None or shutil.which("callgrind_control") is None:
        print("valgrind (callgrind) is not installed: nothing measured")
        return 0
    from master import STUDY, build, native_system

    with tempfile.TemporaryDirectory(prefix="npc_instructions_") as tmp:
        tmp = Path(tmp)
        built = build(tmp, light=True, studies_only=True)
        study = tmp / "study.yaml"
        study.write_text(STUDY.format(n=10 + args.runs, system=f'"{native_system(tmp, built)}"',
                                      stop=0.2))
        now = measure(ROOT / "src", study, tmp, args.runs, "now")
        print(f"this checkout: {now / 1e6:.2f} M instructions per short run ({args.runs} runs)",
              flush=True)
        for rev in args.baseline:
            then = measure(tree(rev, tmp), study, tmp, args.runs, rev)
            print(f"{rev}: {then / 1e6:.2f} M instructions per short run, {then / now:.2f}x "
                  "this checkout's", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
