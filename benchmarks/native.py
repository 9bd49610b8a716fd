"""The native twins' speed (issue 14): law, FMU cycle, fmpy master, libcosim, NMPC ratio.

Usage::

    python benchmarks/native.py [--t-final 10] [--repeat 3] [--n 20000] [--json OUT]

Everything is built first, into a temporary directory, by the real builds: the native
FMUs (``taylor_npc.fmi.native.build_native``), the trivial pythonfmu FMU
``benchmarks/FloorSlave.py`` and the trivial native FMU ``benchmarks/floor/Floor.c``.
Then, in this one run, each figure beside the baseline it is compared with:

1. **law (11) in C** (:func:`law`): the model file's ``torque()``, the function the native
   ``ArmController`` evaluates, timed in C (``benchmarks/native/law_timing.c``) over the
   1000 recorded inputs of ``benchmarks/peers.py`` (closed loop ``arm-nominal-tight``);
   the Python law on plain floats (``law.torque``) over the same inputs. Aim: <= 50 ns.
2. **FMU cycle through fmpy** (:func:`fmu_cycle`): setReal(10 inputs) + doStep +
   getReal(tau1, tau2) of the native ``ArmController`` (observer on), against the
   trivial pythonfmu floor (``benchmarks/fmu_step.py``'s cycle). Aim: <= 0.5x the floor.
3. **fmpy master** (:func:`master`): ``studies/systems/arm.yaml`` on the native FMUs
   (``$TAYLOR_NPC_FMU_DIR``) for ``--t-final`` s, with the master's own share, and the
   same loop of three trivial native FMUs. Aim: >= 50x real time.
4. **libcosim** (:func:`libcosim`): the same two loops exported with ``export-ssp`` and
   run by libcosimpy in a subprocess. Aim: the arm loop within 1.5x of the floor loop.
5. **NMPC** (:func:`nmpc`): the cheapest of the NMPC peers per step (``benchmarks/
   peers.py``'s measurement) over law (11) in C. Aim: >= 10,000x.

Medians throughout; ratios are within this run. No assertion: aims are printed with the
measured figure and whether it is met.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from array import array
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
for path in (str(HERE), str(ROOT), str(HERE / "floor")):
    if path not in sys.path:
        sys.path.insert(0, path)

AIMS = {"law_ns": 50.0, "cycle_over_floor": 0.5, "master_rt": 50.0, "libcosim_over_floor": 1.5,
        "nmpc_over_law": 10_000.0}
SYSTEM = ROOT / "studies" / "systems" / "arm.yaml"


def _verdict(met: bool) -> str:
    return "aim met" if met else "AIM NOT MET"


# --------------------------------------------------------------------------- builds
def build_all(tmp: Path) -> dict:
    """Native FMUs (linux64), the pythonfmu floor and the native floor, in ``tmp``."""
    import build_fmu
    from floor_fmu import build_floor

    from taylor_npc.fmi.native import build_native

    native = {p.stem: p for p in build_native(dest=tmp / "native", platforms=("linux64",))}
    # as benchmarks/fmu_step.py builds it: the product's default (self-contained) build
    floor_py = build_fmu.build_fmu(HERE / "FloorSlave.py", tmp / "floor_py")
    floor_c = build_floor(tmp / "floor_c")
    return {"native": native, "floor_py": floor_py, "floor_c": floor_c,
            "native_dir": tmp / "native"}


# ------------------------------------------------------------------------------ law
def law(tmp: Path, passes: int = 51) -> dict:
    """Law (11) in C and in Python floats over the same recorded closed-loop inputs."""
    from peers import closed_form_us, recorded_inputs

    from taylor_npc.control import presets
    from taylor_npc.fmi import native

    sc = presets.get("arm-nominal-tight")
    inputs = recorded_inputs(sc)
    python_us, _ = closed_form_us(sc.law().torque, inputs)
    work = tmp / "law"
    sources = work / "sources"
    native.stage_sources("ArmController", sources, native.model_description("ArmController"))
    exe = work / "law_timing"
    cc = subprocess.run(["gcc", *native.CFLAGS, f"-I{sources}",
                         str(HERE / "native" / "law_timing.c"), str(sources / "fmi2.c"),
                         str(sources / "npc_slave.c"), str(sources / "npc_core.c"), "-o",
                         str(exe), "-lm"],
                        capture_output=True, text=True)  # the native build's own flags
    if cc.returncode != 0:
        raise SystemExit(f"benchmarks/native/law_timing.c does not compile:\n{cc.stderr}")
    rows = array("d")
    for x, qr, qdr, qddr in inputs:
        rows.extend([*x, *qr, *qdr, *qddr])
    (work / "inputs.bin").write_bytes(rows.tobytes())
    r_weight = sc.R[0] if hasattr(sc.R, "__len__") else sc.R
    proc = subprocess.run([str(exe), str(work / "inputs.bin"), str(len(inputs)), str(passes),
                           repr(float(r_weight)), str(work / "tau.bin")],
                          capture_output=True, text=True, check=True)
    per_pass = [float(line.split()[1]) for line in proc.stdout.splitlines()
                if line.startswith("PASS ")]
    taus = array("d")
    taus.frombytes((work / "tau.bin").read_bytes())
    worst = 0.0
    torque = sc.law().torque
    for i, (x, qr, qdr, qddr) in enumerate(inputs):
        ref = torque(x, qr, qdr, qddr, None)
        for j in range(2):
            worst = max(worst, abs(taus[2 * i + j] - ref[j]) / max(1.0, abs(ref[j])))
    c_ns = statistics.median(per_pass)
    return {"c_ns": c_ns, "c_ns_min": min(per_pass), "python_us": python_us,
            "ratio": python_us * 1e3 / c_ns, "samples": len(inputs), "passes": passes,
            "max_rel_diff_to_python": worst}


# ---------------------------------------------------------------------------- cycle
def fmu_cycle(built: dict, n: int) -> dict:
    """fmpy set+doStep+get: native ArmController against the trivial floors."""
    from fmu_step import ARM_INPUTS, Slave, median_us, time_cycles

    from taylor_npc.control import presets
    from taylor_npc.control.simulate import simulate_arm

    scenario = presets.get("arm-nominal-printed")
    res = simulate_arm(scenario)
    rows = [list(q) + list(qd) + list(r) + list(rd) + list(rdd) for q, qd, r, rd, rdd in zip(
        res["q"], res["q_dot"], res["q_ref"], res["q_dot_ref"], res["q_ddot_ref"])]
    Ts = scenario.Ts
    out = {}
    for key, fmu, ins, outs, data in (
            ("floor_py_us", built["floor_py"], ["u"], ["y"], [[0.5]]),
            ("floor_c_us", built["floor_c"], ["u1"], ["y1"], [[0.5]]),
            ("arm_native_us", built["native"]["ArmController"], ARM_INPUTS, ["tau1", "tau2"],
             rows)):
        slave = Slave(fmu)
        out[key] = median_us(time_cycles(slave, ins, outs, data, Ts, n))
        slave.free()
    out["ratio"] = out["arm_native_us"] / out["floor_py_us"]
    out["n"] = n
    out["rows"] = rows
    return out


def c_cycle(built: dict, tmp: Path, rows: list, passes: int = 21, n: int = 1000) -> dict:
    """The same cycle called from C (``benchmarks/native/cycle_timing.c``, dlopen): what a
    C master on a real-time target pays per sample, native ArmController and Floor."""
    import zipfile

    from fmpy import read_model_description

    work = tmp / "c_cycle"
    work.mkdir(parents=True, exist_ok=True)
    exe = work / "cycle_timing"
    subprocess.run(["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror",
                    f"-I{ROOT / 'native' / 'include'}", str(HERE / "native" / "cycle_timing.c"),
                    "-o", str(exe), "-ldl"], check=True)
    from fmu_step import ARM_INPUTS

    out = {}
    for key, fmu, ins, outs, table in (
            ("floor_c_ns", built["floor_c"], ["u1"], ["y1"], [[0.5]]),
            ("arm_native_ns", built["native"]["ArmController"], ARM_INPUTS,
             ["tau1", "tau2"], rows)):
        md = read_model_description(str(fmu))
        vr = {v.name: v.valueReference for v in md.modelVariables}
        ident = md.coSimulation.modelIdentifier
        with zipfile.ZipFile(fmu) as zf:
            lib = zf.extract(f"binaries/linux64/{ident}.so", work / key)
        data = array("d")
        for row_values in table:
            data.extend(row_values)
        (work / f"{key}.bin").write_bytes(data.tobytes())
        proc = subprocess.run(
            [str(exe), lib, md.guid, str(work / f"{key}.bin"), str(len(table)), str(len(ins)),
             *(str(vr[v]) for v in ins), str(len(outs)), *(str(vr[v]) for v in outs),
             str(n), str(passes)], capture_output=True, text=True, check=True)
        out[key] = statistics.median(float(line.split()[1]) for line in proc.stdout.splitlines()
                                     if line.startswith("PASS "))
    return out


# --------------------------------------------------------------------------- loops
def floor_system(tmp: Path, floor_fmu: Path) -> Path:
    """The arm loop's wiring on three trivial native FMUs: 12 connections, 1 ms."""
    lines = ["system: floor", "description: three trivial native FMUs wired as the arm loop",
             f"fmu_dir: {floor_fmu.parent}", "experiment: {start: 0.0, stop: 3.0, step: 0.001}",
             "components:", "  reference: {fmu: Floor.fmu}", "  controller: {fmu: Floor.fmu}",
             "  plant: {fmu: Floor.fmu}", "connections:"]
    lines += [f"  - plant.y{i} -> controller.u{i}" for i in range(1, 5)]
    lines += [f"  - reference.y{i} -> controller.u{i + 4}" for i in range(1, 7)]
    lines += [f"  - controller.y{i} -> plant.u{i}" for i in range(1, 3)]
    path = tmp / "floor.yaml"
    path.write_text("\n".join(lines) + "\n")
    return path


