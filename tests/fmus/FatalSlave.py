"""Test-only FMU: y = u, and SystemExit inside doStep once u > 0 (a fault the product's
FMUs never raise), to test that fmi2Fatal is final."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class FatalSlave(Fmi2Slave):
    description = "y = u; SystemExit in doStep when u > 0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    variability=Fmi2Variability.continuous))

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self.u > 0.0:
            raise SystemExit("FatalSlave: u > 0")
        self.y = self.u
        return True
