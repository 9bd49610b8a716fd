"""ArmReference.fmu: the smoothed step of Section 3.2 through the prefilters, per joint.

A thin adapter over :class:`taylor_npc.control.references.ArmReference` and its
:class:`~taylor_npc.control.references.ArmReferenceEvaluator`: the outputs at a communication
point ``t`` are ``q_ref(t)``, ``q_dot_ref(t)``, ``q_ddot_ref(t)``, evaluated exactly
(the set-point generator and prefilter system propagated by ``expm(A dt)``).
"""

from pythonfmu import DefaultExperiment

from npc_fmu_adapter import NpcSlave
from taylor_npc.control.references import ArmReference as CoreArmReference
from taylor_npc.control.references import ArmReferenceEvaluator


class ArmReference(NpcSlave):
    """Set-point r(t) and the prefiltered joint references of Section 3.2."""

    DIRECT_FEEDTHROUGH = False
    description = ("Two-link arm reference: set-point r(t) = A (1 - exp(-a t)(1 + a t)) "
                   "(erratum 2) through the prefilters w^2 / (s^2 + 2 xi w s + w^2)")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=3.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = CoreArmReference()
        p = self.parameter
        p("amplitude", d.amplitude, "rad", "Final value A of the set-point r(t) (paper: 1.5)")
        p("a", d.a, "1/s", "Rate a of the set-point r(t) (paper: 5)", above=0)
        p("xi", d.xi, None, "Damping xi of both prefilters (paper: 1)", min=0)
        p("w1", d.w1, "rad/s", "Natural frequency of the prefilter of joint 1 (paper: 10)",
          above=0)
        p("w2", d.w2, "rad/s", "Natural frequency of the prefilter of joint 2 (paper: 10)",
          above=0)
        self.flag("printed_reading", False, "Use r(t) as printed, 1.5 (1 - exp(-5t))(1 + 5t), "
                                            "which grows without bound (erratum 2)")
        o = self.output
        o("r", "rad", "Set-point r(t) before the prefilters")
        o("q_ref1", "rad", "Reference q_ref1 (prefilter output, joint 1)")
        o("q_ref2", "rad", "Reference q_ref2 (prefilter output, joint 2)")
        o("q_dot_ref1", "rad/s", "Reference velocity q_dot_ref1")
        o("q_dot_ref2", "rad/s", "Reference velocity q_dot_ref2")
        o("q_ddot_ref1", "rad/s2", "Reference acceleration q_ddot_ref1")
        o("q_ddot_ref2", "rad/s2", "Reference acceleration q_ddot_ref2")
        self._reference = None
        self._evaluator = None

    def configure(self) -> None:
        self._reference = CoreArmReference(
            amplitude=self.amplitude, a=self.a, xi=self.xi, w1=self.w1, w2=self.w2,
            reading="printed" if self.printed_reading else "bounded")
        self._evaluator = ArmReferenceEvaluator(self._reference)

    def _evaluate(self, t: float) -> None:
        (self.q_ref1, self.q_ref2), (self.q_dot_ref1, self.q_dot_ref2), \
            (self.q_ddot_ref1, self.q_ddot_ref2) = self._evaluator.at(t)
        self.r = self._reference.setpoint(t)

    def get_core_state(self):
        t, X = self._evaluator.get_state()
        return (t, X.tolist())  # JSON-able for fmi2SerializeFMUstate

    def set_core_state(self, state) -> None:
        self._evaluator.set_state(state)

    def initial_outputs(self) -> None:
        self._evaluate(self.start_time)

    def advance(self, current_time: float, step_size: float) -> None:
        self._evaluate(current_time + step_size)
