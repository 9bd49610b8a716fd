"""TwoLinkArm.fmu: the two-link rigid arm (31), integrated accurately inside doStep.

A thin adapter over :class:`taylor_npc.control.plant.PlantIntegrator` with the right-hand side
:meth:`taylor_npc.control.arm_model.ArmModel.rhs`, built from an
:class:`taylor_npc.control.scenarios.ArmScenario` as the core simulator builds it: adaptive
Dormand-Prince 5(4) over each communication step with the torque held, tolerances
``rtol``/``atol`` per step. The outputs are the state at the communication point; they
do not depend directly on the inputs (``dependencies=""``).
"""

from pythonfmu import DefaultExperiment, Fmi2Variability

from npc_fmu_adapter import NpcSlave
from taylor_npc.control.arm_model import ArmParameters
from taylor_npc.control.scenarios import ArmScenario

FIXED = Fmi2Variability.fixed


class TwoLinkArm(NpcSlave):
    """The plant of Section 3.2, with mismatch and friction (errata 4 and 5)."""

    DIRECT_FEEDTHROUGH = False
    description = ("Two-link rigid arm (31) with M, C, G of Section 3.2, payload mismatch "
                   "and viscous + smoothed Coulomb friction; Dormand-Prince 5(4) in doStep")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=3.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        m = ArmParameters()
        s = ArmScenario()
        p = self.parameter
        p("m1", m.m1, "kg", "Mass of link 1 (Table 1)", above=0)
        p("m2", m.m2, "kg", "Mass of link 2 (Table 1); m2 + delta_m2 > 0", above=0)
        p("l1", m.l1, "m", "Length of link 1 (Table 1)", above=0)
        p("l2", m.l2, "m", "Length of link 2 (Table 1)", above=0)
        p("lc1", m.lc1, "m", "Centre of mass of link 1 (Table 1)", above=0)
        p("lc2", m.lc2, "m", "Centre of mass of link 2 (Table 1)", min=0)
        p("I1", m.I1, "kg.m2", "Inertia of link 1 (Table 1)", min=0)
        p("I2", m.I2, "kg.m2", "Inertia of link 2 (Table 1)", min=0)
        p("g", m.g, "m/s2", "Gravity", above=0)
        p("delta_m2", m.delta_m2, "kg", "Payload mismatch on link 2 (paper's mismatch case: 5)")
        p("delta_l2", m.delta_l2, "m", "Length change of link 2, moves lc2 by delta_l2/2 "
                                       "(erratum 5; paper's mismatch case: 0.3)")
        p("delta_I2", m.delta_I2, "kg.m2", "Inertia mismatch of link 2 "
                                           "(paper's mismatch case: 1/6); I2 + delta_I2 >= 0")
        p("f_v", m.f_v, "N.m.s/rad", "Viscous friction f (erratum 4; paper's mismatch case: 10)",
          min=0)
        p("f_c", m.f_c, "N.m", "Coulomb friction f_bar (erratum 4; paper's mismatch case: 10)",
          min=0)
        p("coulomb_width", m.coulomb_width, "rad/s", "Width of tanh(q_dot / width), the "
                                                     "smoothed sign() of the Coulomb term",
          above=0)
        p("q1_0", s.x0[0], "rad", "Initial q1 (paper: 0.1)", FIXED)
        p("q2_0", s.x0[1], "rad", "Initial q2 (paper: 0.1)", FIXED)
        p("q_dot1_0", s.x0[2], "rad/s", "Initial q_dot1 (paper: 0)", FIXED)
        p("q_dot2_0", s.x0[3], "rad/s", "Initial q_dot2 (paper: 0)", FIXED)
        p("rtol", s.rtol, None, "Relative tolerance of the integrator, per step", FIXED, above=0)
        p("atol", s.atol, None, "Absolute tolerance of the integrator, per step", FIXED, above=0)
        self.input("tau1", 0.0, "N.m", "Joint torque tau1, held over the step")
        self.input("tau2", 0.0, "N.m", "Joint torque tau2, held over the step")
        o = self.output
        o("q1", "rad", "Joint position q1")
        o("q2", "rad", "Joint position q2")
        o("q_dot1", "rad/s", "Joint velocity q_dot1")
        o("q_dot2", "rad/s", "Joint velocity q_dot2")
        o("n_steps", None, "Accepted integrator steps since the start (a cost indicator)")
        self._plant = None

    def scenario(self) -> ArmScenario:
        """The core scenario (plant side) these parameter values describe."""
        plant = ArmParameters(
            m1=self.m1, m2=self.m2, l1=self.l1, l2=self.l2, lc1=self.lc1, lc2=self.lc2,
            I1=self.I1, I2=self.I2, g=self.g, delta_m2=self.delta_m2, delta_l2=self.delta_l2,
            delta_I2=self.delta_I2, f_v=self.f_v, f_c=self.f_c,
            coulomb_width=self.coulomb_width)
        return ArmScenario(plant=plant, x0=(self.q1_0, self.q2_0, self.q_dot1_0, self.q_dot2_0),
                           rtol=self.rtol, atol=self.atol)

    def configure(self) -> None:
        plant = self.scenario().plant_integrator()
        if self._plant is not None:
            plant.set_state(self._plant.get_state())  # tuning mid-run keeps the state
        self._plant = plant

    def _write(self) -> None:
        self.q1, self.q2, self.q_dot1, self.q_dot2 = self._plant.x
        self.n_steps = float(self._plant.n_steps)

    def initial_outputs(self) -> None:
        self._plant.reset()
        self._write()

    def advance(self, current_time: float, step_size: float) -> None:
        self._plant.advance([self.tau1, self.tau2], step_size)  # state unchanged if it raises
        self._write()

    def get_core_state(self):
        return self._plant.get_state()

    def set_core_state(self, state) -> None:
        self._plant.set_state(state)
