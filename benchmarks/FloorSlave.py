"""The trivial pythonfmu FMU that sets the floor of a doStep measured through fmpy.

One input, one output, ``y = u`` in ``do_step``: whatever it costs to set, step and get
is the price of pythonfmu + fmpy themselves, measured in the same run as the product's
FMUs by ``benchmarks/fmu_step.py``.
"""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class FloorSlave(Fmi2Slave):
    """``y = u``, nothing else."""

    description = "Trivial pythonfmu slave: the timing floor"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    variability=Fmi2Variability.continuous))

    def do_step(self, current_time: float, step_size: float) -> bool:
        self.y = self.u
        return True
