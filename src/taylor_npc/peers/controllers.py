"""Sampled peer controllers, with the convention of :mod:`taylor_npc.control.controllers`.

``evaluate`` (pure: the input for the sample now), ``advance`` (commit it), ``step``
(both), ``get_state`` / ``set_state``.  Computed torque shares the arm controller's
sampling, observer (33) and integral state with law (11)/(23): only the law differs.
"""

from __future__ import annotations

import time
from dataclasses import fields
from typing import Any, Sequence

from ..control.controllers import ArmController, UnicycleController
from .computed_torque import ComputedTorqueLaw
from .kanayama import KanayamaLaw
from ..control.observer import GauthierObserver
from ..control.simulate import SimResult, simulate

__all__ = ["ComputedTorqueController", "KanayamaController", "TimedController", "simulate_timed"]


class ComputedTorqueController(ArmController):
    """Computed torque sampled at ``Ts``, with the observer (33) or measured velocities.

    Parameters
    ----------
    law : ComputedTorqueLaw
    Ts : float
        Sample period, s.
    observer : GauthierObserver or None
        As in :class:`taylor_npc.control.controllers.ArmController`.
    """

    def __init__(self, law: ComputedTorqueLaw, Ts: float, observer: GauthierObserver | None = None):
        if not isinstance(law, ComputedTorqueLaw):
            raise TypeError(f"law must be a ComputedTorqueLaw, got {type(law).__name__}")
        super().__init__(law, Ts, observer)


class KanayamaController(UnicycleController):
    """Kanayama's law sampled at ``Ts``; it has no discrete-time state but the last error."""

    def __init__(self, law: KanayamaLaw, Ts: float):
        if not isinstance(law, KanayamaLaw):
            raise TypeError(f"law must be a KanayamaLaw, got {type(law).__name__}")
        super().__init__(law, Ts)  # type: ignore[arg-type]

    def advance(self, U: Sequence[float], e: Sequence[float]) -> None:
        """Commit the sample ``(U, e) = evaluate(...)``."""
        self.e = list(e)

    def step(self, Z: Sequence[float], Z_ref: Sequence[float], Z_ref_dot: Sequence[float]) -> list[float]:
        U, e = self.evaluate(Z, Z_ref, Z_ref_dot)
        self.advance(U, e)
        return U


class TimedController:
    """Wraps a sampled controller and records the wall time of every :meth:`step`.

    Every other attribute is the wrapped controller's, so the core simulator runs it
    unchanged.  ``times`` holds seconds per step (``time.perf_counter``).
    """

    def __init__(self, controller: Any):
        self.__dict__["_inner"] = controller
        self.__dict__["times"] = []

    def step(self, *args: Any) -> list[float]:
        t0 = time.perf_counter()
        out = self._inner.step(*args)
        self.times.append(time.perf_counter() - t0)
        return out

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    def __setattr__(self, name: str, value: Any) -> None:
        setattr(self._inner, name, value)


def simulate_timed(sc) -> tuple[SimResult, list[float]]:
    """:func:`taylor_npc.control.simulate.simulate` with the wall time of every controller step."""
    base = type(sc)
    made: list[TimedController] = []

    class Timed(base):  # type: ignore[misc, valid-type]
        def controller(self):
            made.append(TimedController(base.controller(self)))
            return made[-1]

    res = simulate(Timed(**{f.name: getattr(sc, f.name) for f in fields(sc)}))
    res.info["n_failed"] = int(getattr(made[0], "n_failed", 0)) if made else 0
    return res, (made[0].times if made else [])
