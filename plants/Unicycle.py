"""Unicycle.fmu: the kinematic unicycle with an off-axis point (28).

A thin adapter over :class:`taylor_npc.control.plant.PlantIntegrator` with the right-hand side
of :mod:`taylor_npc.control.unicycle_model`, built from a
:class:`taylor_npc.control.scenarios.UnicycleScenario` as the core simulator builds it. The
outputs are the pose at the communication point; no direct feedthrough.
"""

from pythonfmu import DefaultExperiment, Fmi2Variability

from npc_fmu_adapter import NpcSlave
from taylor_npc.control.scenarios import UnicycleScenario
from taylor_npc.control.unicycle_model import UnicycleParameters

FIXED = Fmi2Variability.fixed


class Unicycle(NpcSlave):
    """The plant of Section 3.1."""

    DIRECT_FEEDTHROUGH = False
    description = "Kinematic unicycle (28) with off-axis point d; Dormand-Prince 5(4) in doStep"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=3.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        s = UnicycleScenario()
        p = self.parameter
        p("d", s.plant.d, "m", "Off-axis distance d of (28) (paper: 0.5)", min=0)
        p("x_0", s.x0[0], "m", "Initial x (paper: 0)", FIXED)
        p("y_0", s.x0[1], "m", "Initial y (paper: 4)", FIXED)
        p("theta_0", s.x0[2], "rad", "Initial heading theta (paper: -pi)", FIXED)
        p("rtol", s.rtol, None, "Relative tolerance of the integrator, per step", FIXED, above=0)
        p("atol", s.atol, None, "Absolute tolerance of the integrator, per step", FIXED, above=0)
        self.input("v", 0.0, "m/s", "Linear speed v, held over the step")
        self.input("w", 0.0, "rad/s", "Angular speed w, held over the step")
        o = self.output
        o("x", "m", "Position x of the off-axis point")
        o("y", "m", "Position y of the off-axis point")
        o("theta", "rad", "Heading theta")
        self._plant = None

    def scenario(self) -> UnicycleScenario:
        """The core scenario (plant side) these parameter values describe."""
        return UnicycleScenario(plant=UnicycleParameters(d=self.d),
                                x0=(self.x_0, self.y_0, self.theta_0),
                                rtol=self.rtol, atol=self.atol)

    def configure(self) -> None:
        plant = self.scenario().plant_integrator()
        if self._plant is not None:
            plant.set_state(self._plant.get_state())
        self._plant = plant

    def _write(self) -> None:
        self.x, self.y, self.theta = self._plant.x

    def initial_outputs(self) -> None:
        self._plant.reset()
        self._write()

    def advance(self, current_time: float, step_size: float) -> None:
        self._plant.advance([self.v, self.w], step_size)
        self._write()

    def get_core_state(self):
        return self._plant.get_state()

    def set_core_state(self, state) -> None:
        self._plant.set_state(state)