def _load(system: Path, fmu_dir: Path | None):
    from taylor_npc.cosim.system import load_system

    old = os.environ.get("TAYLOR_NPC_FMU_DIR")
    try:
        if fmu_dir is not None:
            os.environ["TAYLOR_NPC_FMU_DIR"] = str(fmu_dir)
        return load_system(system)
    finally:
        if old is None:
            os.environ.pop("TAYLOR_NPC_FMU_DIR", None)
        else:
            os.environ["TAYLOR_NPC_FMU_DIR"] = old


def master(built: dict, tmp: Path, t_final: float, repeat: int) -> dict:
    """The fmpy master on the native arm loop and on the floor loop, with its shares.

    The two loops run alternately, ``repeat`` times each, so that a change of the
    machine's load during the run weighs on both alike.
    """
    from taylor_npc.cosim.master import run_system

    specs = {"arm": _load(SYSTEM, built["native_dir"]),
             "floor": _load(floor_system(tmp, built["floor_c"]), None)}
    fixed, rows = {}, {key: [] for key in specs}
    for key, spec in specs.items():
        run_system(spec, stop=0.01)  # warm-up: extract the FMUs
        fixed[key] = statistics.median(run_system(spec, stop=spec.step).info["wall_s"]
                                       for _ in range(3))
    for _ in range(repeat):
        for key, spec in specs.items():
            res = run_system(spec, stop=t_final, timing=True)  # the shares below
            if res.error is not None:
                raise SystemExit(f"co-simulation of {key} failed: {res.error}")
            info = res.info
            rows[key].append((info["wall_s"], sum(info["do_step_s"].values()),
                              info["fmi_io_s"]))
    out = {"t_final": t_final}
    for key, spec in specs.items():
        wall = statistics.median(r[0] for r in rows[key])
        do_step = statistics.median(r[1] / r[0] for r in rows[key])
        io = statistics.median(r[2] / r[0] for r in rows[key])
        n = round(t_final / spec.step)
        out[key] = {"fmus": sorted({c.fmu.name for c in spec.components.values()}),
                    "wall_s": wall, "step_us": wall / n * 1e6, "rt": t_final / wall,
                    "do_step_share": do_step, "fmi_io_share": io,
                    "master_share": 1.0 - do_step - io, "fixed_s": fixed[key], "spec": spec}
    return out


