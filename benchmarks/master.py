"""The master at the FMUs' own speed (issue 22): engines, libcosim, the C floor, studies.

Usage::

    python benchmarks/master.py [--t-final 10] [--repeat 5] [--runs 1000] [--run-stop 0.2]
                                [--study-repeat 5] [--baseline REV] [--baseline-runs 200]
                                [--studies-only] [--light] [--json OUT]

Everything is built first, into a temporary directory, by the real builds: the native
twins, the pythonfmu FMUs of the arm loop (``--light``: without the bundled Python, faster
to build, the same code in this process) and the trivial native FMU
``benchmarks/floor/Floor.c``. Then, in this one run:

1. **Loops** (``studies/systems/arm.yaml`` for ``--t-final`` s at 1 ms): the native arm
   loop, the pythonfmu arm loop and the floor loop (three Floor FMUs with the arm loop's
   12 connections) on each engine of :func:`taylor_npc.cosim.master.run_system`,
   ``kernel`` and ``reference``; all six alternate, ``--repeat`` times, and the median
   wall time per step is printed.
2. **libcosim** on the SSP export of the native arm loop and of the floor loop, alternated.
3. **The C floor**: the native arm loop and the floor loop driven from C
   (``benchmarks/native/loop_timing.c``, the master's own exchange order, no Python, no
   record, no checks): the physical floor of a master.
4. **Where the time goes**: the kernel with ``timing=True``: the share of the wall time
   inside the FMUs' ``fmi2DoStep``/``fmi2GetReal``/``fmi2SetReal``.
5. **Studies**: ``--runs`` runs of ``--run-stop`` s on the native twins (Latin hypercube
   over payload and observer gain) with 1 and 2 local workers, alternated
   ``--study-repeat`` times (medians), runs per second, with the same study of
   ``--baseline-runs`` runs with the runner of ``--baseline`` (default: main before
   issue 22), extracted with ``git archive`` and run in a subprocess, "today". Each study also reports the CPU time per run of its runner and its workers,
   which other load on the machine moves far less than the wall time: two workers on
   two free cores can reach at most 2 x (one worker's CPU per run) / (the CPU per run of
   a worker among two, plus the runner's), printed as "by CPU per run" beside the
   measured ratio. ``--studies-only`` skips 1-4 (and the pythonfmu builds).

Aims (issue 22), printed with the measured figure: the native arm loop on the kernel
>= 3x faster than libcosim and within 5x of the C floor; the pythonfmu arm loop's wall
time within 1.3x of its FMUs' own time; short native runs >= 10x the runs per second of
the baseline on one worker, and >= 1.7x from a second worker. Medians; ratios within
this run; no assertion.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
for path in (str(HERE), str(ROOT), str(HERE / "floor")):
    if path not in sys.path:
        sys.path.insert(0, path)

SYSTEM = ROOT / "studies" / "systems" / "arm.yaml"
ARM_FMUS = ("ArmReference", "ArmController", "TwoLinkArm")
#: main before issue 22: the master's Python loop, a fresh instance per run
BASELINE = "326ad00"
AIMS = {"libcosim_over_kernel": 3.0, "kernel_over_c_floor": 5.0, "python_wall_over_fmus": 1.3,
        "study_over_baseline": 10.0, "two_workers": 1.7}


def _verdict(met: bool) -> str:
    return "aim met" if met else "AIM NOT MET"


# --------------------------------------------------------------------------- builds
def build(tmp: Path, light: bool, studies_only: bool = False) -> dict:
    """pythonfmu arm FMUs in ``tmp/fmus``, their native twins in ``tmp/fmus/native``,
    Floor.fmu in ``tmp/floor`` (only the twins for ``studies_only``)."""
    from floor_fmu import build_floor

    from taylor_npc.fmi.build import build_all
    from taylor_npc.fmi.native import build_native

    fmus = tmp / "fmus"
    build_native(dest=fmus / "native", platforms=("linux64",))
    if studies_only:
        return {"fmu_dir": fmus}
    build_all(fmus, names=list(ARM_FMUS), light=light)
    return {"fmu_dir": fmus, "floor": build_floor(tmp / "floor")}


def specs(built: dict, tmp: Path) -> dict:
    from native import _load, floor_system

    from taylor_npc.cosim.system import load_system

    os.environ["TAYLOR_NPC_FMU_DIR"] = str(built["fmu_dir"])
    return {"arm native": load_system(SYSTEM, fmus="native"),
            "arm python": load_system(SYSTEM, fmus="python"),
            "floor": _load(floor_system(tmp, built["floor"]), None)}


# ---------------------------------------------------------------------------- loops
def loops(systems: dict, t_final: float, repeat: int) -> dict:
    """Wall time per step of each loop on each engine, alternated, medians."""
    from taylor_npc.cosim.master import run_system

    cases = [(key, engine) for key in systems for engine in ("kernel", "reference")]
    walls: dict = {c: [] for c in cases}
    for key, engine in cases:  # warm-up: extract the FMUs, load the libraries once
        run_system(systems[key], stop=0.01, engine=engine)
    for _ in range(repeat):
        for key, engine in cases:
            res = run_system(systems[key], stop=t_final, engine=engine)
            if res.error is not None:
                raise SystemExit(f"{key} on {engine} failed: {res.error}")
            walls[(key, engine)].append(res.info["wall_s"])
    n = round(t_final / 0.001)
    return {f"{key} / {engine}": {"wall_s": statistics.median(w), "walls": w,
                                  "step_us": statistics.median(w) / n * 1e6,
                                  "rt": t_final / statistics.median(w)}
            for (key, engine), w in walls.items()}


def shares(systems: dict, t_final: float, repeat: int) -> dict:
    """The kernel with timing: the share of the wall time inside the FMUs' calls."""
    from taylor_npc.cosim.master import run_system

    out = {}
    for key in ("arm native", "arm python"):
        rows = []
        for _ in range(repeat):
            info = run_system(systems[key], stop=t_final, engine="kernel", timing=True).info
            inside = sum(sum(info[k].values()) for k in ("do_step_s", "get_s", "set_s"))
            rows.append((info["wall_s"], inside, sum(info["do_step_s"].values())))
        wall = statistics.median(r[0] for r in rows)
        out[key] = {"wall_over_fmus": statistics.median(r[0] / r[1] for r in rows),
                    "master_share": statistics.median(1 - r[1] / r[0] for r in rows),
                    "do_step_share": statistics.median(r[2] / r[0] for r in rows),
                    "wall_s": wall}
    return out


