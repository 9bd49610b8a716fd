"""Reference trajectories: the unicycle's circle (29) and the arm's smoothed step.

Unicycle: (29) as printed (``reading='literal'``, the default) or as the off-axis
point of a reference unicycle (``reading='offset'``), erratum 7.

Arm (Section 3.2): the set-point ``r(t)`` passes through the second-order
prefilter ``w^2 / (s^2 + 2 xi w s + w^2)``, one per joint.  The printed
``r(t) = 1.5 (1 - exp(-5t)) (1 + 5t)`` grows without bound (erratum 2); the
default is the bounded reading ``1.5 (1 - exp(-5t) (1 + 5t))``.  Both are
sums of ``{1, t, e^{-5t}, t e^{-5t}}``, so the set-point generator and the
prefilter form one linear system that is evaluated exactly with a matrix
exponential: q_ref, q_dot_ref and q_ddot_ref are consistent to rounding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from .errors import ParameterError, require_nonnegative, require_positive
from .matrix_exp import expm  # numpy only: FMUs carry no scipy

__all__ = ["UnicycleReference", "ArmReference", "STEP_READINGS", "UNICYCLE_READINGS"]

#: Coefficients of r(t) on the basis [1, t, exp(-a t), t exp(-a t)], per unit amplitude.
STEP_READINGS = {
    "bounded": (1.0, 0.0, -1.0, -1.0),  # 1 - e^{-at}(1 + a t): a t e^{-at} scaled below
    "printed": (1.0, 1.0, -1.0, -1.0),  # (1 - e^{-at})(1 + a t)
}


#: Readings of the unicycle reference (29) (erratum 7, docs/derivation.md section 9).
UNICYCLE_READINGS = ("literal", "offset")


@dataclass(frozen=True)
class UnicycleReference:
    """The reference unicycle (29): constant ``v_ref``, ``w_ref`` from a pose.

    The paper does not give the reference's initial pose (erratum 7); the
    default starts it at the origin heading along x.

    Parameters
    ----------
    v_ref, w_ref : float
        Constant speeds of (29), m/s and rad/s (paper: 15, 4).
    x0, y0, theta0 : float
        Initial reference pose (not printed).
    reading : {'literal', 'offset'}
        ``'literal'``: (29) as printed, ``Z_ref_dot = G_bar(theta_ref) U_ref`` with the
        G of (28) without its d terms (the default).  ``'offset'``: the reference is the
        off-axis point of a reference unicycle, ``Z_ref_dot = G(theta_ref) U_ref`` with
        the d terms of (28) at distance ``d``; only this reading can be tracked with zero
        residual by the plant (28) (docs/derivation.md, section 9).
    d : float
        Off-axis distance of the reference unicycle, m (used by ``'offset'`` only;
        paper's plant: 0.5).
    """

    v_ref: float = 15.0  # m/s
    w_ref: float = 4.0  # rad/s
    x0: float = 0.0
    y0: float = 0.0
    theta0: float = 0.0
    reading: str = "literal"
    d: float = 0.5

    def __post_init__(self) -> None:
        for name in ("v_ref", "w_ref", "x0", "y0", "theta0", "d"):
            if not math.isfinite(getattr(self, name)):
                raise ParameterError(f"{name} must be finite")
        if self.reading not in UNICYCLE_READINGS:
            raise ParameterError(f"reading must be one of {list(UNICYCLE_READINGS)}, got {self.reading!r}")
        require_nonnegative("d", self.d)

    def evaluate(self, t: float) -> tuple[list[float], list[float]]:
        """``(Z_ref(t), Z_ref_dot(t))`` by integrating (29) in closed form."""
        v, w = self.v_ref, self.w_ref
        th0 = self.theta0
        th = th0 + w * t
        if w != 0.0:
            x = self.x0 + v / w * (math.sin(th) - math.sin(th0))
            y = self.y0 - v / w * (math.cos(th) - math.cos(th0))
        else:
            x = self.x0 + v * t * math.cos(th)
            y = self.y0 + v * t * math.sin(th)
        c, s = math.cos(th), math.sin(th)
        if self.reading == "offset":
            # Z_ref_dot = G(theta_ref) U_ref with the d terms of (28):
            # integral of -d w sin(th) is d (cos th - cos th0), of d w cos(th) is d (sin th - sin th0)
            dd = self.d
            x += dd * (c - math.cos(th0))
            y += dd * (s - math.sin(th0))
            return [x, y, th], [v * c - dd * w * s, v * s + dd * w * c, w]  # Eq. (28) applied to (29)
        return [x, y, th], [v * c, v * s, w]  # Eq. (29)


@dataclass(frozen=True)
class ArmReference:
    """Set-point ``r(t)`` through the prefilters of Section 3.2, per joint.

    Parameters
    ----------
    amplitude : float
        Final value of the bounded set-point, rad (paper: 1.5).
    a : float
        Rate of the set-point, 1/s (paper: 5).
    xi : float
        Damping of both prefilters (paper: 1).
    w1, w2 : float
        Natural frequencies of the prefilters, rad/s (paper: 10).
    reading : {'bounded', 'printed'}
        Which reading of the printed r(t) (erratum 2).
    """

    amplitude: float = 1.5
    a: float = 5.0
    xi: float = 1.0
    w1: float = 10.0
    w2: float = 10.0
    reading: str = "bounded"

    def __post_init__(self) -> None:
        require_positive("a", self.a)
        require_nonnegative("xi", self.xi)
        require_positive("w1", self.w1)
        require_positive("w2", self.w2)
        if not math.isfinite(self.amplitude):
            raise ParameterError("amplitude must be finite")
        if self.reading not in STEP_READINGS:
            raise ParameterError(f"reading must be one of {sorted(STEP_READINGS)}, got {self.reading!r}")

    def _system(self) -> tuple[np.ndarray, np.ndarray]:
        """Linear system ``X' = A X`` with X = [basis(4), q1, q1_dot, q2, q2_dot]."""
        a = self.a
        A = np.zeros((8, 8))
        A[1, 0] = 1.0  # d/dt t = 1
        A[2, 2] = -a  # d/dt e = -a e
        A[3, 2], A[3, 3] = 1.0, -a  # d/dt (t e) = e - a t e
        c0, c1, c2, c3 = STEP_READINGS[self.reading]
        c = self.amplitude * np.array([c0, c1 * a, c2, c3 * a])  # r = c . basis
        for j, w in enumerate((self.w1, self.w2)):
            iq = 4 + 2 * j
            A[iq, iq + 1] = 1.0
            # q_ddot = w^2 (r - q) - 2 xi w q_dot
            A[iq + 1, :4] = w * w * c
            A[iq + 1, iq] = -w * w
            A[iq + 1, iq + 1] = -2.0 * self.xi * w
        X0 = np.zeros(8)
        X0[0] = 1.0
        X0[2] = 1.0  # e^{-a 0} = 1, t e^{-a t} = 0 at t = 0
        return A, X0

    def setpoint(self, t: float) -> float:
        """r(t) of Section 3.2 in the selected reading."""
        e = math.exp(-self.a * t)
        c0, c1, c2, c3 = STEP_READINGS[self.reading]
        return self.amplitude * (c0 + c1 * self.a * t + c2 * e + c3 * self.a * t * e)

    def evaluate(self, t: float) -> tuple[list[float], list[float], list[float]]:
        """``(q_ref, q_dot_ref, q_ddot_ref)`` at time ``t``, each of length 2."""
        A, X0 = self._system()
        return self._outputs(A, expm(A * t) @ X0)

    def sampler(self, Ts: float) -> "ArmReferenceSampler":
        """Exact evaluation on the grid ``k Ts``, one 8x8 product a sample."""
        return ArmReferenceSampler(self, Ts)

    @staticmethod
    def _outputs(A: np.ndarray, X: np.ndarray):
        Xd = (A @ X).tolist()
        X = X.tolist()
        return [X[4], X[6]], [X[5], X[7]], [Xd[5], Xd[7]]


class ArmReferenceSampler:
    """Evaluates an :class:`ArmReference` at ``t = k Ts`` by exact propagation.

    ``X_k = Phi X_(k-1)`` with ``Phi = expm(A Ts)``; every ``X_k`` is computed
    once and kept, so the value at sample k does not depend on the order of
    the calls (a rolled-back co-simulation sees the same reference).
    """

    def __init__(self, ref: ArmReference, Ts: float):
        require_positive("Ts", Ts)
        self.A, X0 = ref._system()
        self.Phi = expm(self.A * Ts)
        self.Ts = Ts
        self._X = [X0]

    def at(self, k: int):
        """Reference at sample ``k >= 0``."""
        X = self._X
        while len(X) <= k:
            X.append(self.Phi @ X[-1])
        return ArmReference._outputs(self.A, X[k])


class ArmReferenceEvaluator:
    """Evaluates an :class:`ArmReference` along increasing times, exactly and fast.

    Moving from ``t`` to ``t + dt`` multiplies the state by ``expm(A dt)``,
    computed once per distinct ``dt`` and kept; any other time is evaluated
    directly.  The cache is keyed by the exact float ``dt`` (not a rounded
    one), so the values depend only on ``(t, X)`` and the requested times, not
    on which ``dt`` happened to be cached first: a caller that rolls back (an
    FMU's get/set state, possibly into a fresh evaluator) reproduces the same
    values bit for bit.
    """

    def __init__(self, ref: ArmReference):
        self.A, self.X0 = ref._system()
        self._phi: dict[float, np.ndarray] = {}
        self.t = 0.0
        self.X = self.X0.copy()

    def at(self, t: float):
        """``(q_ref, q_dot_ref, q_ddot_ref)`` at ``t``."""
        dt = t - self.t
        if dt != 0.0:
            if dt > 0.0:
                phi = self._phi.get(dt)
                if phi is None:
                    # t += dt in a master gives a few float variants of one dt
                    if len(self._phi) > 64:
                        self._phi.clear()
                    phi = self._phi[dt] = expm(self.A * dt)
                self.X = phi @ self.X
            else:
                self.X = expm(self.A * t) @ self.X0
            self.t = t
        return ArmReference._outputs(self.A, self.X)

    def get_state(self) -> tuple:
        return (self.t, self.X.copy())

    def set_state(self, state: tuple) -> None:
        self.t, X = state
        self.X = np.array(X, dtype=float)
