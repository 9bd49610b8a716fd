"""The co-simulation master on the paper's arm loop: wall time, real-time factor, where it goes.

Usage::

    python benchmarks/cosim.py [--repeat 3] [--t-final 10]

Runs ``studies/systems/arm.yaml`` (reference, ArmController with the observer, TwoLinkArm;
the parameters of preset ``arm-nominal-tight``) for ``--t-final`` s of simulated time at
its 1 ms communication step with :func:`taylor_npc.cosim.master.run_system`, and, in the same
process, the core's own closed-loop simulator on the same scenario
(``simulate(presets.get("arm-nominal-tight").with_(t_final=...))``).  Prints medians over
``--repeat`` runs of: the wall time, the real-time factor, the ratio master / core, and
the breakdown of the master's wall time into the FMUs' ``fmi2DoStep`` (``info["do_step_s"]``),
the FMU get/set calls (``info["fmi_io_s"]``; both measured with ``timing=True``) and the
rest: the master's own loop per step plus the fixed cost of loading, instantiating and
initialising the FMUs (measured separately by a run to t = 1 ms).  The controller's
outputs have direct feedthrough and are evaluated lazily, inside its ``fmi2GetReal``:
the get/set share therefore holds the law (11) and the observer, its doStep share only
the commit of the sample.  Last, the same system exported with ``export-ssp`` is run by
libcosim (in a subprocess; no observer) for the same simulated time, for comparison.
No assertion.

The FMUs are those of ``build/fmus``; if that folder is absent they are built with
``build_fmu.py`` into a temporary directory first.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from taylor_npc import presets  # noqa: E402
from taylor_npc.cosim.master import run_system  # noqa: E402
from taylor_npc.control.simulate import simulate  # noqa: E402
from taylor_npc.cosim.system import load_system  # noqa: E402

SYSTEM = ROOT / "studies" / "systems" / "arm.yaml"
FMUS = ("ArmReference", "ArmController", "TwoLinkArm")


def ensure_fmus(tmp: str) -> str:
    """Where the FMUs are: ``build/fmus`` if complete, else a fresh build into ``tmp``."""
    built = ROOT / "build" / "fmus"
    if all((built / f"{n}.fmu").is_file() for n in FMUS):
        return str(built)
    import build_fmu

    print(f"building the FMUs into {tmp} (build/fmus is absent)")
    build_fmu.build_all(Path(tmp))
    os.environ["TAYLOR_NPC_FMU_DIR"] = tmp
    return tmp


def libcosim_child(ssp: str, step: float, stop: float) -> None:
    """Subprocess: libcosim runs ``ssp`` to ``stop``; prints its wall time in s."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.WARNING)
    execution = CosimExecution.from_ssp_file(ssp, step_size=round(step * 1e9))
    t0 = time.perf_counter()
    ok = execution.simulate_until(round(stop * 1e9))
    wall = time.perf_counter() - t0
    print(wall if ok else "failed", flush=True)
    os._exit(0)  # skip pythonfmu 0.7.0's exit-time double release (tests/libcosim_runner.py)


def libcosim_wall(spec, stop: float, tmp: str) -> float | None:
    import subprocess

    from taylor_npc.cosim.ssp import export_ssp

    ssp = export_ssp(spec, Path(tmp) / "arm.ssp")
    proc = subprocess.run([sys.executable, __file__, "--libcosim-child", str(ssp), repr(spec.step), repr(stop)],
                          capture_output=True, text=True)
    try:
        return float(proc.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        print(f"  libcosim run failed (exit {proc.returncode}): {proc.stderr.strip()[-300:]}")
        return None


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--t-final", type=float, default=10.0)
    ap.add_argument("--libcosim-child", nargs=3, metavar=("SSP", "STEP", "STOP"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.libcosim_child:
        ssp, step, stop = args.libcosim_child
        libcosim_child(ssp, float(step), float(stop))
        return
    with tempfile.TemporaryDirectory(prefix="taylor-npc-bench-") as tmp:
        where = ensure_fmus(tmp)
        spec = load_system(SYSTEM)
        scenario = presets.get("arm-nominal-tight").with_(t_final=args.t_final)
        run_system(spec, stop=0.01)  # warm-up: unzip the FMUs, import the core in the interpreter
        fixed = statistics.median(run_system(spec, stop=spec.step).info["wall_s"] for _ in range(3))
        rows, core = [], []
        for _ in range(args.repeat):
            res = run_system(spec, stop=args.t_final, timing=True)  # the shares below
            if res.error is not None:
                raise SystemExit(f"co-simulation failed: {res.error}")
            info = res.info
            do_step = sum(info["do_step_s"].values())
            rows.append((info["wall_s"], do_step, info["fmi_io_s"], dict(info["do_step_s"])))
            t0 = time.perf_counter()
            simulate(scenario)
            core.append(time.perf_counter() - t0)
        lc = [libcosim_wall(spec, args.t_final, tmp) for _ in range(args.repeat)]
    wall = statistics.median(r[0] for r in rows)
    do_step = statistics.median(r[1] / r[0] for r in rows)
    io = statistics.median(r[2] / r[0] for r in rows)
    per_fmu = {n: statistics.median(r[3][n] / r[0] for r in rows) for n in rows[0][3]}
    core_wall = statistics.median(core)
    n = round(args.t_final / spec.step)
    print(f"co-simulation, arm loop ({', '.join(FMUS)}; FMUs from {where}), {args.t_final:g} s "
          f"at {spec.step * 1e3:g} ms, median of {args.repeat}")
    print(f"  master wall time            {wall:8.3f} s   {wall / n * 1e6:7.1f} us per step   "
          f"real-time factor {args.t_final / wall:6.1f}x")
    print(f"  core simulator, same run    {core_wall:8.3f} s   {core_wall / n * 1e6:7.1f} us per step   "
          f"real-time factor {args.t_final / core_wall:6.1f}x")
    print(f"  ratio master / core         {wall / core_wall:8.2f}")
    if None not in lc:
        lc_wall = statistics.median(lc)
        print(f"  libcosim, exported SSP      {lc_wall:8.3f} s   {lc_wall / n * 1e6:7.1f} us per step   "
              f"real-time factor {args.t_final / lc_wall:6.1f}x   (its Jacobi exchange; no observer)")
    print("  share of the master's wall time:")
    print(f"    FMU doSteps               {do_step:8.1%}   ("
          + ", ".join(f"{k} {v:.1%}" for k, v in per_fmu.items()) + ")")
    print(f"    FMU get/set (exchange)    {io:8.1%}   (includes the controller's law: feedthrough, "
          "evaluated in fmi2GetReal)")
    rest = 1.0 - do_step - io
    print(f"    master's own Python       {rest:8.1%}   (of which loading and initialising the "
          f"FMUs, {fixed:.3f} s: {fixed / wall:.1%})")


if __name__ == "__main__":
    main()
