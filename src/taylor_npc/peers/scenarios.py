"""Scenarios that run a peer controller in place of law (11)/(23) or (30).

Each is the paper's scenario (same plant, reference, observer, sample period) with
only the controller changed, so :func:`taylor_npc.control.simulate.simulate` runs it
unchanged.  :func:`peer_of` turns any preset into its peer version.

Controllers
-----------
``npc``
    The paper's law, the preset as it is.
``computed_torque`` (arm)
    :class:`~taylor_npc.peers.computed_torque.ComputedTorqueLaw`; gains default to the
    limit R = 0, Q2 -> 0 of the preset's law (``Kp = 10/(3 h^2)``, ``Kd = 5/(2 h)``,
    and ``Ki`` from (23) when the preset has integral action).
``nmpc_ipopt``, ``nmpc_sqp``, ``nmpc_rti`` (arm, extra ``taylor-npc[peers]``)
    :class:`~taylor_npc.peers.nmpc.ArmNmpc` with the preset's h, Q1, Q2, R; casadi is
    imported only when the controller is built.
``kanayama`` (unicycle)
    :class:`~taylor_npc.peers.kanayama.KanayamaLaw`.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from ..control.errors import ParameterError
from .computed_torque import ComputedTorqueLaw
from .kanayama import KANAYAMA_GAINS, KanayamaLaw
from ..control.observer import GauthierObserver
from .controllers import ComputedTorqueController, KanayamaController
from ..control.scenarios import ArmScenario, UnicycleScenario

__all__ = ["ARM_PEERS", "UNICYCLE_PEERS", "ComputedTorqueScenario", "NmpcScenario",
           "KanayamaScenario", "peer_of"]

ARM_PEERS = ("npc", "computed_torque", "nmpc_ipopt", "nmpc_sqp", "nmpc_rti")
UNICYCLE_PEERS = ("npc", "kanayama")
#: spellings of 0.1.0 (hyphenated), still accepted: old name -> name
DEPRECATED_NAMES = {f"nmpc-{s}": f"nmpc_{s}" for s in ("ipopt", "sqp", "rti")}


def _observer(sc: ArmScenario) -> GauthierObserver | None:
    return GauthierObserver(sc.model, sc.theta, sc.x_hat0) if sc.observer else None


@dataclass(frozen=True)
class ComputedTorqueScenario(ArmScenario):
    """The arm scenario with computed torque; ``Kp``/``Kd``/``Ki`` None: matched to h."""

    Kp: tuple[float, float] | None = None
    Kd: tuple[float, float] | None = None
    Ki: tuple[float, float] | None = None

    def law(self) -> ComputedTorqueLaw:  # type: ignore[override]
        if self.Kp is None and self.Kd is None and self.Ki is None:
            return ComputedTorqueLaw.matching(self.model, self.h, self.Q1, self.Q0, self.tau_max)
        if self.Kp is None or self.Kd is None:
            raise ParameterError("give both Kp and Kd, or neither (gains matched to h)")
        return ComputedTorqueLaw(self.model, self.Kp, self.Kd, self.Ki, self.tau_max)

    def controller(self) -> ComputedTorqueController:  # type: ignore[override]
        return ComputedTorqueController(self.law(), self.Ts, _observer(self))


@dataclass(frozen=True)
class NmpcScenario(ArmScenario):
    """The arm scenario with on-line NMPC (needs casadi); no integral action."""

    solver: str = "ipopt"
    N: int = 10
    moves: int = 1
    rk4_steps: int = 1

    def law(self):  # type: ignore[override]
        from .nmpc import ArmNmpc

        if self.Q0 is not None:
            raise ParameterError("NMPC has no integral action; use a preset without Q0")
        return ArmNmpc(self.model, self.h, self.Q1, self.Q2, self.R, self.N, self.moves,
                       self.solver, self.tau_max, self.rk4_steps)

    def controller(self):  # type: ignore[override]
        from .nmpc import NmpcController

        return NmpcController(self.law(), self.Ts, _observer(self))


@dataclass(frozen=True)
class KanayamaScenario(UnicycleScenario):
    """The unicycle scenario with Kanayama's law; ``d_law`` as in :class:`KanayamaLaw`."""

    Kx: float = KANAYAMA_GAINS[0]
    Ky: float = KANAYAMA_GAINS[1]
    Ktheta: float = KANAYAMA_GAINS[2]
    d_law: float = 0.0

    def law(self) -> KanayamaLaw:  # type: ignore[override]
        return KanayamaLaw(self.Kx, self.Ky, self.Ktheta, self.d_law, self.u_max)

    def controller(self) -> KanayamaController:  # type: ignore[override]
        return KanayamaController(self.law(), self.Ts)


def peer_of(sc: ArmScenario | UnicycleScenario, controller: str, **options):
    """The scenario ``sc`` with ``controller`` in place of the paper's law.

    ``options`` set the peer's own fields (``Kp``, ``solver``, ``d_law``...).
    """
    controller = DEPRECATED_NAMES.get(controller, controller)
    base = {f.name: getattr(sc, f.name) for f in fields(sc)}
    if isinstance(sc, ArmScenario):
        if controller == "npc":
            cls, extra = ArmScenario, {}
        elif controller == "computed_torque":
            cls, extra = ComputedTorqueScenario, {}
        elif controller.startswith("nmpc_") and controller in ARM_PEERS:
            cls, extra = NmpcScenario, {"solver": controller[5:]}
        else:
            raise ParameterError(f"arm controller must be one of {ARM_PEERS}, got {controller!r}")
    elif isinstance(sc, UnicycleScenario):
        if controller not in UNICYCLE_PEERS:
            raise ParameterError(f"unicycle controller must be one of {UNICYCLE_PEERS}, "
                                 f"got {controller!r}")
        cls, extra = (UnicycleScenario, {}) if controller == "npc" else (KanayamaScenario, {})
    else:
        raise TypeError(f"not a scenario: {type(sc).__name__}")
    names = {f.name for f in fields(cls)}
    own = {k: v for k, v in base.items() if k in names}
    unknown = set(options) - names
    if unknown:
        raise ParameterError(f"{cls.__name__} has no field(s) {', '.join(sorted(unknown))}")
    return cls(**{**own, **extra, **options, "name": f"{sc.name}/{controller}"})
