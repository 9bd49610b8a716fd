"""KanayamaController.fmu: Kanayama's tracking law for the unicycle, sampled at Ts.

The peer of UnicycleController.fmu with the same inputs and outputs. A thin adapter
over :class:`taylor_npc.peers.controllers.KanayamaController` built from a
:class:`taylor_npc.peers.scenarios.KanayamaScenario`; sampling and zero-order hold are
UnicycleController's own. Off-axis caveat (``d``): see :mod:`taylor_npc.peers.kanayama`.
"""

from pythonfmu import DefaultExperiment, Fmi2Variability

from UnicycleController import UnicycleController
from npc_fmu_adapter import SampledSlave
from taylor_npc.peers.kanayama import KANAYAMA_GAINS
from taylor_npc.peers.scenarios import KanayamaScenario

FIXED = Fmi2Variability.fixed


class KanayamaController(UnicycleController):
    """Kanayama et al. (1990) tracking controller of the unicycle."""

    description = ("Unicycle: Kanayama tracking law v = v_ref cos e_theta + Kx x_e, "
                   "w = w_ref + v_ref (Ky y_e + Ktheta sin e_theta), sampled at Ts")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=3.0, step_size=1e-3)

    def __init__(self, **kwargs):
        SampledSlave.__init__(self, **kwargs)  # UnicycleController's weights do not apply
        d = KanayamaScenario()
        p = self.parameter
        p("Kx", KANAYAMA_GAINS[0], "1/s", "Longitudinal gain Kx (Kanayama et al. 1990: 10 1/s)",
          above=0)
        p("Ky", KANAYAMA_GAINS[1], "1/m2", "Lateral gain Ky (Kanayama et al. 1990: 6.4e-3 1/cm2)",
          above=0)
        p("Ktheta", KANAYAMA_GAINS[2], "1/m", "Heading gain Ktheta (Kanayama et al. 1990: "
                                               "0.16 1/cm)", above=0)
        p("d", d.d_law, "m", "Offset of the measured point ahead of the axle used by the law "
                             "(0: the measured point is taken as the axle centre)", min=0)
        p("Ts", d.Ts, "s", "Sample period of the controller (zero-order hold)", FIXED, above=0)
        p("v_max", 0.0, "m/s", "Saturation of v (0: no limit)", min=0)
        p("w_max", 0.0, "rad/s", "Saturation of w (0: no limit)", min=0)
        self.declare_unicycle_controller_io("Kanayama's law")

    def scenario(self) -> KanayamaScenario:
        """The core scenario these parameter values describe."""
        u_max = (self.v_max, self.w_max)
        return KanayamaScenario(
            Kx=self.Kx, Ky=self.Ky, Ktheta=self.Ktheta, d_law=self.d,
            u_max=None if u_max == (0.0, 0.0) else tuple(v or None for v in u_max), Ts=self.Ts)
