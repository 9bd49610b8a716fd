"""Test-only FMU: outputs 1.0, then NaN from t_nan on (a fault our FMUs never produce)."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class NanSource(Fmi2Slave):
    description = "y = 1 until t_nan, NaN after"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.t_nan = 0.005
        self.y = 1.0
        self.register_variable(Real("t_nan", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    variability=Fmi2Variability.continuous))

    def do_step(self, current_time: float, step_size: float) -> bool:
        self.y = float("nan") if current_time + step_size >= self.t_nan - 1e-12 else 1.0
        return True
