"""ArmController.fmu: law (11) or (23) for the two-link arm, sampled at Ts.

A thin adapter over :class:`taylor_npc.control.controllers.ArmController`, built from an
:class:`taylor_npc.control.scenarios.ArmScenario` exactly as the core simulator builds it.
The controller samples at ``t_k = t_start + k Ts``: at a sample instant the outputs are
computed from the inputs now set (direct feedthrough: a master sets ``q`` and the
reference at ``t_k``, then reads ``tau``); ``fmi2DoStep`` then takes the sample(s) in
``[t, t + dt)`` (the observer (33) and the integral state advance over ``Ts``) and holds
the torque until the next sample (zero-order hold). With ``dt == Ts`` every
communication step is one sample, as in :func:`taylor_npc.control.simulate.simulate_arm`.
"""

from pythonfmu import DefaultExperiment, Fmi2Variability

from npc_fmu_adapter import SampledSlave
from taylor_npc.control.scenarios import ArmScenario

FIXED = Fmi2Variability.fixed
#: The most RK4 sub-steps per sample a master may ask for, so that one sample is bounded
#: work (1000 covers theta Ts up to 250 at the default's theta Ts / n <= 0.25; the glue
#: refuses more, issue 24).
MAX_OBSERVER_SUBSTEPS = 1000


class ArmController(SampledSlave):
    """Closed-form predictive controller of the two-link arm (Section 3.2)."""

    description = ("Two-link arm: finite-horizon predictive law (11), or (23) with "
                   "integral action, Gauthier high-gain observer (33)-(34), sampled at Ts")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=3.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        p = self.parameter
        p("h", 0.01, "s", "Prediction horizon h of costs (10) and (22)", above=0)
        p("Q1_11", 2e2, None, "Q1 (position error weight of (10)/(22)), entry (1,1)", above=0)
        p("Q1_22", 2e2, None, "Q1 (position error weight of (10)/(22)), entry (2,2)", above=0)
        p("Q2_11", 2e2, None, "Q2 (velocity error weight of (10)/(22)), entry (1,1)", above=0)
        p("Q2_22", 2e2, None, "Q2 (velocity error weight of (10)/(22)), entry (2,2)", above=0)
        # The printed R stays the start value: the FMU reproduces the paper's case as
        # printed, and a tracking set is one parameter line away (docs/fmus.md, "Defaults").
        p("R_11", 1e-8, None, "R (torque weight of (10)/(22)), entry (1,1); 1e-8 is the printed "
                              "value, which does not track (M R M dominates P, erratum 6): "
                              "set R_11 = R_22 = 1e-12 for tight tracking (docs/fmus.md)", min=0)
        p("R_22", 1e-8, None, "R (torque weight of (10)/(22)), entry (2,2); printed 1e-8 does not "
                              "track, 1e-12 does (see R_11)", min=0)
        p("Q0_11", 1e4, None, "Q0 (integral error weight of (22)), entry (1,1); used if integral",
          above=0)
        p("Q0_22", 1e4, None, "Q0 (integral error weight of (22)), entry (2,2); used if integral",
          above=0)
        p("theta", 50.0, "1/s", "High-gain factor theta of the observer (33)-(34) "
                                "(not given in the paper; the core's default)", above=0)
        p("Ts", 1e-3, "s", "Sample period of the controller (zero-order hold)", FIXED, above=0)
        p("observer_substeps", 0.0, None, "RK4 sub-steps of the observer (33) per sample "
                                          "(integer; 0: automatic, theta Ts / n <= 0.25)", FIXED,
          min=0, max=MAX_OBSERVER_SUBSTEPS, integer=True)
        self.flag("observer_cubic", False, "Observer (33) driven by the cubic through the last "
                                           "four measurements instead of the line through the "
                                           "last two (interpolation error O(Ts^4), not O(Ts^2))")
        p("tau_max1", 0.0, "N.m", "Saturation of tau1 (0: no limit)", min=0)
        p("tau_max2", 0.0, "N.m", "Saturation of tau2 (0: no limit)", min=0)
        self.flag("integral", False, "Law (23) with integral action instead of law (11)")
        self.flag("observer", True, "Estimate velocities with the observer (33); false: "
                                    "use the measured q_dot1, q_dot2")
        self.flag("printed_alpha", False, "Q0 parts of alpha_0..alpha_3 as printed in (23) "
                                          "instead of the exact minimiser (erratum 1)")
        self.flag("ping", False, "Ping's one-step law instead of the horizon integral")
        self.declare_arm_model()
        self.declare_arm_controller_io("law (11)/(23)", "Integral error state e0 of (23)")

        self._evaluated = None  # (k, evaluate(...)) cached by the last output refresh

    # ------------------------------------------------------------------ hooks
    def scenario(self) -> ArmScenario:
        """The core scenario these parameter values describe."""
        model = self.arm_model()
        tau_max = (self.tau_max1, self.tau_max2)
        return ArmScenario(
            model=model, h=self.h, Q1=(self.Q1_11, self.Q1_22), Q2=(self.Q2_11, self.Q2_22),
            R=(self.R_11, self.R_22),
            Q0=(self.Q0_11, self.Q0_22) if self.integral else None,
            coefficients="printed" if self.printed_alpha else "exact",
            method="ping" if self.ping else "horizon",
            tau_max=None if tau_max == (0.0, 0.0) else tuple(v or None for v in tau_max),
            observer=bool(self.observer), theta=self.theta,
            observer_substeps=int(self.observer_substeps) if float(self.observer_substeps).is_integer()
            else self.observer_substeps,
            observer_interpolation="cubic" if self.observer_cubic else "linear",
            x_hat0=self.observer_start(),
            Ts=self.Ts)

    def configure(self) -> None:
        controller = self.scenario().controller()
        if self._controller is not None and self._k_next > 0:
            controller.set_state(self._controller.get_state())  # tuning mid-run
        self._controller = controller

    def _signals(self):
        y = [self.q1, self.q2, self.q_dot1, self.q_dot2]
        return (y, [self.q_ref1, self.q_ref2], [self.q_dot_ref1, self.q_dot_ref2],
                [self.q_ddot_ref1, self.q_ddot_ref2])

    def _write(self, tau, x, e, e0) -> None:
        self.tau1, self.tau2 = tau
        self.q_hat1, self.q_hat2, self.q_dot_hat1, self.q_dot_hat2 = x
        self.e1_1, self.e1_2, self.e2_1, self.e2_2 = e
        self.e0_1, self.e0_2 = e0

    def refresh_outputs(self) -> None:
        self._evaluated = None
        if self.at_sample():
            sample = self._controller.evaluate(*self._signals())
            self._write(*sample, self._controller.e0)
            self._evaluated = (self._k_next, sample)

    def advance(self, current_time: float, step_size: float) -> None:
        controller = self._controller
        Ts = controller.Ts
        end = self.sample_end(current_time, step_size)
        before, k_before = controller.get_state(), self._k_next
        signals = self._signals()
        try:
            while self.start_time + self._k_next * Ts < end:
                if not self._stale and self._evaluated and self._evaluated[0] == self._k_next:
                    tau, x, e = self._evaluated[1]  # outputs already read for these inputs
                else:
                    tau, x, e = controller.evaluate(*signals)
                self._write(tau, x, e, controller.e0)  # held until the next sample
                controller.advance(signals[0], tau, x, e)
                self._k_next += 1
        except Exception:
            controller.set_state(before)  # a failed step leaves no trace
            self._k_next = k_before
            raise
        self._time = current_time + step_size
