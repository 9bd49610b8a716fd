"""Study throughput: runs per second with 1 and 2 local workers, and the MCAP share.

A Latin-hypercube study of N arm runs (default 40; payload mass and observer gain
varied) is run into a fresh folder once with 1 worker and once with 2, on the
co-simulated arm (``studies/systems/arm.yaml``, FMUs built first if missing) or with
``--backend core`` on the core's simulator. Printed: wall time and runs/s for each
(pool start-up included), the speed-up, the median per-run times (simulate, write
MCAP) and the share of a run's time spent writing its MCAP file, as medians over
``--repeat`` alternating repetitions. No assertion: the figures are for reading.

    python benchmarks/study_throughput.py [--backend cosim|core] [--runs 40]
                                          [--t-final 3.0] [--workers 2] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from taylor_npc.studies.runner import run_study
from taylor_npc.studies.schema import load_study

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = {"cosim": f'"{ROOT / "studies" / "systems" / "arm.yaml"}"',
           "core": "{backend: core, preset: arm-nominal-tight}"}
STUDY = """\
study: bench-throughput
system: {system}
seed: 1
parameters: {{experiment.stop: {t_final}}}
design:
  lhs:
    n: {n}
    parameters:
      plant.delta_m2: {{low: 0, high: 5}}
      controller.theta: {{low: 20, high: 100}}
metrics:
  e_rms: {{type: rms_error, signals: [plant.q1, plant.q2],
          references: [reference.q_ref1, reference.q_ref2]}}
  tau_max: {{type: max_control, signals: [controller.tau1, controller.tau2]}}
"""


def _ensure_fmus() -> None:
    fmu_dir = ROOT / "build" / "fmus"
    if os.environ.get("TAYLOR_NPC_FMU_DIR") or list(fmu_dir.glob("*.fmu")):
        return
    print("  building the FMUs (build_fmu.py) ...")
    subprocess.run([sys.executable, str(ROOT / "build_fmu.py")], check=True,
                   stdout=subprocess.DEVNULL)


def _busy(n: int) -> int:
    s = 0
    for i in range(n):
        s += i * i
    return s


def machine_ceiling(workers: int, n: int = 4_000_000) -> float:
    """Speed-up this machine gives right now to ``workers`` processes of pure Python.

    The same work once in one process and split over a pool of ``workers``: other
    load on the machine lowers it, and it bounds what a study can reach.
    """
    import multiprocessing as mp

    t0 = time.perf_counter()
    for _ in range(workers):
        _busy(n)
    serial = time.perf_counter() - t0
    with mp.get_context("fork").Pool(workers) as pool:
        pool.map(_busy, [1] * workers)  # start the workers first
        t0 = time.perf_counter()
        pool.map(_busy, [n] * workers)
        parallel = time.perf_counter() - t0
    return serial / parallel


def _median(runs: list[dict], key: str) -> float:
    return statistics.median(r["timings"][key] for r in runs)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=40)
    ap.add_argument("--t-final", type=float, default=3.0, help="simulated s per run")
    ap.add_argument("--workers", type=int, default=2, help="the parallel case")
    ap.add_argument("--backend", choices=sorted(SYSTEMS), default="cosim")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each case; medians")
    args = ap.parse_args(argv)

    print(f"study throughput: {args.runs} arm runs of {args.t_final:g} s simulated "
          f"(Ts = 1 ms, {int(args.t_final * 1000) + 1} samples each), {args.backend} backend")
    if args.backend == "cosim":
        _ensure_fmus()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.yaml"
        path.write_text(STUDY.format(n=args.runs, t_final=args.t_final,
                                     system=SYSTEMS[args.backend]))
        study = load_study(path)
        walls: dict[int, list[float]] = {1: [], args.workers: []}
        runs_of: dict[int, list[dict]] = {1: [], args.workers: []}
        for rep in range(args.repeat):
            # Alternate the order so that a change of machine load hits both alike.
            order = (1, args.workers) if rep % 2 == 0 else (args.workers, 1)
            for workers in order:
                out = Path(tmp) / f"out-{workers}-{rep}"
                t0 = time.perf_counter()
                res = run_study(study, out, workers=workers, stream=None)
                walls[workers].append(time.perf_counter() - t0)
                assert res.executed == args.runs and res.n_failed == 0, "benchmark runs failed"
                runs_of[workers] += res.runs
                size = statistics.median((out / r["file"]).stat().st_size for r in res.runs)
        for workers in (1, args.workers):
            runs = runs_of[workers]
            wall = statistics.median(walls[workers])
            share = [r["timings"]["write_s"] / r["timings"]["total_s"] for r in runs]
            total_write = sum(r["timings"]["write_s"] for r in runs)
            total_run = sum(r["timings"]["total_s"] for r in runs)
            print(f"  {workers} worker(s): wall {wall:7.2f} s (median of {args.repeat}: "
                  f"{', '.join(f'{w:.2f}' for w in walls[workers])})   "
                  f"{args.runs / wall:6.2f} runs/s")
            print(f"               per run (median): simulate "
                  f"{_median(runs, 'simulate_s') * 1e3:6.1f} ms, write MCAP "
                  f"{_median(runs, 'write_s') * 1e3:5.1f} ms, total "
                  f"{_median(runs, 'total_s') * 1e3:6.1f} ms; file {size / 1e6:.2f} MB")
            print(f"               MCAP share of a run's time: median {statistics.median(share):.1%}"
                  f", overall {total_write / total_run:.1%}")
        speedup = statistics.median(walls[1]) / statistics.median(walls[args.workers])
        ceiling = machine_ceiling(args.workers)
        print(f"  speed-up {args.workers} workers vs 1: {speedup:.2f}x (aim >= 1.8x on 2 cores; "
              f"{os.cpu_count()} CPUs here, where {args.workers} processes of plain Python "
              f"get {ceiling:.2f}x right now)")


if __name__ == "__main__":
    # Run by benchmarks/run.py too, whose own command-line arguments are not ours.
    main(sys.argv[1:] if Path(sys.argv[0]).name == "study_throughput.py" else [])
