"""A co-simulation master written by hand with fmpy: reference -> controller -> arm.

The loop is Gauss-Seidel with the controller first, at the controller's sample period
Ts = 1 ms: set the controller's inputs, read its torque, hand the torque to the arm, then
step all three. It runs the loop twice: with the FMU's start values (the paper's printed
R = 1e-8 I, which does not track: erratum 6) and with R = 1e-12 I.

Run after ``python build_fmu.py`` (FMUs in build/fmus/; or pass their folder):
``python examples/fmpy_master.py [FMU_DIR]``.
"""

import shutil
import sys
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

FMU_DIR = Path(sys.argv[1] if len(sys.argv) > 1 else "build/fmus")
STEP, STOP = 1e-3, 2.0
SIGNALS = ["q1", "q2", "q_dot1", "q_dot2"]                     # plant -> controller
REFERENCES = ["q_ref1", "q_ref2", "q_dot_ref1", "q_dot_ref2", "q_ddot_ref1", "q_ddot_ref2"]


def instantiate(name, parameters):
    path = FMU_DIR / f"{name}.fmu"
    md = read_model_description(path)
    unzipped = extract(path)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=name)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    if parameters:
        fmu.setReal([vr[k] for k in parameters], list(parameters.values()))
    fmu.exitInitializationMode()
    return fmu, vr, unzipped


def closed_loop(controller_parameters):
    """q1 and q_ref1 at STOP."""
    parts = {n: instantiate(n, p) for n, p in
             [("ArmReference", {}), ("ArmController", controller_parameters), ("TwoLinkArm", {})]}
    (ref, rv, _), (ctl, cv, _), (arm, av, _) = (parts[n] for n in ("ArmReference", "ArmController", "TwoLinkArm"))
    t = 0.0
    for _ in range(round(STOP / STEP)):
        ctl.setReal([cv[n] for n in SIGNALS + REFERENCES],
                    arm.getReal([av[n] for n in SIGNALS]) + ref.getReal([rv[n] for n in REFERENCES]))
        arm.setReal([av["tau1"], av["tau2"]], ctl.getReal([cv["tau1"], cv["tau2"]]))
        for fmu in (ref, ctl, arm):
            fmu.doStep(currentCommunicationPoint=t, communicationStepSize=STEP)
        t += STEP
    q1, q_ref1 = arm.getReal([av["q1"]])[0], ref.getReal([rv["q_ref1"]])[0]
    for fmu, _, unzipped in parts.values():
        fmu.terminate()
        fmu.freeInstance()
        shutil.rmtree(unzipped, ignore_errors=True)
    return q1, q_ref1


for label, R in (("printed", None), ("tight", 1e-12)):
    q1, q_ref1 = closed_loop({} if R is None else {"R_11": R, "R_22": R})
    print(f"{label} R = {R or 1e-8:g}: q1({STOP:g} s) = {q1:.2f} rad, q_ref1 = {q_ref1:.2f} rad")