# -------------------------------------------------------------------------- C floor
def c_floor(systems: dict, tmp: Path, steps: int = 2000, passes: int = 11) -> dict:
    """The loops driven from C, in the master's exchange order (loop_timing.c)."""
    from taylor_npc.cosim.master import _exchange, describe, plan
    from taylor_npc.fmi.extraction import extracted_folder

    exe = tmp / "loop_timing"
    subprocess.run(["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror",
                    f"-I{ROOT / 'native' / 'include'}", str(HERE / "native" / "loop_timing.c"),
                    "-o", str(exe), "-ldl"], check=True)
    out = {}
    for key in ("arm native", "floor"):
        spec = systems[key]
        descs = {n: describe(c.fmu) for n, c in spec.components.items()}
        ex = _exchange(spec, plan(spec, descs))
        names = list(spec.components)
        lines = [f"fmus {len(names)}"]
        for name in names:
            desc, where = descs[name], Path(extracted_folder(spec.components[name].fmu))
            lib = where / "binaries" / "linux64" / f"{desc.model_identifier}.so"
            params = spec.components[name].parameters
            real = [(desc.variables[p].vr, float(v)) for p, v in params.items()
                    if desc.variables[p].type == "Real"]
            boolean = [(desc.variables[p].vr, int(bool(v))) for p, v in params.items()
                       if desc.variables[p].type == "Boolean"]
            lines.append(f"fmu {lib} {desc.guid} {(where / 'resources').as_uri()} {len(real)} "
                         + " ".join(f"{vr} {v!r}" for vr, v in real) + f" {len(boolean)} "
                         + " ".join(f"{vr} {v}" for vr, v in boolean))
        lines.append(f"ports {len(ex.gauss_seidel)}")
        for p in ex.gauss_seidel:
            comp, pnames, kind, cols = ex.ports[p]
            vrs = [descs[comp].variables[n].vr for n in pnames]
            lines.append(f"port {names.index(comp)} {kind} {len(vrs)} "
                         + " ".join(map(str, vrs)) + " " + " ".join(map(str, cols)))
        lines.append(f"slots {len(ex.columns)}")
        lines.append(f"run {steps} {spec.step!r} {passes}")
        plan_file = tmp / f"{key.replace(' ', '_')}.plan"
        plan_file.write_text("\n".join(lines) + "\n")
        proc = subprocess.run([str(exe), str(plan_file)], capture_output=True, text=True)
        if proc.returncode != 0:
            raise SystemExit(f"loop_timing failed on {key}: {proc.stderr.strip()}")
        per = [float(line.split()[1]) for line in proc.stdout.splitlines()
               if line.startswith("PASS ")]
        out[key] = {"step_us": statistics.median(per) / 1e3, "passes": per}
    return out


