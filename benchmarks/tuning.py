"""Tuning studies: trials per second against a plain sweep, the optimiser's overhead per
trial, and the same tuning on the Python FMUs and on the native twins.

On the co-simulated arm (``studies/systems/arm.yaml``, the paper's mismatch, 3 s per
run), one TPE optimisation of N trials (default 48, batch 4: R and h, minimise the RMS
error under a torque limit) and a Latin-hypercube sweep of the same N runs over the same
box (R_11 and h: a sampler cannot tie R_22 to R_11), each with 1 and 2 local workers,
into fresh folders, on the native twins (``fmus: native``), ``--repeat`` times (default
3; the figures are medians over the repeats). Printed: wall time, trials (runs) per
second and their ratio to the sweep's (the runs differ: TPE goes to small h, whose runs
take longer); then, per trial, from ``optimization.json`` ``driver``: the optimiser's
overhead, its wall time with no run in flight (the executor waiting for it: the first
draws of each batch, the last tells, the index) against the median wall time of the
study's own runs, and the CPU time of its main thread then against the worker
processes' CPU time per run (``getrusage``, without their start-up: a study of one
run measures it; a loaded machine inflates wall times more than CPU times); the aim is
under 5 %. Also the driver's whole CPU time (with what it
does while runs are in flight: the later draws of a batch, the earlier tells), and
the workers' time without a run beyond the sweep's (start-up and waiting for the
runner, an end-to-end check of the overhead). Then the same optimisation on the Python
FMUs: its best trial must have the native one's gains to the digits printed
(4 significant), else the benchmark fails (exit 1).

    python benchmarks/tuning.py [--trials 48] [--t-final 3.0] [--repeat 3] [--skip-python]

Builds the FMUs and the native twins first when they are missing. The machine is
shared, so the load is printed too.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from taylor_npc.studies.runner import run_study
from taylor_npc.studies.schema import load_study

ROOT = Path(__file__).resolve().parents[1]
ARM = ROOT / "studies" / "systems" / "arm.yaml"
BOX = {"R": "{sets: [controller.R_11, controller.R_22], low: 1.0e-13, high: 1.0e-8, scale: log}",
       "controller.h": "{low: 0.005, high: 0.03, scale: log}"}
METRICS = """\
metrics:
  e_rms: {type: rms_error, signals: [plant.q1, plant.q2],
          references: [reference.q_ref1, reference.q_ref2], window: [0.5, 1.0e9]}
  tau_max: {type: max_control, signals: [controller.tau1, controller.tau2], window: [0.1, 1.0e9]}
"""
TUNE = """\
study: bench-tuning
system: "{arm}"
parameters: {{experiment.stop: {t_final}, mismatch: paper, fmus: {fmus}}}
design:
  optimize:
    parameters:
      R: {R}
      controller.h: {h}
    objectives: {{e_rms: minimize}}
    constraints: ["tau_max <= 2000"]
    sampler: {{name: tpe, startup_trials: {startup}}}
    trials: {n}
    batch: 4
    seed: 0
"""
SWEEP = """\
study: bench-tuning-sweep
system: "{arm}"
seed: 0
parameters: {{experiment.stop: {t_final}, mismatch: paper, fmus: {fmus}}}
design:
  lhs:
    n: {n}
    parameters:
      controller.R_11: {{low: 1.0e-13, high: 1.0e-8, scale: log}}
      controller.h: {{low: 0.005, high: 0.03, scale: log}}
