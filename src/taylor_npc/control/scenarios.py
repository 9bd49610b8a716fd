"""Scenario descriptions: everything one closed-loop run needs, as plain data.

A scenario is a frozen dataclass of numbers; :meth:`build` turns it into the
objects (law, observer, controller, plant, reference) that the simulator and
the FMUs use.  Presets (:mod:`taylor_npc.control.presets`) are named scenarios.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any

from .arm_model import ArmModel, ArmParameters
from .controllers import ArmController, UnicycleController
from .errors import ParameterError
from .law_arm import ArmLaw
from .law_unicycle import UnicycleLaw
from .observer import GauthierObserver
from .plant import PlantIntegrator
from .references import ArmReference, UnicycleReference
from .unicycle_model import UnicycleParameters, rhs as unicycle_rhs

__all__ = ["ArmScenario", "UnicycleScenario"]


def _pair(v) -> tuple[float, float]:
    if isinstance(v, (int, float)):
        return (float(v), float(v))
    return tuple(float(x) for x in v)  # type: ignore[return-value]


@dataclass(frozen=True)
class ArmScenario:
    """The two-link arm tracking the prefiltered step (Section 3.2).

    Weights are given by their diagonals (``Q1 = diag(Q1)``), which is how
    the paper states them.
    """

    name: str = "arm"
    plant: ArmParameters = field(default_factory=ArmParameters)
    model: ArmParameters = field(default_factory=ArmParameters)
    h: float = 0.01
    Q1: tuple[float, float] = (2e2, 2e2)
    Q2: tuple[float, float] = (2e2, 2e2)
    R: tuple[float, float] = (1e-8, 1e-8)
    Q0: tuple[float, float] | None = None
    coefficients: str = "exact"
    method: str = "horizon"
    tau_max: tuple[float, float] | None = None
    observer: bool = True
    theta: float = 50.0
    observer_substeps: int = 0
    observer_interpolation: str = "linear"
    x_hat0: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    x0: tuple[float, float, float, float] = (0.1, 0.1, 0.0, 0.0)
    reference: ArmReference = field(default_factory=ArmReference)
    Ts: float = 1e-3
    t_final: float = 3.0
    rtol: float = 1e-8
    atol: float = 1e-10

    kind = "arm"

    def law(self) -> ArmLaw:
        return ArmLaw(
            self.model, self.h, self.Q1, self.Q2, self.R, self.Q0, self.coefficients, self.method, self.tau_max
        )

    def controller(self) -> ArmController:
        obs = (GauthierObserver(self.model, self.theta, self.x_hat0, self.observer_substeps,
                                self.observer_interpolation) if self.observer else None)
        return ArmController(self.law(), self.Ts, obs)

    def plant_integrator(self) -> PlantIntegrator:
        return PlantIntegrator(ArmModel(self.plant).rhs, self.x0, self.rtol, self.atol)

    def with_(self, **changes: Any) -> "ArmScenario":
        """A copy with top-level fields or ``plant.<name>`` / ``reference.<name>`` changed."""
        return _with(self, changes)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class UnicycleScenario:
    """The unicycle tracking the circle (Section 3.1)."""

    name: str = "unicycle"
    plant: UnicycleParameters = field(default_factory=UnicycleParameters)
    d_model: float = 0.5
    h: float = 0.01
    Q: tuple[float, float, float] = (1e4, 1e4, 1e4)
    R: tuple[float, float] = (1e-7, 1e-7)
    u_max: tuple[float, float] | None = None
    wrap_angle: bool = False
    x0: tuple[float, float, float] = (0.0, 4.0, -math.pi)
    reference: UnicycleReference = field(default_factory=UnicycleReference)
    Ts: float = 1e-3
    t_final: float = 3.0
    rtol: float = 1e-8
    atol: float = 1e-10

    kind = "unicycle"

    def law(self) -> UnicycleLaw:
        return UnicycleLaw(self.h, self.Q, self.R, self.d_model, self.u_max, self.wrap_angle)

    def controller(self) -> UnicycleController:
        return UnicycleController(self.law(), self.Ts)

    def plant_integrator(self) -> PlantIntegrator:
        d = self.plant.d
        return PlantIntegrator(lambda x, u: unicycle_rhs(x, u, d), self.x0, self.rtol, self.atol)

    def with_(self, **changes: Any) -> "UnicycleScenario":
        return _with(self, changes)

    def to_dict(self) -> dict:
        return asdict(self)


def _with(scenario, changes: dict):
    """Apply ``{'h': 0.02, 'plant.delta_m2': 5.0, ...}`` to a scenario."""
    top: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    names = {f for f in scenario.__dataclass_fields__}
    for key, value in changes.items():
        head, _, tail = key.partition(".")
        if head not in names:
            raise ParameterError(f"{type(scenario).__name__} has no field {head!r}")
        if tail:
            nested.setdefault(head, {})[tail] = value
        else:
            top[head] = value
    for head, sub in nested.items():
        obj = top.get(head, getattr(scenario, head))
        fields_ = getattr(obj, "__dataclass_fields__", {})
        for k in sub:
            if k not in fields_:
                raise ParameterError(f"{head} has no field {k!r}")
        top[head] = replace(obj, **sub)
    return replace(scenario, **top)
