"""The cost of the out-of-process mode: ArmController in this process and in a child.

Usage::

    python benchmarks/fmu_oop.py [--n 20000] [--rounds 5] [--json OUT]

Builds ArmController with the real build (self-contained), then, in one process,
instantiates it twice: once on this interpreter (in process, the mode of a host whose
Python the FMU can join) and once with ``TAYLOR_NPC_FMU_PROCESS=child`` (out of process:
the FMU's own Python in a child, the mode of every other host). It times, one cycle at a
time with ``time.perf_counter_ns``:

* the cycle of ``benchmarks/fmu_step.py``: ``setReal`` of the 10 inputs, ``doStep(t, Ts)``,
  ``getReal(tau1, tau2)``, observer on, inputs replayed from the core's closed loop;
* one ``getReal`` of one output alone: the cost of a call, as near to the bare round
  trip as FMI allows.

The two modes alternate in ``--rounds`` blocks, so that a change of the machine's load
falls on both. Medians over all timed samples, the ratio out/in and the difference per
FMI call (a cycle is three calls). The outputs of both modes are compared (they are the
same bits). No assertion: this is a measurement (docs/fmus.md quotes it).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import build_fmu  # noqa: E402
from fmu_step import ARM_INPUTS, Slave, arm_inputs  # noqa: E402

CHILD = "TAYLOR_NPC_FMU_PROCESS"


def cycles(slave: Slave, rows, k0: int, n: int, Ts: float) -> list[int]:
    """Nanoseconds of each (setReal, doStep, getReal) cycle from sample k0 on."""
    s = slave.slave
    set_real, do_step, get_real = s.setReal, s.doStep, s.getReal
    vin, vout, clock = slave.refs(ARM_INPUTS), slave.refs(["tau1", "tau2"]), time.perf_counter_ns
    samples = []
    for k in range(k0, k0 + n):
        row = rows[k % len(rows)]
        t0 = clock()
        set_real(vin, row)
        do_step(k * Ts, Ts)
        get_real(vout)
        samples.append(clock() - t0)
    return samples


def single_gets(slave: Slave, n: int) -> list[int]:
    get_real, vr, clock = slave.slave.getReal, slave.refs(["tau1"]), time.perf_counter_ns
    samples = []
    for _ in range(n):
        t0 = clock()
        get_real(vr)
        samples.append(clock() - t0)
    return samples


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=20000, help="timed cycles per mode")
    parser.add_argument("--rounds", type=int, default=5, help="alternating blocks per mode")
    parser.add_argument("--json", type=Path, help="also write the figures as JSON here")
    args = parser.parse_args(argv)

    rows, Ts, _ = arm_inputs()
    per_round = max(1, args.n // args.rounds)
    with tempfile.TemporaryDirectory(prefix="npc_bench_oop_") as tmp:
        (fmu,) = build_fmu.build_all(Path(tmp), ["ArmController"])
        os.environ.pop(CHILD, None)
        inside = Slave(fmu, {"observer": True})
        os.environ[CHILD] = "child"  # read at fmi2Instantiate only
        outside = Slave(fmu, {"observer": True})
        del os.environ[CHILD]
        gets = {"in": [], "out": []}
        outputs = {}
        warmup = 200
        for mode, slave in (("in", inside), ("out", outside)):
            cycles(slave, rows, 0, warmup, Ts)  # not counted
            single_gets(slave, warmup)
        timed = {"in": [], "out": []}
        for r in range(args.rounds):
            k0 = warmup + r * per_round  # each round goes on with the same run
            for mode, slave in (("in", inside), ("out", outside)):
                timed[mode] += cycles(slave, rows, k0, per_round, Ts)
                gets[mode] += single_gets(slave, per_round)
        for mode, slave in (("in", inside), ("out", outside)):
            outputs[mode] = slave.slave.getReal(slave.refs(["tau1", "tau2", "e1_1"]))
        inside.free()
        outside.free()

    med = {m: statistics.median(timed[m]) / 1000.0 for m in timed}
    get = {m: statistics.median(gets[m]) / 1000.0 for m in gets}
    best = {m: min(timed[m]) / 1000.0 for m in timed}
    figures = {"n": per_round * args.rounds, "rounds": args.rounds, "Ts": Ts,
               "cycle_in_us": med["in"], "cycle_out_us": med["out"],
               "cycle_ratio": med["out"] / med["in"],
               "per_call_overhead_us": (med["out"] - med["in"]) / 3,
               "get_in_us": get["in"], "get_out_us": get["out"],
               "get_overhead_us": get["out"] - get["in"],
               "cycle_best_in_us": best["in"], "cycle_best_out_us": best["out"],
               "same_outputs": outputs["in"] == outputs["out"],
               "load_average": os.getloadavg()[0]}
    print(f"ArmController (observer on), fmpy in this process (Python "
          f"{sys.version.split()[0]}), medians of {figures['n']} samples per mode in "
          f"{args.rounds} alternating rounds, load average {figures['load_average']:.1f}")
    print(f"  setReal(10) + doStep + getReal(2), in process     {med['in']:8.2f} us")
    print(f"  the same, out of process (child)                  {med['out']:8.2f} us  "
          f"{figures['cycle_ratio']:5.2f}x  (+{figures['per_call_overhead_us']:.2f} us per call)")
    print(f"  getReal(1) alone, in process / out of process     {get['in']:8.2f} us / "
          f"{get['out']:.2f} us  (+{figures['get_overhead_us']:.2f} us per call)")
    print(f"  fastest cycle, in / out                           {best['in']:8.2f} us / "
          f"{best['out']:.2f} us")
    print(f"  outputs of both modes identical: {figures['same_outputs']}")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
