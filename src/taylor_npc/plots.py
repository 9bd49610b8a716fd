"""The paper's figures (Section 3) from recorded signals.

Each function takes plain arrays (a time vector and a dict of signals, as
:class:`taylor_npc.simulate.SimResult` or an archived run provides them)
and returns a matplotlib Figure.  matplotlib is imported here only, so the
core never needs it.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

__all__ = [
    "fig1_unicycle_path",
    "fig2_unicycle_error",
    "fig3_unicycle_inputs",
    "fig4_arm_positions",
    "fig5_arm_velocities",
    "fig6_observer_error",
    "fig7_torques",
    "fig8_mismatch",
    "save",
]

Signals = Mapping[str, np.ndarray]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _fig(nrows: int = 1, title: str = ""):
    plt = _plt()
    fig, axes = plt.subplots(nrows, 1, figsize=(7.0, 2.6 * nrows + 0.6), sharex=nrows > 1, squeeze=False)
    fig.suptitle(title)
    return fig, axes[:, 0]


def save(fig, path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)


def fig1_unicycle_path(t: np.ndarray, s: Signals, title: str = "Fig. 1: tracking performance"):
    fig, (ax,) = _fig(1, title)
    ax.plot(s["Z_ref"][:, 0], s["Z_ref"][:, 1], "k--", label="reference (29)")
    ax.plot(s["Z"][:, 0], s["Z"][:, 1], "C0", label="robot (28)")
    ax.plot(s["Z"][0, 0], s["Z"][0, 1], "C0o", label="robot start")
    ax.plot(s["Z_ref"][0, 0], s["Z_ref"][0, 1], "ks", label="reference start")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, alpha=0.3)
    return fig


def fig2_unicycle_error(t: np.ndarray, s: Signals, title: str = "Fig. 2: position tracking error"):
    fig, (ax,) = _fig(1, title)
    ax.semilogy(t, np.maximum(s["e_r"], 1e-12), label="e_r(t)")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("e_r [m]")
    ax.legend(loc="best")
    ax.grid(True, which="both", alpha=0.3)
    return fig


def fig3_unicycle_inputs(t: np.ndarray, s: Signals, title: str = "Fig. 3: manipulated variables"):
    fig, (a1, a2) = _fig(2, title)
    a1.plot(t, s["U"][:, 0], label="v(t)")
    a1.set_ylabel("v [m/s]")
    a2.plot(t, s["U"][:, 1], "C1", label="w(t)")
    a2.set_ylabel("w [rad/s]")
    a2.set_xlabel("t [s]")
    for a in (a1, a2):
        a.legend(loc="best")
        a.grid(True, alpha=0.3)
    return fig


def _joints(t, runs, key, ref_key, unit, title):
    fig, axes = _fig(2, title)
    for j, ax in enumerate(axes):
        first = next(iter(runs.values()))
        ax.plot(t, first[ref_key][:, j], "k--", label=f"{ref_key}{j + 1}")
        for i, (label, s) in enumerate(runs.items()):
            ax.plot(t, s[key][:, j], f"C{i}", label=f"{key}{j + 1} ({label})")
        ax.set_ylabel(f"{key}{j + 1} [{unit}]")
        ax.legend(loc="best", fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    return fig


def fig4_arm_positions(t, runs: Mapping[str, Signals], title: str = "Fig. 4: position tracking"):
    """``runs``: label -> signals, e.g. the tight and the printed presets."""
    return _joints(t, runs, "q", "q_ref", "rad", title)


def fig5_arm_velocities(t, runs: Mapping[str, Signals], title: str = "Fig. 5: velocity tracking"):
    return _joints(t, runs, "q_dot", "q_dot_ref", "rad/s", title)


def fig6_observer_error(t, s: Signals, title: str = "Fig. 6: estimation error"):
    fig, (a1, a2) = _fig(2, title)
    x = np.c_[s["q"], s["q_dot"]]
    err = s["x_hat"] - x
    for j in range(2):
        a1.plot(t, err[:, j], f"C{j}", label=f"q_hat{j + 1} - q{j + 1}")
        a2.plot(t, err[:, 2 + j], f"C{j}", label=f"q_dot_hat{j + 1} - q_dot{j + 1}")
    a1.set_ylabel("position error [rad]")
    a2.set_ylabel("velocity error [rad/s]")
    a2.set_xlabel("t [s]")
    for a in (a1, a2):
        a.set_xlim(0, min(t[-1], 0.5))
        a.legend(loc="best", fontsize=8)
        a.grid(True, alpha=0.3)
    return fig


def fig7_torques(t, runs: Mapping[str, Signals], title: str = "Fig. 7: applied control signals"):
    fig, axes = _fig(2, title)
    for j, ax in enumerate(axes):
        for i, (label, s) in enumerate(runs.items()):
            ax.plot(t, s["tau"][:, j], f"C{i}", label=f"tau{j + 1} ({label})")
        ax.set_ylabel(f"tau{j + 1} [N m]")
        ax.set_yscale("symlog", linthresh=100.0)
        ax.legend(loc="best", fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    return fig


def fig8_mismatch(t, runs: Mapping[str, Signals], title: str = "Fig. 8: q2 in the mismatched case"):
    """``runs``: e.g. {'(a) without integral action': ..., '(b) with integral action': ...}."""
    fig, (a1, a2) = _fig(2, title)
    first = next(iter(runs.values()))
    a1.plot(t, first["q_ref"][:, 1], "k--", label="q_ref2")
    for i, (label, s) in enumerate(runs.items()):
        a1.plot(t, s["q"][:, 1], f"C{i}", label=f"q2 {label}")
        a2.plot(t, (s["q"] - s["q_ref"])[:, 1], f"C{i}", label=f"e2 {label}")
    a1.set_ylabel("q2 [rad]")
    a2.set_ylabel("q2 - q_ref2 [rad]")
    a2.set_xlabel("t [s]")
    a2.axhline(0.0, color="k", lw=0.5)
    for a in (a1, a2):
        a.legend(loc="best", fontsize=8)
        a.grid(True, alpha=0.3)
    a2.set_ylim(-0.02, 0.06)
    return fig
