"""Test-only FMU: y = t, and with the environment variable TOY_GATE set its first step
writes TOY_GATE.started and waits until the file TOY_GATE exists (a step in flight that
a test can interrupt without relying on wall time)."""
import os
import time
from pathlib import Path

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class GatedSource(Fmi2Slave):
    description = "y = t; the first step waits on the file $TOY_GATE"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.y = 0.0
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    variability=Fmi2Variability.continuous))

    def do_step(self, current_time: float, step_size: float) -> bool:
        gate = os.environ.get("TOY_GATE")
        if gate and current_time == 0.0:
            Path(f"{gate}.started").write_text("")
            while not Path(gate).exists():
                time.sleep(0.01)
        self.y = current_time + step_size
        return True
