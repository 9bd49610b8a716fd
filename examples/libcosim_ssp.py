"""The arm closed loop in libcosim (Open Simulation Platform), through an SSP package.

First write the package from the system file (from the shell)::

    taylor-npc export-ssp studies/systems/arm.yaml --out arm.ssp

then ``python examples/libcosim_ssp.py [arm.ssp]`` runs it to 2 s with libcosim's
fixed-step (Jacobi) algorithm and prints the arm's position against the reference.
libcosim steps every FMU and then passes the outputs on, so the torque at t_k is
computed from the measurement of t_(k-1): a one-step delay against our Gauss-Seidel
master (docs/fmus.md).
"""

import os
import sys

from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver

ssp = sys.argv[1] if len(sys.argv) > 1 else "arm.ssp"
log_output_level(CosimLogLevel.WARNING)
execution = CosimExecution.from_ssp_file(ssp, step_size=1_000_000)   # ns; pass it explicitly
observer = CosimObserver.create_last_value()
execution.add_observer(observer)
slaves = {s.name.decode(): s.index for s in execution.slave_infos()}


def reference(component, name):
    """libcosim's value reference of a variable of a component."""
    variables = {v.name.decode(): v.reference for v in execution.slave_variables(slaves[component])}
    return variables[name]


assert execution.simulate_until(2_000_000_000)                       # ns
q1 = observer.last_real_values(slaves["plant"], [reference("plant", "q1")])[0]
q_ref1 = observer.last_real_values(slaves["reference"], [reference("reference", "q_ref1")])[0]
print(f"libcosim, {len(slaves)} FMUs, t = {execution.status().current_time * 1e-9:g} s: "
      f"q1 = {q1:.3f} rad, q_ref1 = {q_ref1:.3f} rad")
sys.stdout.flush()
# pythonfmu 0.7.0 releases its interpreter twice at exit, which can abort the process
# after the results are out (tests/libcosim_runner.py); skip the exit-time destructors.
os._exit(0)