# -------------------------------------------------------------------------- studies
STUDY = """\
study: bench-master-{n}
system: {system}
seed: 1
parameters: {{experiment.stop: {stop}}}
design:
  lhs:
    n: {n}
    parameters:
      plant.delta_m2: {{low: 0, high: 5}}
      controller.theta: {{low: 20, high: 100}}
metrics:
  e_rms: {{type: rms_error, signals: [plant.q1, plant.q2],
          references: [reference.q_ref1, reference.q_ref2]}}
"""

#: a child interpreter runs one study with the runner on its sys.path, as ``taylor-npc
#: run`` does (one BLAS thread from the start where the runner has it); prints runs, wall,
#: the runner's own CPU time and its workers' (those it waited for), s
CHILD = """\
import resource, sys, time
from pathlib import Path
try:
    from taylor_npc.common.blas_threads import one_from_start
    one_from_start()  # what cli/run.py does before it imports the runner
except ImportError:  # a runner from before it
    pass
from taylor_npc.studies.runner import run_study
from taylor_npc.studies.schema import load_study
study = load_study(Path(sys.argv[1]))
t0, c0 = time.perf_counter(), time.process_time()
res = run_study(study, Path(sys.argv[2]), workers=int(sys.argv[3]), stream=None)
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
ch = resource.getrusage(resource.RUSAGE_CHILDREN)
print(res.executed, res.n_failed, wall, cpu, ch.ru_utime + ch.ru_stime)
"""


def native_system(tmp: Path, built: dict) -> Path:
    """arm.yaml on the native twins of ``built``."""
    text = SYSTEM.read_text().replace("fmu_dir: ../../build/fmus", f"fmu_dir: {built['fmu_dir']}")
    path = tmp / "arm-native.yaml"
    path.write_text(text + "fmus: native\n")
    return path


def study_rate(tmp: Path, system: Path, n: int, stop: float, workers: int, tag: str,
               pythonpath: str | None = None) -> dict:
    folder = tmp / f"study-{tag}"
    folder.mkdir()
    study = folder / "study.yaml"
    study.write_text(STUDY.format(n=n, system=f'"{system}"', stop=stop))
    env = dict(os.environ)
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    proc = subprocess.run([sys.executable, "-c", CHILD, str(study), str(folder / "out"),
                           str(workers)], capture_output=True, text=True, env=env)
    if proc.returncode != 0:
        raise SystemExit(f"study {tag} failed: {proc.stderr.strip()[-500:]}")
    executed, failed, wall, cpu, workers_cpu = proc.stdout.split()[-5:]
    if int(failed):
        raise SystemExit(f"study {tag}: {failed} runs failed")
    runs = json.loads((folder / "out" / "manifest.json").read_text())["runs"]
    per_run = {k: statistics.median(r["timings"][k] for r in runs) * 1e3
               for k in ("simulate_s", "write_s", "total_s")}
    # the fastest run: what a run costs when no other process takes the core meanwhile
    fastest = min(r["timings"]["total_s"] for r in runs) * 1e3
    return {"runs": int(executed), "wall_s": float(wall), "runs_per_s": int(executed) / float(wall),
            "per_run_ms": per_run, "fastest_run_ms": fastest,
            # CPU per run: the runner's own (planning, pool, index) and its workers'
            "runner_cpu_ms": float(cpu) / int(executed) * 1e3,
            "workers_cpu_ms": float(workers_cpu) / int(executed) * 1e3}


def baseline_tree(tmp: Path, rev: str) -> Path | None:
    """``src/`` of ``rev`` extracted into ``tmp`` (None without git or the commit)."""
    dest = tmp / "baseline"
    dest.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "src"],
                             capture_output=True)
    if archive.returncode != 0:
        print(f"   baseline {rev}: not measured ({archive.stderr.decode().strip()})")
        return None
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive.stdout, check=True)
    return dest / "src"


