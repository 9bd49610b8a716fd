"""Steady residual of the unicycle law (30) under the literal reading of (29).

With (29) read literally the reference moves with ``G_bar`` (no d terms) while the plant
(28) moves with ``G`` (with them): the reference's velocity has a component outside the
range of ``G(theta)`` whenever ``d w_ref != 0``, and the closed loop settles on a
relative equilibrium with a constant error in the reference's frame instead of zero
(erratum 7, docs/derivation.md section 9).  This module computes that equilibrium from
the continuous-time law with ``R = 0``, and its leading-order closed form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import fsolve

from .errors import ParameterError, require_nonnegative, require_positive

__all__ = ["LiteralResidual", "literal_residual"]


@dataclass(frozen=True)
class LiteralResidual:
    """Relative equilibrium of (28) + (30) tracking the literal (29).

    Attributes
    ----------
    along, cross : float
        Position error ``Z - Z_ref`` in the reference's frame (along its heading and to
        its left), m.
    e_theta : float
        Heading error ``theta - theta_ref``, rad.
    v : float
        The plant's steady linear speed, m/s.
    e_r : float
        Euclidean position error ``hypot(along, cross)``, m.
    leading_order : float
        ``(q_theta / q_p) asin(d w_ref / v_ref) / d`` (``w_ref / v_ref`` times
        ``q_theta / q_p`` as d -> 0), the closed form of ``e_r`` for small ``h w_ref``.
    """

    along: float
    cross: float
    e_theta: float
    v: float
    e_r: float
    leading_order: float


def literal_residual(h: float, q_p: float, q_theta: float, d: float, v_ref: float,
                     w_ref: float) -> LiteralResidual:
    """Steady error of law (30) (``R = 0``) on (28) tracking the literal reference (29).

    In the reference's frame the error ``(a, b, phi)`` (along, cross, heading) is constant;
    the plant's velocity ``G(theta) U`` equals ``Z_ref_dot + e_dot`` (eq. (28)) with
    ``e_dot = (-w_ref b, w_ref a, 0)``, and law (30) with R = 0 makes
    ``G^T Q (e_dot + 3/(2h) e) = 0`` (the minimiser of (6)).  Four equations in
    ``(a, b, phi, v)``, solved by Newton's method from the leading-order solution.

    Parameters
    ----------
    h : float
        Horizon of (30), s.
    q_p, q_theta : float
        Diagonal of Q on the position (both axes) and on the heading.
    d : float
        Off-axis distance of the plant (28) and of the law's model, m.
    v_ref, w_ref : float
        Speeds of the reference (29).

    Returns
    -------
    LiteralResidual
    """
    require_positive("h", h)
    require_positive("q_p", q_p)
    require_positive("q_theta", q_theta)
    require_nonnegative("d", d)
    require_positive("v_ref", v_ref)
    k = 1.5 / h  # 3/(2h): the law's error gain with R = 0
    r = q_theta / q_p
    w = w_ref

    def equations(z):
        a, b, phi, v = z
        c, s = math.cos(phi), math.sin(phi)
        ea, eb = -w * b + k * a, w * a + k * b  # (e_dot + k e), position part
        return [
            v_ref - w * b - (v * c - w * d * s),  # along: (28) = Z_ref_dot + e_dot
            w * a - (v * s + w * d * c),  # cross
            (c * ea + s * eb) / k,  # G^T Q (e_dot + k e), first column, / (q_p k)
            (-d * s * ea + d * c * eb) / k + r * phi,  # second column
        ]

    lead = r * math.asin(min(1.0, d * abs(w) / v_ref)) / d if d > 0 else r * abs(w) / v_ref
    guess = [0.0, math.copysign(lead, w), -math.asin(min(1.0, d * w / v_ref)), v_ref]
    z, _, ier, msg = fsolve(equations, guess, full_output=True, xtol=1e-13)
    if ier != 1 or max(abs(f) for f in equations(z)) > 1e-9:
        raise ParameterError(f"no relative equilibrium found for the literal reading: {msg}")
    a, b, phi, v = (float(x) for x in z)
    return LiteralResidual(a, b, phi, v, float(np.hypot(a, b)), lead)
