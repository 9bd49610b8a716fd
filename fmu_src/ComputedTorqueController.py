"""ComputedTorqueController.fmu: computed torque for the two-link arm, sampled at Ts.

The peer of ArmController.fmu with the same inputs and outputs, so it drops into the
same system file in its place. A thin adapter over
:class:`taylor_npc.peers.controllers.ComputedTorqueController` built from a
:class:`taylor_npc.peers.scenarios.ComputedTorqueScenario`; sampling, zero-order hold,
observer (33), integral state and FMU state are ArmController's own (this class only
declares its variables and says which scenario they describe).

The gains' start values are the limit R = 0, Q2 -> 0 of the paper's law at the paper's
h = 0.01 s: ``Kp = 10/(3 h^2)``, ``Kd = 5/(2 h)``, and ``Ki`` from (23) with
Q1 = 2e2 I, Q0 = 1e4 I (:meth:`taylor_npc.peers.computed_torque.ComputedTorqueLaw.matching`).
With integral action, (23) would also move Kp and Kd, by less than 0.1 % at these
weights; the FMU keeps one Kp and one Kd (the PD values) for both.
"""

from pythonfmu import DefaultExperiment, Fmi2Variability

from ArmController import ArmController
from npc_fmu_adapter import SampledSlave
from taylor_npc.control.arm_model import ArmParameters
from taylor_npc.peers.computed_torque import ComputedTorqueLaw
from taylor_npc.peers.scenarios import ComputedTorqueScenario

FIXED = Fmi2Variability.fixed
H_PAPER, Q1_PAPER, Q0_PAPER = 0.01, 2e2, 1e4


class ComputedTorqueController(ArmController):
    """Computed torque (feedback linearisation with PD/PID gains) of the two-link arm."""

    description = ("Two-link arm: computed torque M(q)(q_ddot_ref - Ki e0 - Kp e1 - Kd e2) "
                   "+ C q_dot + G, Gauthier high-gain observer (33)-(34), sampled at Ts")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=3.0, step_size=1e-3)

    def __init__(self, **kwargs):
        SampledSlave.__init__(self, **kwargs)  # ArmController's variables are not all meaningful here
        pid = ComputedTorqueLaw.matching(ArmParameters(), H_PAPER, Q1_PAPER, Q0_PAPER)
        pd = ComputedTorqueLaw.matching(ArmParameters(), H_PAPER, Q1_PAPER)
        p = self.parameter
        for j in (1, 2):
            jj = f"{j}{j}"
            p(f"Kp_{jj}", pd.Kp[j - 1, j - 1], "1/s2",
              f"Position gain Kp, entry ({j},{j}) (start: 10/(3 h^2) at h = 0.01 s)", above=0)
        for j in (1, 2):
            jj = f"{j}{j}"
            p(f"Kd_{jj}", pd.Kd[j - 1, j - 1], "1/s",
              f"Velocity gain Kd, entry ({j},{j}) (start: 5/(2 h) at h = 0.01 s)", above=0)
        for j in (1, 2):
            jj = f"{j}{j}"
            p(f"Ki_{jj}", pid.Ki[j - 1, j - 1], "1/s3",
              f"Integral gain Ki, entry ({j},{j}); used if integral (start: law (23) at "
              f"h = 0.01 s, Q1 = 2e2, Q0 = 1e4)", min=0)
        p("theta", 50.0, "1/s", "High-gain factor theta of the observer (33)-(34) "
                                "(not given in the paper; the core's default)", above=0)
        p("Ts", 1e-3, "s", "Sample period of the controller (zero-order hold)", FIXED, above=0)
        p("tau_max1", 0.0, "N.m", "Saturation of tau1 (0: no limit)", min=0)
        p("tau_max2", 0.0, "N.m", "Saturation of tau2 (0: no limit)", min=0)
        self.flag("integral", False, "PID (integral action with Ki) instead of PD")
        self.flag("observer", True, "Estimate velocities with the observer (33); false: "
                                    "use the measured q_dot1, q_dot2")
        self.declare_arm_model()
        self.declare_arm_controller_io("computed torque", "Integral error state e0 = int e1 dt")

        self._evaluated = None

    def scenario(self) -> ComputedTorqueScenario:
        """The core scenario these parameter values describe."""
        model = self.arm_model()
        tau_max = (self.tau_max1, self.tau_max2)
        return ComputedTorqueScenario(
            model=model, Kp=(self.Kp_11, self.Kp_22), Kd=(self.Kd_11, self.Kd_22),
            Ki=(self.Ki_11, self.Ki_22) if self.integral else None,
            tau_max=None if tau_max == (0.0, 0.0) else tuple(v or None for v in tau_max),
            observer=bool(self.observer), theta=self.theta,
            x_hat0=self.observer_start(),
            Ts=self.Ts)
