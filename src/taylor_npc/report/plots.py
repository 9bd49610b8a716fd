"""The paper's figures (Section 3) from recorded signals.

Each function takes plain arrays (a time vector and a dict of signals, as
:class:`taylor_npc.control.simulate.SimResult` or an archived run provides them)
and returns a matplotlib Figure.  matplotlib is imported here only, so the
core never needs it.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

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
    "side_by_side",
    "ARM_TRACKING_ROWS",
    "ARM_INTEGRAL_ROWS",
    "legend_under_title",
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


def save(fig, path, tight: bool = True) -> None:
    """Write ``fig`` as PNG and close it; ``tight=False`` keeps a layout already set."""
    if tight:
        fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)


def fig1_unicycle_path(t: np.ndarray, s: Signals, title: str = "Fig. 1: tracking performance"):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.6, 5.2))
    fig.suptitle(title)
    ax.plot(s["Z_ref"][:, 0], s["Z_ref"][:, 1], "k--", label="reference (29)")
    ax.plot(s["Z"][:, 0], s["Z"][:, 1], "C0", label="robot (28)")
    ax.plot(s["Z"][0, 0], s["Z"][0, 1], "C0o", label="robot start")
    ax.plot(s["Z_ref"][0, 0], s["Z_ref"][0, 1], "ks", label="reference start")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(True, alpha=0.3)
    return fig


def fig2_unicycle_error(t: np.ndarray, s: Signals, title: str = "Fig. 2: position tracking error"):
    fig, (ax,) = _fig(1, title)
    ax.semilogy(t, np.maximum(s["e_r"], 1e-12), label="e_r(t) = |(x, y) - (x_ref, y_ref)|")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("e_r [m]")
    ax.legend(loc="best")
    ax.grid(True, which="both", alpha=0.3)
    return fig


def fig3_unicycle_inputs(t: np.ndarray, s: Signals, title: str = "Fig. 3: manipulated variables"):
    """The axes are scaled to the inputs after the first 0.1 s: the first commands are
    hundreds of times the steady ones and are written as text instead."""
    fig, axes = _fig(2, title)
    late = t >= min(0.1, t[-1] / 2)
    handles = []
    for j, (ax, name, unit) in enumerate(zip(axes, ("v", "w"), ("m/s", "rad/s"))):
        u = s["U"][:, j]
        handles += ax.plot(t, u, f"C{j}", label=f"{name}(t)")
        lo, hi = np.nanmin(u[late]), np.nanmax(u[late])
        pad = 0.3 * (hi - lo) or 0.3 * abs(hi) or 1.0
        ax.set_ylim(min(lo - pad, 0.0), hi + pad)
        # Both extremes: the first v is -v_ref-like (-15 m/s at theta(0) = -pi), the next
        # ones +440 m/s; naming only the largest would hide the other (issue 16).
        off = [k for k in (int(np.nanargmax(u)), int(np.nanargmin(u)))
               if not lo - pad <= u[k] <= hi + pad]
        text = "; ".join(f"{name} = {u[k]:.4g} {unit} at t = {t[k]:.3g} s" for k in off)
        if text:
            ax.annotate(f"off scale: {text}", xy=(0.98, 0.06), xycoords="axes fraction",
                        ha="right", fontsize=8)
        ax.set_ylabel(f"{name} [{unit}]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(handles, [h.get_label() for h in handles], loc="center right", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    return fig


def _joints(t, runs, key, ref_key, unit, title):
    fig, axes = _fig(2, title)
    first = next(iter(runs.values()))
    for j, ax in enumerate(axes):
        ax.plot(t, first[ref_key][:, j], "k--", label=f"reference {ref_key}")
        for i, (label, s) in enumerate(runs.items()):
            ax.plot(t, s[key][:, j], f"C{i}", label=f"{key} ({label})")
        ax.set_ylabel(f"{key}{j + 1} [{unit}]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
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
        a1.plot(t, err[:, j], f"C{j}", label=f"joint {j + 1}")
        a2.plot(t, err[:, 2 + j], f"C{j}", label=f"joint {j + 1}")
    a1.set_ylabel("q_hat - q [rad]")
    a2.set_ylabel("q_dot_hat - q_dot [rad/s]")
    a2.set_xlabel("t [s]")
    a1.legend(loc="lower right", fontsize=8)
    for a in (a1, a2):
        a.set_xlim(0, min(t[-1], 0.5))
        a.grid(True, alpha=0.3)
    return fig


def fig7_torques(t, runs: Mapping[str, Signals], title: str = "Fig. 7: applied control signals"):
    fig, axes = _fig(2, title)
    for j, ax in enumerate(axes):
        for i, (label, s) in enumerate(runs.items()):
            ax.plot(t, s["tau"][:, j], f"C{i}", label=label)
        ax.set_ylabel(f"tau{j + 1} [N m]")
        ax.set_yscale("symlog", linthresh=100.0)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    return fig


def fig8_mismatch(t, runs: Mapping[str, Signals], title: str = "Fig. 8: q2 in the mismatched case"):
    """``runs``: e.g. {'(a) without integral action': ..., '(b) with integral action': ...}.

    The error axis is scaled to the errors after the first second, so that the steady
    offset and its decay under integral action stay visible beside the start transient.
    """
    fig, (a1, a2) = _fig(2, title)
    first = next(iter(runs.values()))
    a1.plot(t, first["q_ref"][:, 1], "k--", label="reference q_ref2")
    late = t >= min(1.0, t[-1] / 2)
    lo, hi = 0.0, 0.0
    for i, (label, s) in enumerate(runs.items()):
        e2 = (s["q"] - s["q_ref"])[:, 1]
        a1.plot(t, s["q"][:, 1], f"C{i}", label=f"q2 {label}")
        a2.plot(t, e2, f"C{i}")
        lo, hi = min(lo, np.nanmin(e2[late])), max(hi, np.nanmax(e2[late]))
    a1.set_ylabel("q2 [rad]")
    a2.set_ylabel("e2 = q2 - q_ref2 [rad]")
    a2.set_xlabel("t [s]")
    a2.axhline(0.0, color="k", lw=0.5)
    pad = 0.25 * (hi - lo) or 0.01
    a2.set_ylim(lo - pad, hi + pad)
    a1.legend(loc="lower right", fontsize=8)
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
    return fig


def legend_under_title(fig, title: str, handles: Mapping[str, Any], ncol: int = 3) -> None:
    """The title, one legend for the whole figure under it, the axes laid out below."""
    height = fig.get_size_inches()[1]
    fig.suptitle(title, y=1.0 - 0.08 / height, va="top")
    if any(len(k) > 28 for k in handles):
        ncol = 2
    rows = math.ceil(len(handles) / ncol)
    if handles:
        fig.legend(list(handles.values()), list(handles), loc="upper center", fontsize=8,
                   ncol=min(ncol, len(handles)), frameon=False,
                   bbox_to_anchor=(0.5, 1.0 - 0.32 / height))
    fig.tight_layout(rect=(0, 0, 1, 1.0 - (0.3 + 0.18 * rows) / height))



# --- presets side by side -----------------------------------------------------------------

#: A row of :func:`side_by_side`: y label, y scale, and its series as
#: (legend label, function of the signals -> array, matplotlib style).
Row = tuple[str, str, list]


def _abs_err(j: int):
    return lambda s: np.maximum(np.abs(s["q"][:, j] - s["q_ref"][:, j]), 1e-12)


ARM_TRACKING_ROWS: list = [
    ("q1 [rad]", "linear", [("reference q_ref", lambda s: s["q_ref"][:, 0], dict(color="k", ls="--")),
                            ("joint position q", lambda s: s["q"][:, 0], dict(color="C0"))]),
    ("q2 [rad]", "linear", [("reference q_ref", lambda s: s["q_ref"][:, 1], dict(color="k", ls="--")),
                            ("joint position q", lambda s: s["q"][:, 1], dict(color="C0"))]),
    ("|q - q_ref| [rad]", "log", [("joint 1", _abs_err(0), dict(color="C1")),
                                  ("joint 2", _abs_err(1), dict(color="C2"))]),
    ("tau [N m]", "symlog", [("joint 1", lambda s: s["tau"][:, 0], dict(color="C1")),
                             ("joint 2", lambda s: s["tau"][:, 1], dict(color="C2"))]),
]
ARM_INTEGRAL_ROWS: list = [
    ("q2 [rad]", "linear", [("reference q_ref", lambda s: s["q_ref"][:, 1], dict(color="k", ls="--")),
                            ("joint position q", lambda s: s["q"][:, 1], dict(color="C0"))]),
    ("q2 - q_ref2 [rad]", "linear", [("joint 2", lambda s: s["q"][:, 1] - s["q_ref"][:, 1],
                                      dict(color="C2"))]),
    ("e0 (integral of e) [rad s]", "linear",
     [("joint 1", lambda s: s["e0"][:, 0], dict(color="C1")),
      ("joint 2", lambda s: s["e0"][:, 1], dict(color="C2"))]),
    ("tau [N m]", "symlog", [("joint 1", lambda s: s["tau"][:, 0], dict(color="C1")),
                             ("joint 2", lambda s: s["tau"][:, 1], dict(color="C2"))]),
]


def side_by_side(runs: Mapping[str, tuple[np.ndarray, Signals]], rows, title: str = ""):
    """Runs in columns, the same quantities in rows with a shared y axis.

    Parameters
    ----------
    runs : mapping of str to (t, signals)
        Column title -> time and signals (the figure columns of :mod:`signal_map`).
    rows : list of (y label, y scale, series)
        E.g. :data:`ARM_TRACKING_ROWS`; a series whose signals a run lacks is skipped.
    """
    plt = _plt()
    fig, axes = plt.subplots(len(rows), len(runs), figsize=(4.2 * len(runs) + 0.6, 2.1 * len(rows) + 1.0),
                             sharex="col", sharey="row", squeeze=False)
    handles: dict[str, object] = {}
    for c, (label, (t, s)) in enumerate(runs.items()):
        axes[0, c].set_title(label)
        for r, (ylabel, scale, series) in enumerate(rows):
            ax = axes[r, c]
            for name, fn, style in series:
                try:
                    y = fn(s)
                except KeyError:
                    continue
                (h,) = ax.plot(t, y, lw=1.2, **style)
                handles.setdefault(name, h)
            if scale == "symlog":
                ax.set_yscale("symlog", linthresh=100.0)
            elif scale == "log":
                ax.set_yscale("log")
            if c == 0:
                ax.set_ylabel(ylabel)
            ax.grid(True, which="both", alpha=0.3)
        axes[-1, c].set_xlabel("t [s]")
    legend_under_title(fig, title, handles, ncol=len(handles))
    return fig
