"""Time one FMU doStep through fmpy: set inputs, doStep, get outputs.

Usage::

    python benchmarks/fmu_step.py [--n 20000] [--json OUT]

Builds, in a temporary directory and with the real build (``build_fmu.py``), the trivial
pythonfmu FMU ``benchmarks/FloorSlave.py`` (``y = u``) and the product's ArmController
and TwoLinkArm, then measures in the same process, one cycle at a time with
``time.perf_counter_ns``:

* floor: ``setReal(u)``, ``doStep``, ``getReal(y)``;
* ArmController (observer on, and off): ``setReal`` of its 10 inputs, ``doStep(t, Ts)``,
  ``getReal(tau1, tau2)``;
* TwoLinkArm: ``setReal(tau1, tau2)``, ``doStep(t, Ts)``, ``getReal`` of q and q_dot,
  with its integrator settings (``rtol``, ``atol``) and the mean number of accepted
  Dormand-Prince steps per doStep.

The inputs are replayed from the core's own closed loop (preset ``arm-nominal-printed``,
observer on), so every FMU sees realistic values. Medians over ``--n`` cycles after
a warm-up; the ratio to the floor is printed. No assertion: this is a measurement.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import build_fmu  # noqa: E402
from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402

from taylor_npc import presets  # noqa: E402
from taylor_npc.control.simulate import simulate_arm  # noqa: E402

ARM_INPUTS = ("q1", "q2", "q_dot1", "q_dot2", "q_ref1", "q_ref2", "q_dot_ref1", "q_dot_ref2",
              "q_ddot_ref1", "q_ddot_ref2")


class Slave:
    """An instantiated, initialised fmpy slave with name lookup."""

    def __init__(self, fmu: Path, parameters: dict | None = None):
        md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.types = {v.name: v.type for v in md.modelVariables}
        self.slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                               modelIdentifier=md.coSimulation.modelIdentifier,
                               instanceName=fmu.stem)
        self.slave.instantiate()
        self.slave.setupExperiment(startTime=0.0)
        self.slave.enterInitializationMode()
        for name, value in (parameters or {}).items():
            if self.types[name] == "Boolean":
                self.slave.setBoolean([self.vr[name]], [bool(value)])
            else:
                self.slave.setReal([self.vr[name]], [float(value)])
        self.slave.exitInitializationMode()

    def refs(self, names) -> list[int]:
        return [self.vr[n] for n in names]

    def free(self) -> None:
        self.slave.terminate()
        self.slave.freeInstance()


def time_cycles(slave: Slave, in_names, out_names, rows, dt: float, n: int,
                warmup: int = 200, read_before_step: bool = False) -> list[int]:
    """Nanoseconds of each (setReal, doStep, getReal) cycle; ``rows`` are input values.

    ``read_before_step``: (setReal, getReal, doStep) instead, the order of a master that
    honours direct feedthrough (it reads the controller's output at t_k after setting
    its inputs at t_k, then steps).
    """
    s = slave.slave
    vin, vout = slave.refs(in_names), slave.refs(out_names)
    set_real, do_step, get_real = s.setReal, s.doStep, s.getReal
    clock = time.perf_counter_ns
    samples = []
    for k in range(warmup + n):
        row = rows[k % len(rows)]
        t = k * dt
        if read_before_step:
            t0 = clock()
            set_real(vin, row)
            get_real(vout)
            do_step(t, dt)
            t1 = clock()
        else:
            t0 = clock()
            set_real(vin, row)
            do_step(t, dt)
            get_real(vout)
            t1 = clock()
        if k >= warmup:
            samples.append(t1 - t0)
    return samples


def arm_inputs():
    """(rows, Ts): ArmController's inputs at every sample of the core's closed loop
    (preset ``arm-nominal-printed``, observer on), in :data:`ARM_INPUTS` order; and the
    simulation's result."""
    scenario = presets.get("arm-nominal-printed")
    result = simulate_arm(scenario)
    rows = [list(q) + list(qd) + list(r) + list(rd) + list(rdd) for q, qd, r, rd, rdd in zip(
        result["q"], result["q_dot"], result["q_ref"], result["q_dot_ref"], result["q_ddot_ref"])]
    return rows, scenario.Ts, result


def median_us(samples) -> float:
    return statistics.median(samples) / 1000.0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=20000, help="timed cycles per FMU")
    parser.add_argument("--json", type=Path, help="also write the figures as JSON here")
    args = parser.parse_args(argv)

    arm_rows, Ts, result = arm_inputs()
    tau_rows = [list(tau) for tau in result["tau"]]

    with tempfile.TemporaryDirectory(prefix="npc_bench_") as tmp:
        tmp = Path(tmp)
        floor_fmu = build_fmu.build_fmu(ROOT / "benchmarks" / "FloorSlave.py", tmp)
        arm_ctl_fmu, plant_fmu = build_fmu.build_all(tmp, ["ArmController", "TwoLinkArm"])

        figures = {"n": args.n, "Ts": Ts}
        floor = Slave(floor_fmu)
        floor_us = median_us(time_cycles(floor, ["u"], ["y"], [[0.5]], Ts, args.n))
        floor.free()
        figures["floor_us"] = floor_us

        for label, observer, read_first in (
                ("arm_controller_observer_us", True, False),
                ("arm_controller_measured_us", False, False),
                ("arm_controller_observer_read_first_us", True, True)):
            ctl = Slave(arm_ctl_fmu, {"observer": observer})
            figures[label] = median_us(time_cycles(ctl, ARM_INPUTS, ["tau1", "tau2"],
                                                   arm_rows, Ts, args.n,
                                                   read_before_step=read_first))
            ctl.free()

        plant = Slave(plant_fmu)
        n_plant = min(args.n, len(tau_rows) - 1)
        samples = time_cycles(plant, ["tau1", "tau2"], ["q1", "q2", "q_dot1", "q_dot2"],
                              tau_rows, Ts, n_plant, warmup=0)
        steps = plant.slave.getReal(plant.refs(["n_steps"]))[0]
        rtol, atol = plant.slave.getReal(plant.refs(["rtol", "atol"]))
        plant.free()
        figures.update(plant_us=median_us(samples), plant_steps_per_doStep=steps / n_plant,
                       plant_rtol=rtol, plant_atol=atol, plant_cycles=n_plant)

    print(f"fmpy cycle = setReal(inputs) + doStep + getReal(outputs), median of {args.n} "
          f"cycles, Ts = {Ts:g} s")
    print(f"  trivial pythonfmu floor (1 in, 1 out)     {floor_us:8.2f} us   1.00x")
    for label, name in (("arm_controller_observer_us", "ArmController, observer on   "),
                        ("arm_controller_measured_us", "ArmController, observer off  ")):
        print(f"  {name} (10 in, 2 out) {figures[label]:8.2f} us  "
              f"{figures[label] / floor_us:5.2f}x")
    label = "arm_controller_observer_read_first_us"
    print(f"  ArmController, observer on, set+get+doStep  {figures[label]:8.2f} us  "
          f"{figures[label] / floor_us:5.2f}x  (feedthrough-aware order: one law "
          f"evaluation per sample instead of two)")
    print(f"  TwoLinkArm (2 in, 4 out), rtol={rtol:g} atol={atol:g}  "
          f"{figures['plant_us']:8.2f} us  {figures['plant_us'] / floor_us:5.2f}x  "
          f"(mean {figures['plant_steps_per_doStep']:.2f} DOPRI5 steps per doStep over "
          f"the {n_plant} steps of the closed loop)")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
