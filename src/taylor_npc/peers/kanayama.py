"""Kanayama's tracking controller for the unicycle: the standard peer of law (30).

With the posture error in the robot frame (Kanayama et al., 1990, eq. (3))

    p_e = [x_e, y_e, theta_e]^T = T(theta) (Z_ref - Z),
    T(theta) = [[cos, sin, 0], [-sin, cos, 0], [0, 0, 1]],

the law (their eq. (5)) is

    v = v_ref cos(theta_e) + Kx x_e
    w = w_ref + v_ref (Ky y_e + Ktheta sin(theta_e)).

The reference speeds are read from the same inputs as law (30) takes:
``v_ref = cos(theta_ref) x_dot_ref + sin(theta_ref) y_dot_ref`` and
``w_ref = theta_dot_ref`` (the reference (29) is a unicycle).  Linearised about
the reference, ``y_e'' + v_ref Ktheta y_e' + v_ref^2 Ky y_e = 0``: ``Ky = Ktheta^2/4``
is critical damping.  Defaults: Kanayama's published gains, 10 1/s, 6.4e-3 1/cm^2
and 0.16 1/cm, in metres: ``Kx = 10``, ``Ky = 64``, ``Ktheta = 16``.

Off-axis caveat
---------------
Kanayama's law is derived for the axle centre, ``x_dot = v cos theta``,
``y_dot = v sin theta``.  The paper's model (28) measures a point a distance ``d``
ahead of the axle, whose velocity has the extra term ``d w (-sin theta, cos theta)``.
Two readings, both selectable with ``d``:

* ``d = 0`` (default): the measured point is treated as the axle centre; the extra
  term is an unmodelled lateral velocity ``d w`` (``d w_ref = 2 m/s`` on the paper's
  circle), so a residual tracking error of the measured point remains.
* ``d`` = the plant's offset: the axle centre ``Z_xy - d (cos theta, sin theta)`` is
  reconstructed and tracks the reference exactly; the measured point then ends a
  distance ``d`` from the reference (it leads the centre by ``d``).

Law (30) has neither issue: it is derived on (28) itself.  Compare tracking of the
measured point with that in mind.

References
----------
Kanayama, Y., Kimura, Y., Miyazaki, F. and Noguchi, T. (1990), A stable tracking
control method for an autonomous mobile robot, Proc. IEEE ICRA, pp. 384-389.
"""

from __future__ import annotations

import math
from typing import Sequence

from ..control.errors import require_finite, require_nonnegative, require_positive
from ..control.limits import Saturation

__all__ = ["KanayamaLaw", "KANAYAMA_GAINS"]

#: Kanayama et al. (1990), Section V, converted from cm to m: Kx 1/s, Ky 1/m^2, Ktheta 1/m.
KANAYAMA_GAINS = (10.0, 64.0, 16.0)


class KanayamaLaw:
    """Kanayama's law for ``Z = [x, y, theta]``, ``U = [v, w]``.

    Parameters
    ----------
    Kx : float
        Longitudinal gain, 1/s.
    Ky : float
        Lateral gain, 1/m^2.
    Ktheta : float
        Heading gain, 1/m.
    d : float
        Offset of the measured point ahead of the axle, m (see the module docstring).
    u_max : (2,) sequence or None
        Saturation of (v, w).
    """

    def __init__(self, Kx: float = KANAYAMA_GAINS[0], Ky: float = KANAYAMA_GAINS[1],
                 Ktheta: float = KANAYAMA_GAINS[2], d: float = 0.0,
                 u_max: Sequence[float | None] | None = None):
        self.Kx = require_positive("Kx", Kx)
        self.Ky = require_positive("Ky", Ky)
        self.Ktheta = require_positive("Ktheta", Ktheta)
        self.d = require_nonnegative("d", d)
        self.saturation = Saturation(u_max, 2, "u_max")

    def control(self, Z: Sequence[float], Z_ref: Sequence[float], Z_ref_dot: Sequence[float]) -> list[float]:
        """``U = [v, w]`` for pose ``Z`` and reference ``Z_ref``, ``Z_ref_dot``."""
        c, s = math.cos(Z[2]), math.sin(Z[2])
        x, y = Z[0] - self.d * c, Z[1] - self.d * s  # axle centre (d = 0: Z itself)
        dx, dy = Z_ref[0] - x, Z_ref[1] - y
        x_e = c * dx + s * dy  # Kanayama (3): p_e = T(theta) (p_ref - p)
        y_e = -s * dx + c * dy
        th_e = Z_ref[2] - Z[2]
        cr, sr = math.cos(Z_ref[2]), math.sin(Z_ref[2])
        v_ref = cr * Z_ref_dot[0] + sr * Z_ref_dot[1]
        w_ref = Z_ref_dot[2]
        u = [v_ref * math.cos(th_e) + self.Kx * x_e,  # Kanayama (5)
             w_ref + v_ref * (self.Ky * y_e + self.Ktheta * math.sin(th_e))]
        require_finite("U", u)
        return self.saturation(u)
