"""Sampled controllers: a law, its discrete-time state and the observer.

Each controller is called once per sample period ``Ts`` with the
measurement and the reference and returns the input to hold until the next
sample (zero-order hold).  The same objects run inside the controller FMUs
and in the core simulator.
"""

from __future__ import annotations

from typing import Sequence

from .errors import require_finite, require_positive
from .law_arm import ArmLaw
from .law_unicycle import UnicycleLaw
from .observer import GauthierObserver

__all__ = ["ArmController", "UnicycleController", "tracking_error"]


def tracking_error(x: Sequence[float], q_ref: Sequence[float], qd_ref: Sequence[float]) -> list[float]:
    """``[e1, e2] = [q - q_ref, q_dot - q_dot_ref]`` of a state ``x = [q, q_dot]``."""
    return [x[0] - q_ref[0], x[1] - q_ref[1], x[2] - qd_ref[0], x[3] - qd_ref[1]]


class ArmController:
    """Law (11)/(23) sampled at ``Ts``, with the observer (33) or measured velocities.

    Discrete-time state: the estimate ``x_hat``, the integral error ``e0``
    (rectangle rule ``e0 <- e0 + Ts (q - q_ref)`` on the measured position,
    docs/derivation.md) and, with the
    observer, the previous measurement and torque, over whose interval the
    observer is integrated when the next measurement arrives.

    Parameters
    ----------
    law : ArmLaw
    Ts : float
        Sample period, s.
    observer : GauthierObserver or None
        None: the measurement holds velocities too, ``y = [q, q_dot]``.
    """

    def __init__(self, law: ArmLaw, Ts: float, observer: GauthierObserver | None = None):
        self.law = law
        self.Ts = require_positive("Ts", Ts)
        self.observer = observer
        self.reset()

    def reset(self) -> None:
        self.x_hat = list(self.observer.x_hat0) if self.observer else [0.0, 0.0, 0.0, 0.0]
        self.e0 = [0.0, 0.0]
        self.e = [0.0, 0.0, 0.0, 0.0]
        self.y_prev: list[float] | None = None
        self.y_hist: list[list[float]] = []  # past measurements, oldest first (interpolation)
        self.tau_prev = [0.0, 0.0]

    def evaluate(
        self, y: Sequence[float], q_ref: Sequence[float], qd_ref: Sequence[float], qdd_ref: Sequence[float]
    ) -> tuple[list[float], list[float], list[float]]:
        """Torque for the sample now, without changing the state.

        ``y`` is ``[q1, q2]`` with the observer, ``[q1, q2, q1_dot, q2_dot]``
        without.  With the observer, the estimate at this sample is the
        observer integrated over the last period up to this measurement.

        Returns
        -------
        tau : list of 2 floats
            Torque of law (11)/(23), N m.
        x : list of 4 floats
            The state it was computed from (``x_hat``, or ``y``).
        e : list of 4 floats
            Tracking error ``[e1, e2]`` of ``x`` (positions, then velocities).
        """
        x = self.estimate(y, q_ref, qd_ref, qdd_ref)
        tau = self.law.torque(x, q_ref, qd_ref, qdd_ref, self.e0 if self.law.integral else None)
        return tau, x, tracking_error(x, q_ref, qd_ref)

    def estimate(
        self, y: Sequence[float], q_ref: Sequence[float], qd_ref: Sequence[float], qdd_ref: Sequence[float]
    ) -> list[float]:
        """The state the law uses at this sample (checks every input; changes nothing).

        With the observer: (33) integrated over the last period up to ``y``; without: ``y``.
        """
        require_finite("y", y)
        require_finite("q_ref", q_ref)
        require_finite("q_dot_ref", qd_ref)
        require_finite("q_ddot_ref", qdd_ref)
        if self.observer is None:
            return [float(v) for v in y[:4]]
        if self.y_prev is None:
            return list(self.x_hat)
        hist = self.y_hist[-(self.observer.history - 1):] + [[float(y[0]), float(y[1])]]
        return self.observer.advance_history(self.x_hat, hist, self.tau_prev, self.Ts)

    def advance(self, y: Sequence[float], tau: Sequence[float], x: Sequence[float], e: Sequence[float]) -> None:
        """Commit the sample ``(tau, x, e) = evaluate(y, ...)``: the state moves on by ``Ts``."""
        self.x_hat = list(x)
        self.e = list(e)
        if self.law.integral:
            # e0 integrates the measured position error y - q_ref = (y - x) + e1: the
            # estimate carries the observer's model bias under mismatch (docs/derivation.md).
            self.e0 = [
                self.e0[0] + self.Ts * (y[0] - x[0] + e[0]),
                self.e0[1] + self.Ts * (y[1] - x[1] + e[1]),
            ]
        if self.observer is not None:
            self.y_prev = [float(y[0]), float(y[1])]
            self.y_hist = (self.y_hist + [self.y_prev])[-(self.observer.history - 1):]
        self.tau_prev = list(tau)

    def step(
        self, y: Sequence[float], q_ref: Sequence[float], qd_ref: Sequence[float], qdd_ref: Sequence[float]
    ) -> list[float]:
        """:meth:`evaluate`, then :meth:`advance`: the torque to hold for this period."""
        tau, x, e = self.evaluate(y, q_ref, qd_ref, qdd_ref)
        self.advance(y, tau, x, e)
        return tau

    def get_state(self) -> tuple:
        y_prev = None if self.y_prev is None else tuple(self.y_prev)
        return (tuple(self.x_hat), tuple(self.e0), tuple(self.e), y_prev, tuple(self.tau_prev),
                tuple(tuple(v) for v in self.y_hist))

    def set_state(self, state: tuple) -> None:
        x_hat, e0, e, y_prev, tau_prev, *rest = state
        self.y_hist = [list(v) for v in rest[0]] if rest else ([] if y_prev is None else [list(y_prev)])
        self.x_hat, self.e0, self.e = list(x_hat), list(e0), list(e)
        self.y_prev = None if y_prev is None else list(y_prev)
        self.tau_prev = list(tau_prev)


class UnicycleController:
    """Law (30) sampled at ``Ts``; it has no discrete-time state."""

    def __init__(self, law: UnicycleLaw, Ts: float):
        self.law = law
        self.Ts = require_positive("Ts", Ts)
        self.reset()

    def reset(self) -> None:
        self.e = [0.0, 0.0, 0.0]

    def evaluate(
        self, Z: Sequence[float], Z_ref: Sequence[float], Z_ref_dot: Sequence[float]
    ) -> tuple[list[float], list[float]]:
        """``(U, e)`` for the sample now, without changing the state."""
        require_finite("Z", Z)
        require_finite("Z_ref", Z_ref)
        require_finite("Z_ref_dot", Z_ref_dot)
        e = [Z[0] - Z_ref[0], Z[1] - Z_ref[1], Z[2] - Z_ref[2]]
        return self.law.control(Z, Z_ref, Z_ref_dot), e

    def step(self, Z: Sequence[float], Z_ref: Sequence[float], Z_ref_dot: Sequence[float]) -> list[float]:
        U, self.e = self.evaluate(Z, Z_ref, Z_ref_dot)
        return U

    def get_state(self) -> tuple:
        return (tuple(self.e),)

    def set_state(self, state: tuple) -> None:
        self.e = list(state[0])
