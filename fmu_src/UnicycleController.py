"""UnicycleController.fmu: law (30) for the unicycle (28), sampled at Ts.

A thin adapter over :class:`taylor_npc.control.controllers.UnicycleController`, built from a
:class:`taylor_npc.control.scenarios.UnicycleScenario` as the core simulator builds it. Same
sampling as ArmController: at a sample instant ``t_k = t_start + k Ts`` the outputs are
computed from the inputs now set (direct feedthrough), ``fmi2DoStep`` takes the
sample(s) in ``[t, t + dt)`` and holds ``(v, w)`` until the next one.
"""

from pythonfmu import DefaultExperiment, Fmi2Variability

from npc_fmu_adapter import SampledSlave
from taylor_npc.control.scenarios import UnicycleScenario

FIXED = Fmi2Variability.fixed
# Relative to Ts: see ArmController.


class UnicycleController(SampledSlave):
    """Closed-form predictive controller (30) of the unicycle (Section 3.1)."""

    description = "Unicycle: finite-horizon predictive law (30), sampled at Ts"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=3.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = UnicycleScenario()
        p = self.parameter
        p("h", d.h, "s", "Prediction horizon h of cost (6)", above=0)
        p("Q_11", d.Q[0], None, "Q (pose error weight of (6)), entry (1,1), x", above=0)
        p("Q_22", d.Q[1], None, "Q (pose error weight of (6)), entry (2,2), y", above=0)
        p("Q_33", d.Q[2], None, "Q (pose error weight of (6)), entry (3,3), theta", above=0)
        p("R_11", d.R[0], None, "R (input weight of (6)), entry (1,1), v", min=0)
        p("R_22", d.R[1], None, "R (input weight of (6)), entry (2,2), w", min=0)
        p("d", d.d_model, "m", "Off-axis distance d of the model (28) (paper: 0.5)")
        p("Ts", d.Ts, "s", "Sample period of the controller (zero-order hold)", FIXED, above=0)
        p("v_max", 0.0, "m/s", "Saturation of v (0: no limit; erratum 7)", min=0)
        p("w_max", 0.0, "rad/s", "Saturation of w (0: no limit)", min=0)
        self.flag("wrap_angle", d.wrap_angle, "Wrap the heading error into (-pi, pi] "
                                               "(the paper uses the raw error)")
        self.declare_unicycle_controller_io("law (30)")

    def scenario(self) -> UnicycleScenario:
        """The core scenario these parameter values describe."""
        u_max = (self.v_max, self.w_max)
        return UnicycleScenario(
            h=self.h, Q=(self.Q_11, self.Q_22, self.Q_33), R=(self.R_11, self.R_22),
            d_model=self.d, u_max=None if u_max == (0.0, 0.0) else tuple(v or None for v in u_max),
            wrap_angle=bool(self.wrap_angle), Ts=self.Ts)

    def configure(self) -> None:
        self._controller = self.scenario().controller()  # law (30) has no memory

    def _signals(self):
        return ([self.x, self.y, self.theta], [self.x_ref, self.y_ref, self.theta_ref],
                [self.x_dot_ref, self.y_dot_ref, self.theta_dot_ref])

    def _write(self, U, e) -> None:
        self.v, self.w = U
        self.e_x, self.e_y, self.e_theta = e

    def refresh_outputs(self) -> None:
        if self.at_sample():
            self._write(*self._controller.evaluate(*self._signals()))

    def advance(self, current_time: float, step_size: float) -> None:
        controller = self._controller
        Ts = controller.Ts
        end = self.sample_end(current_time, step_size)
        k_before = self._k_next
        signals = self._signals()
        try:
            while self.start_time + self._k_next * Ts < end:
                U = controller.step(*signals)
                self._write(U, controller.e)  # held until the next sample
                self._k_next += 1
        except Exception:
            self._k_next = k_before
            raise
        self._time = current_time + step_size
