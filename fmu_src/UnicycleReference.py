"""UnicycleReference.fmu: the reference unicycle (29) on its circle.

Parameter ``offset_reading`` selects the reading of (29) (erratum 7): false (default), as
printed; true, the off-axis point at distance ``d`` of a reference unicycle.

A thin adapter over :class:`taylor_npc.control.references.UnicycleReference`: the outputs at a
communication point ``t`` are ``Z_ref(t)`` and ``Z_ref_dot(t)`` in closed form.
"""

from pythonfmu import DefaultExperiment

from npc_fmu_adapter import NpcSlave
from taylor_npc.control.references import UnicycleReference as CoreUnicycleReference


class UnicycleReference(NpcSlave):
    """Reference pose and its derivative from (29) with constant v_ref, w_ref."""

    DIRECT_FEEDTHROUGH = False
    description = "Unicycle reference (29): constant v_ref and w_ref, a circle"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=3.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = CoreUnicycleReference()
        p = self.parameter
        p("v_ref", d.v_ref, "m/s", "Reference linear speed v_ref of (29) (paper: 15)")
        p("w_ref", d.w_ref, "rad/s", "Reference angular speed w_ref of (29) (paper: 4)")
        p("x_ref0", d.x0, "m", "Initial x of the reference (not given in the paper, erratum 7)")
        p("y_ref0", d.y0, "m", "Initial y of the reference (not given in the paper)")
        p("theta_ref0", d.theta0, "rad", "Initial heading of the reference (not given)")
        p("d", d.d, "m", "Off-axis distance d of the reference unicycle (used with "
                         "offset_reading only; paper's plant: 0.5)", min=0)
        self.flag("offset_reading", d.reading == "offset",
                  "Reference as the off-axis point of a reference unicycle, "
                  "Z_ref_dot = G(theta_ref) U_ref with the d terms of (28); false: (29) "
                  "as printed (erratum 7)")
        o = self.output
        o("x_ref", "m", "Reference position x_ref")
        o("y_ref", "m", "Reference position y_ref")
        o("theta_ref", "rad", "Reference heading theta_ref")
        o("x_dot_ref", "m/s", "Reference velocity x_dot_ref")
        o("y_dot_ref", "m/s", "Reference velocity y_dot_ref")
        o("theta_dot_ref", "rad/s", "Reference angular velocity theta_dot_ref")
        self._reference = None

    def configure(self) -> None:
        self._reference = CoreUnicycleReference(
            v_ref=self.v_ref, w_ref=self.w_ref, x0=self.x_ref0, y0=self.y_ref0,
            theta0=self.theta_ref0, reading="offset" if self.offset_reading else "literal",
            d=self.d)

    def _evaluate(self, t: float) -> None:
        (self.x_ref, self.y_ref, self.theta_ref), \
            (self.x_dot_ref, self.y_dot_ref, self.theta_dot_ref) = self._reference.evaluate(t)

    def initial_outputs(self) -> None:
        self._evaluate(self.start_time)

    def advance(self, current_time: float, step_size: float) -> None:
        self._evaluate(current_time + step_size)
