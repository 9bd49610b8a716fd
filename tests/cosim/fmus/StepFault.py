"""Test-only FMU for the master's error paths: y = u, and a failing fmi2DoStep from t_fail on.

``discard = false``: ``do_step`` raises, which the export library returns as fmi2Error
with the exception's text in the log; ``discard = true``: ``do_step`` returns False,
which it returns as fmi2Discard. The product's FMUs fail this way only on bad input.
"""
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class StepFault(Fmi2Slave):
    description = "y = u; doStep fails from t_fail on (error, or discard)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.t_fail = 1.0e9  # never, unless set: the build runs the FMU a few steps
        self.discard = False
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("t_fail", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        self.register_variable(Boolean("discard", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.tunable))
        self.register_variable(Real("u", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    variability=Fmi2Variability.continuous))

    def do_step(self, current_time: float, step_size: float) -> bool:
        if current_time + step_size >= self.t_fail - 1e-12:
            if self.discard:
                return False
            raise RuntimeError(f"StepFault: failing at t = {current_time:g} as asked")
        self.y = self.u
        return True