"""


def _ensure_fmus() -> None:
    fmu_dir = ROOT / "build" / "fmus"
    if not list(fmu_dir.glob("*.fmu")):
        print("  building the FMUs (build_fmu.py) ...", flush=True)
        subprocess.run([sys.executable, str(ROOT / "build_fmu.py")], check=True,
                       stdout=subprocess.DEVNULL)
    if not list((fmu_dir / "native").glob("*.fmu")):
        print("  building the native twins (build_fmu.py --native) ...", flush=True)
        subprocess.run([sys.executable, str(ROOT / "build_fmu.py"), "--native"], check=True,
                       stdout=subprocess.DEVNULL)


def _study(tmp: Path, text: str, name: str):
    p = tmp / f"{name}.yaml"
    p.write_text(text + METRICS)
    return load_study(p)


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _run(study, out: Path, workers: int) -> tuple[float, list[float], float]:
    """Wall time, each run's wall time (``total_s``) and the CPU time of the worker
    processes (they end with the study: their start-up is in it)."""
    t0, c0 = time.perf_counter(), _children_cpu()
    outcome = run_study(study, out, workers=workers, stream=None)
    wall = time.perf_counter() - t0
    return wall, [r["timings"].get("total_s", float("nan")) for r in outcome.runs], \
        _children_cpu() - c0


def _best(out: Path) -> tuple[dict, float]:
    rec = json.loads((out / "optimization.json").read_text())
    (n,) = rec["best"]
    t = rec["trials"][n]
    return t["params"], t["values"][0]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=48)
    ap.add_argument("--t-final", type=float, default=3.0)
    ap.add_argument("--repeat", type=int, default=3, help="runs of each study (medians)")
    ap.add_argument("--skip-python", action="store_true",
                    help="do not repeat the optimisation on the Python FMUs")
    args = ap.parse_args()
    _ensure_fmus()
    n, tf, reps = args.trials, args.t_final, max(1, args.repeat)
    load = os.getloadavg()[0]
    print(f"tuning benchmark: {n} trials of {tf:g} s on the co-simulated arm (mismatch), "
          f"batch 4, {reps} repeat(s), load average {load:.1f}, {os.cpu_count()} CPUs")
    fill = dict(arm=ARM, t_final=tf, R=BOX["R"], h=BOX["controller.h"], n=n,
                startup=min(10, max(4, n // 4)))
    med = statistics.median
    with tempfile.TemporaryDirectory(prefix="bench-tuning-") as d:
        tmp = Path(d)
        tune = _study(tmp, TUNE.format(fmus="native", **fill), "tune")
        sweep = _study(tmp, SWEEP.format(fmus="native", **fill), "sweep")
        one = _study(tmp, SWEEP.format(fmus="native", **{**fill, "n": 1}), "one")
        rows: dict[tuple[str, int], list[tuple]] = {}
        bests = set()
        start_cpu = []  # a worker's start-up CPU time (its first run costs it), per repeat
        for rep in range(reps):
            c_one = _run(one, tmp / f"one-{rep}", 1)[2]
            for workers in (1, 2):
                for label, s in (("sweep", sweep), ("tuning", tune)):
                    out = tmp / f"{label}-{workers}-{rep}"
                    wall, per_run, cpu_all = _run(s, out, workers)
                    drv = {}
                    if label == "tuning":
                        drv = json.loads((out / "optimization.json").read_text())["driver"]
                        bests.add(_digits(_best(out)[0]))
                    # the workers' time without a run (start-up, waiting for the runner)
                    idle = (wall * workers - sum(per_run)) / n
                    rows.setdefault((label, workers), []).append(
                        (wall, med(per_run), drv, cpu_all, idle, rep))
                    if (label, workers) == ("sweep", 1):  # one worker's: S + n r, S + r
                        start_cpu.append(c_one - (cpu_all - c_one) / (n - 1))
                    print(f"  {label:7s} {workers} worker(s), repeat {rep + 1}: {wall:7.2f} s, "
                          f"{n / wall:6.2f} {'trials' if label == 'tuning' else 'runs'}/s",
                          flush=True)
        wall_of = {k: med(r[0] for r in v) for k, v in rows.items()}
        print(f"\n  medians of {reps} repeat(s)")
        print("  workers  sweep runs/s  tuning trials/s  tuning / sweep")
        for workers in (1, 2):
            ws, wt = wall_of["sweep", workers], wall_of["tuning", workers]
            print(f"  {workers:7d}  {n / ws:12.2f}  {n / wt:15.2f}  {ws / wt:14.2f}")
        print("\n  per trial    wall: median run  overhead  share   CPU: run  overhead  share"
              "  driver  idle vs sweep")
        met = []
        for workers in (1, 2):
            tr = rows["tuning", workers]
            per_trial = med(r[2]["overhead_s"] / r[2]["trials"] for r in tr)
            main_cpu = med(r[2]["overhead_cpu_s"] / r[2]["trials"] for r in tr)
            cpu = med(r[2]["cpu_s"] / r[2]["trials"] for r in tr)
            run_s = med(r[1] for r in tr)
            # the workers' CPU time per run, without their start-up
            run_cpu = med((r[3] - workers * start_cpu[r[5]]) / n for r in tr)
            # a worker's time without a run, per trial, beyond the sweep's per run (TPE
            # goes to small h, whose runs take longer: the wall times compare other runs)
            extra = med(r[4] for r in tr) - med(r[4] for r in rows["sweep", workers])
            met.append((per_trial / run_s < 0.05, main_cpu / run_cpu < 0.05))
            print(f"  {workers} worker(s)   {run_s * 1e3:12.1f} ms {per_trial * 1e3:6.2f} ms "
                  f"{per_trial / run_s * 100:5.1f} %  {run_cpu * 1e3:6.1f} ms {main_cpu * 1e3:6.2f} ms "
                  f"{main_cpu / run_cpu * 100:5.1f} %  {cpu * 1e3:4.2f} ms {extra * 1e3:8.2f} ms")
        print("  (overhead: the driver's time with no run in flight, its main thread's CPU time "
              "then; driver: all its CPU time; run CPU: the worker processes' per run, "
              f"without their start-up ({med(start_cpu) * 1e3:.0f} ms each);\n"
              "   idle vs sweep: the workers' time without a run per trial, beyond the sweep's "
              "per run)")
        print("  overhead under 5 % of a run (wall, CPU): " + ", ".join(
            f"{w} worker(s) {'yes' if m[0] else 'NO'}, {'yes' if m[1] else 'NO'}"
            for w, m in zip((1, 2), met))
            + f"; opening the study and hashing the FMUs, once: "
              f"{med(r[2]['startup_s'] for r in rows['tuning', 1]) * 1e3:.0f} ms")
        if len(bests) != 1:
            print(f"  the repeats found different best trials: {sorted(bests)}")
            return 1
        native_best, native_value = _best(tmp / f"tuning-2-{reps - 1}")
        print(f"\n  best on the native twins: {_digits(native_best)}, e_rms = {native_value:.4g}"
              f" (the same in every repeat and with 1 and 2 workers)")
        if args.skip_python:
            return 0
        py = _study(tmp, TUNE.format(fmus="python", **fill), "tune-python")
        wall, per_run, _ = _run(py, tmp / "python", 2)
        py_best, py_value = _best(tmp / "python")
        print(f"  best on the Python FMUs: {_digits(py_best)}, e_rms = {py_value:.4g} "
              f"({wall:.1f} s with 2 workers, median run {statistics.median(per_run):.3f} s)")
        same = _digits(py_best) == _digits(native_best) and f"{py_value:.4g}" == f"{native_value:.4g}"
        print(f"  same best gains to the printed digits: {'yes' if same else 'NO'}")
        return 0 if same else 1


def _digits(params: dict) -> str:
    return ", ".join(f"{k} = {v:.4g}" for k, v in params.items())


if __name__ == "__main__":
    sys.exit(main())