def libcosim(loops: dict, tmp: Path, t_final: float, repeat: int) -> dict | None:
    """libcosim (libcosimpy, subprocess) on the exported SSPs of the two loops, run
    alternately ``repeat`` times each."""
    if importlib.util.find_spec("libcosimpy") is None:
        return None
    from taylor_npc.cosim.ssp import export_ssp

    keys = ("arm", "floor")
    ssps = {key: export_ssp(loops[key]["spec"], tmp / f"{key}.ssp") for key in keys}
    walls = {key: [] for key in keys}
    for _ in range(repeat):
        for key in keys:
            step = loops[key]["spec"].step
            proc = subprocess.run([sys.executable, str(HERE / "cosim.py"), "--libcosim-child",
                                   str(ssps[key]), repr(step), repr(t_final)],
                                  capture_output=True, text=True)
            try:
                walls[key].append(float(proc.stdout.strip().splitlines()[-1]))
            except (ValueError, IndexError):
                print(f"  libcosim run of {key} failed (exit {proc.returncode}): "
                      f"{proc.stderr.strip()[-300:]}")
                return None
    out = {}
    for key in keys:
        wall = statistics.median(walls[key])
        n = round(t_final / loops[key]["spec"].step)
        out[key] = {"wall_s": wall, "step_us": wall / n * 1e6, "rt": t_final / wall,
                    "walls": walls[key]}
    out["ratio"] = out["arm"]["step_us"] / out["floor"]["step_us"]
    return out


