"""The arm's closed loop with integral action, linearised at its set point (Section 2.3).

Law (23) drives the integral error e0 = ∫ (q − q_ref) dt, so a loop that settles does
so at q = q_ref whatever the mismatch; how fast it gets there is set by the loop's
slowest eigenvalues, which the paper does not give. Here they are computed for any
:class:`~taylor_npc.control.scenarios.ArmScenario`: the continuous-time loop

    plant (31) with its true parameters (mismatch and smoothed friction),
    observer (33) on the nominal model, fed y = q (or measured velocities),
    law (23) at the estimate, with ė0 = q − q_ref,

at the constant reference q_ref = (A, A) (the step's final value, both joints), its
equilibrium z* (found by Newton's method from z = (q_ref, 0, q_ref, 0, 0)) and the
Jacobian there by central differences. Sampling at Ts = 1 ms is left out: it moves
poles of a few 0.1 1/s by a relative Ts·|λ| ≈ 1e-4 (docs/derivation.md section 10).
docs/derivation.md section 7 compares these eigenvalues with the decay measured in the
archived runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.optimize import fsolve

from .arm_model import ArmModel
from .errors import ParameterError
from .observer import GauthierObserver

__all__ = ["LoopPoles", "closed_loop_rhs", "linearised_poles"]


def closed_loop_rhs(scenario) -> tuple[Callable[[np.ndarray], np.ndarray], int]:
    """The loop's right-hand side z_dot = F(z) at the constant final reference.

    Returns
    -------
    F : callable
        State z = (q1, q2, q1_dot, q2_dot, [q_hat1, q_hat2, q_dot_hat1, q_dot_hat2,]
        e0_1, e0_2); the estimate only with the observer.
    n : int
        Length of z (10 with the observer, 6 without).
    """
    sc = scenario
    if sc.Q0 is None:
        raise ParameterError("the integral loop needs Q0 (law (23))")
    if sc.reference.reading != "bounded":
        raise ParameterError("the printed reference grows without bound (erratum 2): no set point")
    plant = ArmModel(sc.plant)
    law = sc.law()
    observer = GauthierObserver(sc.model, sc.theta) if sc.observer else None
    A = float(sc.reference.amplitude)
    q_ref, zero = [A, A], [0.0, 0.0]

    def F(z: np.ndarray) -> np.ndarray:
        x = [float(v) for v in z[:4]]
        if observer is not None:
            x_hat = [float(v) for v in z[4:8]]
            e0 = [float(v) for v in z[8:10]]
        else:
            x_hat, e0 = x, [float(v) for v in z[4:6]]
        tau = law.torque(x_hat, q_ref, zero, zero, e0)  # Eq. (23)
        dx = plant.rhs(x, tau)  # Eq. (31)
        de0 = [x[0] - q_ref[0], x[1] - q_ref[1]]  # e0 integrates the measured error (section 7)
        if observer is None:
            return np.array(dx + de0)
        return np.array(dx + observer.rhs(x_hat, x[:2], tau) + de0)  # Eq. (33)

    return F, (10 if observer is not None else 6)


@dataclass(frozen=True)
class LoopPoles:
    """Eigenvalues of the linearised loop, slowest (largest real part) first.

    Attributes
    ----------
    eigenvalues : ndarray of complex
    q2_share : ndarray of float
        Per eigenvalue, |v_q2| / (|v_q1| + |v_q2|) of its eigenvector: how much the mode
        moves joint 2 rather than joint 1.
    equilibrium : ndarray
        z* (the estimate at z* carries the observer's model bias under mismatch).
    residual : float
        max |F(z*)|.
    """

    eigenvalues: np.ndarray
    q2_share: np.ndarray
    equilibrium: np.ndarray
    residual: float

    def slowest(self, joint2: bool = False) -> complex:
        """The slowest eigenvalue; with ``joint2`` the slowest of the modes that move
        joint 2 more than joint 1."""
        for lam, share in zip(self.eigenvalues, self.q2_share):
            if not joint2 or share > 0.5:
                return complex(lam)
        raise ValueError("no mode moves joint 2 more than joint 1")


def linearised_poles(scenario, rel_step: float = 1e-6) -> LoopPoles:
    """Eigenvalues of the loop of :func:`closed_loop_rhs`, linearised at its equilibrium.

    Parameters
    ----------
    scenario : ArmScenario
        With ``Q0`` (law (23)); any mismatch, friction, observer and coefficients.
    rel_step : float
        Relative step of the central differences.

    Returns
    -------
    LoopPoles
    """
    F, n = closed_loop_rhs(scenario)
    A = float(scenario.reference.amplitude)
    z0 = np.zeros(n)
    z0[:2] = A
    if n == 10:
        z0[4:6] = A
    z, _, _, msg = fsolve(F, z0, xtol=1e-13, full_output=True)
    residual = float(np.max(np.abs(F(z))))
    if residual > 1e-8:
        raise ParameterError(f"no equilibrium of the integral loop found ({msg.strip()}; "
                             f"max |F| = {residual:.3g})")
    J = np.empty((n, n))
    for i in range(n):
        dz = np.zeros(n)
        dz[i] = rel_step * max(1.0, abs(z[i]))
        J[:, i] = (F(z + dz) - F(z - dz)) / (2.0 * dz[i])
    lam, V = np.linalg.eig(J)
    order = np.argsort(-lam.real, kind="stable")
    lam, V = lam[order], V[:, order]
    share = np.abs(V[1]) / (np.abs(V[0]) + np.abs(V[1]))
    return LoopPoles(lam, share, z, residual)
