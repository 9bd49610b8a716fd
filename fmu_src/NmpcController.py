"""NmpcController.fmu: on-line NMPC of the two-link arm (CasADi), sampled at Ts.

The optimising peer of ArmController.fmu, with the same inputs and outputs. A thin
adapter over :class:`taylor_npc.peers.nmpc.NmpcController` built from a
:class:`taylor_npc.peers.scenarios.NmpcScenario`: cost (10) with the same h, Q1, Q2, R,
multiple shooting, torque limits as constraints (docs/derivation.md, section 12).
Sampling, zero-order hold, observer (33) and FMU state are ArmController's own.

Needs casadi in the Python environment the FMU runs in (``pip install
taylor-npc[peers]``); without it, initialisation reports the ImportError. The NLP is
built when the FMU is configured (about 0.1 s), again after a parameter change or a
``fmi2SetFMUstate``. No integral action. The default solver is IPOPT, whose answers are
bitwise repeatable (an FMU's outputs must not depend on how often they were
evaluated); the flag ``rti`` selects the faster real-time iteration, whose QP solver
hot-starts and so repeats its answers to rounding only.
"""

from pythonfmu import DefaultExperiment, Fmi2Variability

from ArmController import ArmController
from npc_fmu_adapter import SampledSlave
from taylor_npc.control.errors import ParameterError
from taylor_npc.peers.scenarios import NmpcScenario

FIXED = Fmi2Variability.fixed


class NmpcController(ArmController):
    """Multiple-shooting NMPC of the two-link arm, IPOPT or real-time iteration."""

    description = ("Two-link arm: on-line NMPC of cost (10) (CasADi, multiple shooting, "
                   "IPOPT or Gauss-Newton real-time iteration), Gauthier observer (33)-(34), "
                   "sampled at Ts")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=3.0, step_size=1e-3)

    def __init__(self, **kwargs):
        SampledSlave.__init__(self, **kwargs)
        d = NmpcScenario()
        p = self.parameter
        p("h", d.h, "s", "Prediction horizon h of cost (10)", above=0)
        p("Q1_11", 2e2, None, "Q1 (position error weight of (10)), entry (1,1)", above=0)
        p("Q1_22", 2e2, None, "Q1 (position error weight of (10)), entry (2,2)", above=0)
        p("Q2_11", 2e2, None, "Q2 (velocity error weight of (10)), entry (1,1)", above=0)
        p("Q2_22", 2e2, None, "Q2 (velocity error weight of (10)), entry (2,2)", above=0)
        p("R_11", 1e-12, None, "R (torque weight of (10)), entry (1,1); the tight preset's "
                               "value (erratum 6)", min=0)
        p("R_22", 1e-12, None, "R (torque weight of (10)), entry (2,2)", min=0)
        p("N", float(d.N), None, "Shooting intervals over the horizon (even integer)", FIXED,
          min=2)
        p("moves", float(d.moves), None, "Control moves over the horizon (1: the input held "
                                         "constant, as in the paper's derivation)", FIXED, min=1)
        p("theta", 50.0, "1/s", "High-gain factor theta of the observer (33)-(34) "
                                "(not given in the paper; the core's default)", above=0)
        p("Ts", 1e-3, "s", "Sample period of the controller (zero-order hold)", FIXED, above=0)
        p("tau_max1", 0.0, "N.m", "Limit of |tau1|, a constraint of the NLP (0: no limit)", min=0)
        p("tau_max2", 0.0, "N.m", "Limit of |tau2|, a constraint of the NLP (0: no limit)", min=0)
        self.flag("rti", False, "One Gauss-Newton real-time iteration (qpOASES) per sample "
                                "instead of IPOPT to convergence (faster; repeated "
                                "evaluations then agree to rounding, not bitwise)")
        self.flag("observer", True, "Estimate velocities with the observer (33); false: "
                                    "use the measured q_dot1, q_dot2")
        self.declare_arm_model()
        self.declare_arm_controller_io("first move of the NMPC solution",
                                       "Integral error state (always 0: NMPC has no integral action)")

        self._evaluated = None

    def scenario(self) -> NmpcScenario:
        """The core scenario these parameter values describe."""
        for name in ("N", "moves"):
            if getattr(self, name) != int(getattr(self, name)):
                raise ParameterError(f"{name} must be an integer, got {getattr(self, name)!r}")
        model = self.arm_model()
        tau_max = (self.tau_max1, self.tau_max2)
        return NmpcScenario(
            model=model, h=self.h, Q1=(self.Q1_11, self.Q1_22), Q2=(self.Q2_11, self.Q2_22),
            R=(self.R_11, self.R_22), solver="rti" if self.rti else "ipopt",
            N=int(self.N), moves=int(self.moves),
            tau_max=None if tau_max == (0.0, 0.0) else tuple(v or None for v in tau_max),
            observer=bool(self.observer), theta=self.theta,
            x_hat0=self.observer_start(),
            Ts=self.Ts)