# ----------------------------------------------------------------------------- main
def parts_1_to_4(args, tmp: Path, built: dict, fig: dict) -> None:
    """Sections 1-4: the loops, libcosim, the C floor, where the time goes."""
    systems = specs(built, tmp)
    lp = fig["loops"] = loops(systems, args.t_final, args.repeat)
    print(f"1. loops, {args.t_final:g} s at 1 ms, median of {args.repeat} alternated runs")
    for key in systems:
        k, r = lp[f"{key} / kernel"], lp[f"{key} / reference"]
        print(f"   {key:11s} kernel {k['step_us']:8.2f} us/step ({k['rt']:7.1f}x real time)   "
              f"reference {r['step_us']:8.2f} us/step ({r['rt']:6.1f}x)   "
              f"reference / kernel {r['step_us'] / k['step_us']:6.2f}x", flush=True)

    from native import libcosim

    lc = fig["libcosim"] = libcosim({"arm": {"spec": systems["arm native"]},
                                     "floor": {"spec": systems["floor"]}},
                                    tmp, args.t_final, args.repeat)
    kernel_arm = lp["arm native / kernel"]["step_us"]
    if lc is None:
        print("2. libcosim: not measured (libcosimpy missing or its run failed)")
    else:
        ratio = lc["arm"]["step_us"] / kernel_arm
        fig["libcosim_over_kernel"] = ratio
        print(f"2. libcosim (exported SSP), median of {args.repeat}: native arm loop "
              f"{lc['arm']['step_us']:.2f} us/step, floor loop {lc['floor']['step_us']:.2f} "
              f"us/step")
        print(f"   libcosim / kernel, native arm loop {ratio:6.2f}x   "
              f"{_verdict(ratio >= AIMS['libcosim_over_kernel'])} "
              f"(>= {AIMS['libcosim_over_kernel']:g}x); floor loop "
              f"{lc['floor']['step_us'] / lp['floor / kernel']['step_us']:.2f}x", flush=True)

    cf = fig["c_floor"] = c_floor(systems, tmp)
    ratio = kernel_arm / cf["arm native"]["step_us"]
    fig["kernel_over_c_floor"] = ratio
    print(f"3. the loops driven from C (loop_timing.c), median of 11 passes of 2000 steps: "
          f"native arm loop {cf['arm native']['step_us']:.2f} us/step, floor loop "
          f"{cf['floor']['step_us']:.3f} us/step")
    best = (min(lp["arm native / kernel"]["walls"]) / round(args.t_final / 0.001) * 1e6
            / min(cf["arm native"]["passes"]) * 1e3)
    fig["kernel_over_c_floor_best"] = best
    print(f"   kernel / C floor, native arm loop {ratio:6.2f}x (best runs of each {best:.2f}x)   "
          f"{_verdict(ratio <= AIMS['kernel_over_c_floor'])} (<= "
          f"{AIMS['kernel_over_c_floor']:g}x); floor loop "
          f"{lp['floor / kernel']['step_us'] / cf['floor']['step_us']:.2f}x", flush=True)

    sh = fig["shares"] = shares(systems, args.t_final, max(3, args.repeat // 2))
    print("4. the kernel with timing=True: wall time over the FMUs' own doStep/get/set time")
    for key, s in sh.items():
        aim = (f"   {_verdict(s['wall_over_fmus'] <= AIMS['python_wall_over_fmus'])} "
               f"(<= {AIMS['python_wall_over_fmus']:g}x)" if key == "arm python" else "")
        print(f"   {key:11s} {s['wall_over_fmus']:6.3f}x, master's own share "
              f"{s['master_share']:6.1%} (doSteps {s['do_step_share']:.1%}){aim}", flush=True)


def _study_line(label: str, st: dict) -> str:
    ms = st["per_run_ms"]
    return (f"   {label}: {st['wall_s']:7.2f} s, {st['runs_per_s']:7.1f} runs/s; per run (median, "
            f"in the worker): simulate {ms['simulate_s']:.2f} ms, write {ms['write_s']:.2f} ms, "
            f"total {ms['total_s']:.2f} ms (fastest {st['fastest_run_ms']:.2f} ms); CPU per "
            f"run: runner {st['runner_cpu_ms']:.2f} ms, workers {st['workers_cpu_ms']:.2f} ms")


def studies(args, tmp: Path, built: dict, fig: dict) -> None:
    """Section 5: the short-run study on 1 and 2 workers, alternated, and the baseline."""
    from study_throughput import machine_ceiling

    system = native_system(tmp, built)
    src = baseline_tree(tmp, args.baseline) if args.baseline else None
    rows: dict = {1: [], 2: [], "baseline": []}
    print(f"5. study of {args.runs} native runs of {args.run_stop:g} s: 1 worker, 2 workers"
          + (f" and the baseline {args.baseline}" if src is not None else "")
          + f" alternated, {args.study_repeat} times", flush=True)
    for rep in range(args.study_repeat):
        for workers in (1, 2):
            st = study_rate(tmp, system, args.runs, args.run_stop, workers, f"w{workers}-{rep}")
            rows[workers].append(st)
            print(_study_line(f"{workers} worker(s), #{rep + 1}", st), flush=True)
        if src is not None:
            base = study_rate(tmp, system, args.baseline_runs, args.run_stop, 1,
                              f"baseline-{rep}", pythonpath=str(src))
            rows["baseline"].append(base)
            print(_study_line(f"baseline {args.baseline}, {args.baseline_runs} runs, 1 worker",
                              base), flush=True)
    med = {k: {key: statistics.median(r[key] for r in v)
               for key in ("runs_per_s", "runner_cpu_ms", "workers_cpu_ms", "fastest_run_ms")}
           for k, v in rows.items() if v}
    fig["study"] = {"rows": rows, "medians": med}
    speedup = med[2]["runs_per_s"] / med[1]["runs_per_s"]
    fig["two_workers"] = speedup
    # what two free cores would give: the workers' CPU per run when two run at once, plus
    # the runner's, shared by two cores, against one worker's CPU per run
    by_cpu = 2 * med[1]["workers_cpu_ms"] / (med[2]["workers_cpu_ms"] + med[2]["runner_cpu_ms"])
    fig["two_workers_by_cpu"] = by_cpu
    ceiling = fig["machine_ceiling"] = machine_ceiling(2)
    print(f"   medians: 1 worker {med[1]['runs_per_s']:.1f} runs/s, 2 workers "
          f"{med[2]['runs_per_s']:.1f} runs/s; CPU per run: 1 worker {med[1]['workers_cpu_ms']:.2f}"
          f" ms (runner {med[1]['runner_cpu_ms']:.2f}), 2 workers {med[2]['workers_cpu_ms']:.2f} ms "
          f"(runner {med[2]['runner_cpu_ms']:.2f})")
    print(f"   2 workers / 1: {speedup:.2f}x   {_verdict(speedup >= AIMS['two_workers'])} "
          f"(>= {AIMS['two_workers']:g}x); by CPU per run {by_cpu:.2f}x; two processes of plain "
          f"Python get {ceiling:.2f}x on this machine right now")
    if "baseline" in med:
        base = med["baseline"]
        ratio = med[1]["runs_per_s"] / base["runs_per_s"]
        fig["study_over_baseline"] = ratio
        fastest = base["fastest_run_ms"] / med[1]["fastest_run_ms"]
        fig["study_fastest_over_baseline"] = fastest
        cpu = base["workers_cpu_ms"] / med[1]["workers_cpu_ms"]
        fig["study_cpu_over_baseline"] = cpu
        print(f"   now / today, runs per second on 1 worker: {ratio:.1f}x   "
              f"{_verdict(ratio >= AIMS['study_over_baseline'])} "
              f"(>= {AIMS['study_over_baseline']:g}x); by the fastest run: {fastest:.1f}x; by "
              f"the workers' CPU per run: {cpu:.1f}x")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-final", type=float, default=10.0, help="simulated s of the loops")
    ap.add_argument("--repeat", type=int, default=5, help="runs per loop and engine (median)")
    ap.add_argument("--runs", type=int, default=1000, help="runs of the short-run study")
    ap.add_argument("--run-stop", type=float, default=0.2, help="simulated s per study run")
    ap.add_argument("--study-repeat", type=int, default=5,
                    help="times the study runs on 1 and on 2 workers, alternated (median)")
    ap.add_argument("--baseline", default=BASELINE, help="git revision of 'today' ('' skips)")
    ap.add_argument("--baseline-runs", type=int, default=200, help="runs of the baseline study")
    ap.add_argument("--studies-only", action="store_true", help="only section 5")
    ap.add_argument("--light", action="store_true", help="light pythonfmu builds (faster)")
    ap.add_argument("--json", type=Path, help="also write the figures here")
    args = ap.parse_args(argv)
    load = os.getloadavg()[0]
    print(f"master engines (issue 22), {time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}, "
          f"load {load:.2f}", flush=True)
    fig: dict = {"load_start": load, "args": {k: str(v) for k, v in vars(args).items()}}
    with tempfile.TemporaryDirectory(prefix="npc_master_bench_") as tmp:
        tmp = Path(tmp)
        built = build(tmp, args.light, args.studies_only)
        if not args.studies_only:
            parts_1_to_4(args, tmp, built, fig)
        if args.runs > 0 and args.study_repeat > 0:
            studies(args, tmp, built, fig)
    fig["load_end"] = os.getloadavg()[0]
    print(f"load at the end {fig['load_end']:.2f}")
    if args.json:
        args.json.write_text(json.dumps(fig, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
