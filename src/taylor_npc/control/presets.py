"""Named scenarios: the paper's settings (Section 3) and the tight-tracking variants.

``*-printed`` presets use the arm weights exactly as printed
(Q1 = Q2 = 2e2 I2, R = 1e-8 I2, h = 0.01).  With them the M R M term
dominates P by two to three orders of magnitude (erratum 6) and tracking
is poor; they are kept so that the paper can be reproduced as printed.
``*-tight`` presets change only R, to 1e-12 I2, so that
``R ||M||^2 (about 2e-10) << h^5 (Q1 + 4 Q2) / 20 = 5e-9``.

The observer gain theta is not given in the paper; 50 1/s is used
(docs/derivation.md: faster observers raise the initial torque peak in
proportion).
"""

from __future__ import annotations

from .arm_model import ArmParameters
from .scenarios import ArmScenario, UnicycleScenario

__all__ = ["PRESETS", "get", "MISMATCH", "R_PRINTED", "R_TIGHT"]

R_PRINTED = (1e-8, 1e-8)
R_TIGHT = (1e-12, 1e-12)
Q0_PAPER = (1e4, 1e4)

#: Section 3.2 mismatch: payload on link 2 and joint friction.
MISMATCH = ArmParameters(delta_m2=5.0, delta_l2=0.3, delta_I2=1.0 / 6.0, f_v=10.0, f_c=10.0)


def _arm(name: str, R, *, mismatch: bool = False, Q0=None, coefficients: str = "exact") -> ArmScenario:
    return ArmScenario(
        name=name,
        plant=MISMATCH if mismatch else ArmParameters(),
        R=R,
        Q0=Q0,
        coefficients=coefficients,
        t_final=20.0 if mismatch else 3.0,
    )


PRESETS = {
    "unicycle": UnicycleScenario(name="unicycle"),
    "arm-nominal-printed": _arm("arm-nominal-printed", R_PRINTED),
    "arm-nominal-tight": _arm("arm-nominal-tight", R_TIGHT),
    "arm-mismatch-printed": _arm("arm-mismatch-printed", R_PRINTED, mismatch=True),
    "arm-mismatch-tight": _arm("arm-mismatch-tight", R_TIGHT, mismatch=True),
    "arm-integral-printed": _arm("arm-integral-printed", R_PRINTED, mismatch=True, Q0=Q0_PAPER),
    "arm-integral-tight": _arm("arm-integral-tight", R_TIGHT, mismatch=True, Q0=Q0_PAPER),
    "arm-integral-tight-printed-alpha": _arm(
        "arm-integral-tight-printed-alpha", R_TIGHT, mismatch=True, Q0=Q0_PAPER, coefficients="printed"
    ),
}


def get(name: str):
    """The preset ``name``; raises KeyError listing the known names."""
    try:
        return PRESETS[name]
    except KeyError:
        raise KeyError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}") from None
