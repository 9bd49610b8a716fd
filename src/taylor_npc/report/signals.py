"""Archived names: signals -> the arrays the paper's figures take (:mod:`taylor_npc.report.plots`),
and parameters -> the co-simulated systems' ``component.variable`` names.

A run archive names each signal after the FMU variable of the co-simulated loop, prefixed
by the block that produces it (``plant.q_dot1``, ``reference.q_ref1``,
``controller.q_hat1``); the core backend records the same names. This module is the one
place where those names meet the core simulator's columns (``q``, ``q_ref``, ``tau``,
``x_hat``, ``Z``, ``U``, ``e_r``) that the figures use.

Archives written before the core backend adopted the FMU names (``plant.q1_dot``,
``reference.q1_ref``, ``controller.q1_hat``, ``plant.e_r``) read the same way: their names
are translated by :data:`LEGACY`, and so are that backend's flat parameter names
(``R``, ``h``, ``delta_m2``) by :data:`LEGACY_PARAMETERS`.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

__all__ = ["ARM", "UNICYCLE", "LEGACY", "LEGACY_PARAMETERS", "canonical",
           "canonical_parameters", "kind_of", "plot_signals", "UNITS"]

#: Figure column -> archived names of its components, for each loop.
ARM: dict[str, tuple[str, ...]] = {
    "q": ("plant.q1", "plant.q2"),
    "q_dot": ("plant.q_dot1", "plant.q_dot2"),
    "q_ref": ("reference.q_ref1", "reference.q_ref2"),
    "q_dot_ref": ("reference.q_dot_ref1", "reference.q_dot_ref2"),
    "q_ddot_ref": ("reference.q_ddot_ref1", "reference.q_ddot_ref2"),
    "tau": ("controller.tau1", "controller.tau2"),
    "x_hat": ("controller.q_hat1", "controller.q_hat2",
              "controller.q_dot_hat1", "controller.q_dot_hat2"),
    "e0": ("controller.e0_1", "controller.e0_2"),
}
UNICYCLE: dict[str, tuple[str, ...]] = {
    "Z": ("plant.x", "plant.y", "plant.theta"),
    "Z_ref": ("reference.x_ref", "reference.y_ref", "reference.theta_ref"),
    "Z_ref_dot": ("reference.x_dot_ref", "reference.y_dot_ref", "reference.theta_dot_ref"),
    "U": ("controller.v", "controller.w"),
    "e": ("controller.e_x", "controller.e_y", "controller.e_theta"),
}

#: Names written by the core backend before it used the FMU variable names.
LEGACY: dict[str, str] = {
    "plant.q1_dot": "plant.q_dot1",
    "plant.q2_dot": "plant.q_dot2",
    "reference.q1_ref": "reference.q_ref1",
    "reference.q2_ref": "reference.q_ref2",
    "reference.q1_dot_ref": "reference.q_dot_ref1",
    "reference.q2_dot_ref": "reference.q_dot_ref2",
    "reference.q1_ddot_ref": "reference.q_ddot_ref1",
    "reference.q2_ddot_ref": "reference.q_ddot_ref2",
    "controller.q1_hat": "controller.q_hat1",
    "controller.q2_hat": "controller.q_hat2",
    "controller.q1_dot_hat": "controller.q_dot_hat1",
    "controller.q2_dot_hat": "controller.q_dot_hat2",
}

#: Unit of each archived signal (canonical name), for axis labels.
UNITS: dict[str, str] = {
    **{n: "rad" for n in ARM["q"] + ARM["q_ref"] + ARM["x_hat"][:2] + ARM["e0"]},
    **{n: "rad/s" for n in ARM["q_dot"] + ARM["q_dot_ref"] + ARM["x_hat"][2:]},
    **{n: "rad/s²" for n in ARM["q_ddot_ref"]},
    **{n: "N m" for n in ARM["tau"]},
    **{n: "m" for n in ("plant.x", "plant.y", "reference.x_ref", "reference.y_ref",
                        "controller.e_x", "controller.e_y", "plant.e_r")},
    **{n: "rad" for n in ("plant.theta", "reference.theta_ref", "controller.e_theta")},
    **{n: "m/s" for n in ("reference.x_dot_ref", "reference.y_dot_ref", "controller.v")},
    **{n: "rad/s" for n in ("reference.theta_dot_ref", "controller.w")},
}


def canonical(name: str) -> str:
    """The FMU variable name of an archived signal name (legacy names translated)."""
    return LEGACY.get(name, name)


def kind_of(names) -> str | None:
    """``"arm"``, ``"unicycle"`` or None, from the archived signal names."""
    names = {canonical(n) for n in names}
    if "plant.q1" in names:
        return "arm"
    if "plant.x" in names and "plant.theta" in names:
        return "unicycle"
    return None


def plot_signals(signals: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The figure columns of an archived run, each of shape (n, k).

    Parameters
    ----------
    signals : mapping of str to ndarray
        As :func:`taylor_npc.archive.runs.read_run` returns them.

    Returns
    -------
    dict of str to ndarray
        Every column of :data:`ARM` or :data:`UNICYCLE` whose components were all
        recorded; for the unicycle also ``e_r`` = |(x, y) - (x_ref, y_ref)|, shape (n,).
    """
    s = {canonical(k): np.asarray(v, dtype=float) for k, v in signals.items()}
    table = ARM if kind_of(s) == "arm" else UNICYCLE
    out = {col: np.column_stack([s[n] for n in names])
           for col, names in table.items() if all(n in s for n in names)}
    if "Z" in out and "Z_ref" in out:
        out["e_r"] = np.hypot(*(out["Z"][:, :2] - out["Z_ref"][:, :2]).T)
    return out


def _diag(name: str, n: int) -> tuple[str, ...]:
    return tuple(f"controller.{name}_{i}{i}" for i in range(1, n + 1))


#: Flat parameter names of the older core backend -> the ``component.variable`` names of
#: the system files (``studies/systems/*.yaml``) that they set.
LEGACY_PARAMETERS: dict[str, tuple[str, ...]] = {
    "h": ("controller.h",), "Ts": ("controller.Ts",), "t_final": ("experiment.stop",),
    "Q1": _diag("Q1", 2), "Q2": _diag("Q2", 2), "Q0": _diag("Q0", 2), "R": _diag("R", 2),
    "Q": _diag("Q", 3),
    **{k: (f"controller.{k}",) for k in ("integral", "printed_alpha", "observer", "theta")},
    **{k: (f"plant.{k}",) for k in ("delta_m2", "delta_l2", "delta_I2", "f_v", "f_c", "d")},
    "d_model": ("controller.d",),
    "v_ref": ("reference.v_ref",), "w_ref": ("reference.w_ref",),
}


def canonical_parameters(parameters: Mapping[str, float]) -> dict[str, float]:
    """``parameters`` under the systems' names; a legacy flat name sets each name it
    stands for, unless that name is there itself."""
    out = {k: v for k, v in parameters.items() if k not in LEGACY_PARAMETERS}
    for k, v in parameters.items():
        for name in LEGACY_PARAMETERS.get(k, ()):
            out.setdefault(name, v)
    return out
