"""The peers as a study system: a core preset whose controller is a study parameter.

Study file (``studies/peers.yaml``)::

    system: {backend: python, callable: "taylor_npc.studies.peer_backend:system",
             options: {preset: arm-nominal-tight}}
    design:
      list:
        - {controller: computed_torque, mismatch: paper}

Parameters are those of the core backend (:mod:`taylor_npc.studies.core_backend`, named like
the co-simulated system's FMU variables) plus ``controller.peer``, the index of the
controller in :data:`ARM_PEERS` or :data:`UNICYCLE_PEERS`; the group ``controller``
names its levels (``npc``, ``computed_torque``, ``nmpc_ipopt``, ``nmpc_sqp``,
``nmpc_rti``; ``npc``, ``kanayama``), so a design writes
``controller: computed_torque``.  The NMPC levels need the extra
``taylor-npc[peers]``.  The peers' own settings are those of
:func:`taylor_npc.peers.scenarios.peer_of`'s defaults (gains matched to the preset's
law; Kanayama's published gains).

Besides the core backend's signals, every run records ``controller.compute_time``,
the wall time of each controller step in seconds, and its median in ``info``. That
signal is a measurement of the machine, not of the model: it differs from run to run
(every other signal is deterministic).
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from .system_api import Group
from ..common.records import RunFailure, RunResult
from .core_backend import CoreSystem
from ..peers.scenarios import ARM_PEERS, DEPRECATED_NAMES, UNICYCLE_PEERS, peer_of
from ..peers.controllers import simulate_timed

__all__ = ["PEER", "PeerSystem", "system"]

#: The parameter that selects the controller (an index; the group ``controller`` names it).
PEER = "controller.peer"


class PeerSystem(CoreSystem):
    """:class:`~taylor_npc.studies.core_backend.CoreSystem` with the controller as a parameter."""

    def __init__(self, preset: str, controller: str = "npc") -> None:
        super().__init__(preset)
        self.names = ARM_PEERS if self.kind == "arm" else UNICYCLE_PEERS
        if controller not in self.names:
            raise ValueError(f"controller must be one of {self.names}, got {controller!r}")
        self.default_controller = controller

    def identity(self) -> dict[str, Any]:
        return {**super().identity(), "backend": "python:taylor_npc.studies.peer_backend",
                "controllers": list(self.names)}

    def parameters(self) -> dict[str, float]:
        return {**super().parameters(),
                PEER: float(self.names.index(self.default_controller))}

    def groups(self) -> dict[str, Group]:
        return {**super().groups(),
                "controller": Group((PEER,), {
                    **{old: (float(self.names.index(new)),)  # 0.1.0 spellings
                       for old, new in DEPRECATED_NAMES.items() if new in self.names},
                    **{n: (float(i),) for i, n in enumerate(self.names)}})}

    def signal_names(self) -> list[str]:
        return [*super().signal_names(), "controller.compute_time"]

    def run(self, parameters: Mapping[str, float], seed: int) -> RunResult:
        p = {**self.parameters(), **{k: float(v) for k, v in parameters.items()}}
        value = p.pop(PEER)
        index = int(value)
        if index != value or not 0 <= index < len(self.names):
            raise RunFailure(f"controller must be an index 0..{len(self.names) - 1} "
                             f"({', '.join(self.names)}), got {value!r}")
        name = self.names[index]
        sc = peer_of(self.scenario_for(p), name)
        try:
            res, times = simulate_timed(sc)
        except ValueError as exc:  # a peer that cannot run this case (NMPC with Q0)
            raise RunFailure(f"{name}: {exc}") from None
        base = self._signals(res)
        n = res.t.size
        ct = np.full(n, np.nan)
        ct[: len(times)] = times
        base["controller.compute_time"] = ct
        info = {"plant_steps": int(res.plant_steps), "preset": self.preset, "controller": name,
                "compute_time_median_s": float(np.median(times)) if times else None}
        if res.error:
            raise RunFailure(f"simulation stopped at {res.error}",
                             RunResult(res.t[: len(times)], {k: v[: len(times)] for k, v in base.items()},
                                       {**info, "partial": True}))
        return RunResult(res.t, base, info)

    def _signals(self, res) -> dict[str, np.ndarray]:
        """The core backend's signal names (those of the co-simulated system)."""
        from .core_backend import _ARM_COLUMNS, _UNI_COLUMNS, _UNI_ERRORS

        columns = _ARM_COLUMNS if self.kind == "arm" else _UNI_COLUMNS
        out: dict[str, np.ndarray] = {}
        for col, names in columns.items():
            a = np.asarray(res.signals[col], dtype=float).reshape(res.t.size, -1)
            for i, n in enumerate(names):
                out[n] = a[:, i]
        if self.kind != "arm":
            err = np.asarray(res.signals["Z"]) - np.asarray(res.signals["Z_ref"])
            out.update({n: err[:, i] for i, n in enumerate(_UNI_ERRORS)})
        return out


def system(preset: str, controller: str = "npc") -> PeerSystem:
    """Factory for the study's ``python`` backend."""
    return PeerSystem(preset, controller)