def nmpc() -> dict | None:
    """Per-step cost of each NMPC peer (benchmarks/peers.py), over the same inputs."""
    if importlib.util.find_spec("casadi") is None:
        return None
    from peers import nmpc_us, recorded_inputs

    from taylor_npc.control import presets
    from taylor_npc.peers.nmpc import ArmNmpc

    sc = presets.get("arm-nominal-tight")
    inputs = recorded_inputs(sc)
    return {solver: nmpc_us(ArmNmpc(sc.model, sc.h, sc.Q1, sc.Q2, sc.R, solver=solver),
                            inputs)[0]
            for solver in ("ipopt", "sqp", "rti")}


# ----------------------------------------------------------------------------- main
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-final", type=float, default=10.0, help="simulated time of the loops")
    ap.add_argument("--repeat", type=int, default=5, help="runs per loop (median)")
    ap.add_argument("--n", type=int, default=20000, help="timed fmpy cycles per FMU")
    ap.add_argument("--json", type=Path, help="also write the figures here")
    args = ap.parse_args(argv)
    load = os.getloadavg()[0]
    print(f"native twins (issue 14), {time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}, "
          f"load {load:.2f}")
    figures = {"load_start": load}
    with tempfile.TemporaryDirectory(prefix="npc_native_bench_") as tmp:
        tmp = Path(tmp)
        built = build_all(tmp)

        f = figures["law"] = law(tmp)
        print(f"1. law (11), {f['samples']} recorded closed-loop inputs, median of "
              f"{f['passes']} passes (C) / 15 passes (Python)")
        print(f"   C, native ArmController's torque()   {f['c_ns']:8.1f} ns  (min "
              f"{f['c_ns_min']:.1f} ns)   {_verdict(f['c_ns'] <= AIMS['law_ns'])} "
              f"(<= {AIMS['law_ns']:g} ns)")
        print(f"   Python, plain floats (law.torque)    {f['python_us'] * 1e3:8.1f} ns  "
              f"ratio Python / C {f['ratio']:.0f}x")
        print(f"   C against Python: max relative difference of tau {f['max_rel_diff_to_python']:.2g}")

        f = figures["cycle"] = fmu_cycle(built, args.n)
        f.update(c_cycle(built, tmp, f.pop("rows")))
        print(f"2. fmpy cycle setReal + doStep + getReal, median of {f['n']} cycles, Ts = 1 ms")
        print(f"   trivial pythonfmu floor (1 in, 1 out)   {f['floor_py_us']:8.2f} us   1.00x")
        print(f"   trivial native floor (1 in, 1 out)      {f['floor_c_us']:8.2f} us   "
              f"{f['floor_c_us'] / f['floor_py_us']:.2f}x")
        print(f"   native ArmController (10 in, 2 out)     {f['arm_native_us']:8.2f} us   "
              f"{f['ratio']:.2f}x   {_verdict(f['ratio'] <= AIMS['cycle_over_floor'])} "
              f"(<= {AIMS['cycle_over_floor']:g}x the pythonfmu floor)")
        print(f"   the same cycle from C (dlopen, no fmpy): native Floor {f['floor_c_ns']:.0f} ns, "
              f"native ArmController {f['arm_native_ns']:.0f} ns")

        f = master(built, tmp, args.t_final, args.repeat)
        print(f"3. fmpy master (taylor_npc.cosim.master.run_system), {args.t_final:g} s at 1 ms, median "
              f"of {args.repeat}")
        for key, label in (("arm", "native arm loop " + ", ".join(f["arm"]["fmus"])),
                           ("floor", "floor loop, 3 x Floor.fmu")):
            r = f[key]
            print(f"   {label}")
            print(f"     wall {r['wall_s']:.3f} s, {r['step_us']:.1f} us per step, real-time "
                  f"factor {r['rt']:.1f}x" + (f"   {_verdict(r['rt'] >= AIMS['master_rt'])} "
                                             f"(>= {AIMS['master_rt']:g}x)" if key == "arm" else ""))
            print(f"     shares: FMU doSteps {r['do_step_share']:.1%}, FMU get/set "
                  f"{r['fmi_io_share']:.1%}, master's own Python {r['master_share']:.1%} "
                  f"(of which loading and initialising the FMUs {r['fixed_s']:.3f} s: "
                  f"{r['fixed_s'] / r['wall_s']:.1%})")
        figures["master"] = {k: ({kk: vv for kk, vv in v.items() if kk != "spec"}
                                 if isinstance(v, dict) else v) for k, v in f.items()}

        lc = libcosim(f, tmp, args.t_final, args.repeat)
        figures["libcosim"] = lc
        if lc is None:
            print("4. libcosim: not measured (libcosimpy missing or its run failed)")
        else:
            print(f"4. libcosim (libcosimpy, exported SSP), {args.t_final:g} s at 1 ms, median "
                  f"of {args.repeat}")
            print(f"   native arm loop   {lc['arm']['step_us']:8.1f} us per step, real-time "
                  f"factor {lc['arm']['rt']:.1f}x")
            print(f"   floor loop        {lc['floor']['step_us']:8.1f} us per step, real-time "
                  f"factor {lc['floor']['rt']:.1f}x")
            print(f"   ratio arm / floor {lc['ratio']:8.2f}x   "
                  f"{_verdict(lc['ratio'] <= AIMS['libcosim_over_floor'])} "
                  f"(<= {AIMS['libcosim_over_floor']:g}x)")

        nm = figures["nmpc_us"] = nmpc()
        if nm is None:
            print("5. NMPC: not measured (pip install taylor-npc[peers])")
        else:
            cheapest = min(nm, key=nm.get)
            ratio = nm[cheapest] * 1e3 / figures["law"]["c_ns"]
            figures["nmpc_over_law"] = ratio
            print("5. per-step cost, NMPC peers (CasADi called from Python) / law (11) in C")
            for solver, us in nm.items():
                print(f"   NMPC {solver:5s} {us:8.0f} us   {us * 1e3 / figures['law']['c_ns']:9.0f}x")
            print(f"   cheapest ({cheapest}) / law (11) in C: {ratio:.0f}x   "
                  f"{_verdict(ratio >= AIMS['nmpc_over_law'])} (>= {AIMS['nmpc_over_law']:,.0f}x)")
    figures["load_end"] = os.getloadavg()[0]
    print(f"load at the end {figures['load_end']:.2f}")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
