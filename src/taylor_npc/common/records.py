"""What a run produces, below every layer that stores, runs or reports it.

:class:`RunResult` is the recorded signals of one run (the co-simulation master, the
core backend and the study runner produce it; the MCAP archive stores it);
:class:`RunFailure` is a run that failed in a way its backend detected. The JSON helpers
give the strict-JSON form (non-finite floats as strings) in which parameters and metrics
are hashed into run ids and stored.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["RunResult", "RunFailure", "jsonable", "unjson_float", "canonical_json"]


@dataclass
class RunResult:
    """Signals recorded by one run.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Simulated time in seconds, non-decreasing.
    signals : dict of str to ndarray
        Each of shape ``(n,)`` (a scalar signal) or ``(n, k)`` (a vector signal).
        A name ``"inst.var"`` is archived on channel ``/inst`` as field ``var``; a name
        without a dot on channel ``/signals``.
    info : dict
        JSON-serialisable extra facts about the run (solver statistics, ...).
    """

    t: np.ndarray
    signals: dict[str, np.ndarray]
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=float)
        if self.t.ndim != 1:
            raise ValueError("RunResult.t must be one-dimensional")
        sig = {}
        for name, val in self.signals.items():
            arr = np.asarray(val, dtype=float)
            if arr.ndim not in (1, 2) or arr.shape[0] != self.t.shape[0]:
                raise ValueError(
                    f"signal {name!r} has shape {arr.shape}, expected ({self.t.shape[0]},)"
                    f" or ({self.t.shape[0]}, k)"
                )
            sig[name] = arr
        self.signals = sig


class RunFailure(Exception):
    """A run that failed in a way the backend detected (divergence, FMU error).

    Parameters
    ----------
    reason : str
        One line saying what went wrong.
    partial : RunResult, optional
        What was recorded up to the failure; it is archived with the failed run.
    """

    def __init__(self, reason: str, partial: RunResult | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.partial = partial



def jsonable(obj: Any) -> Any:
    """``obj`` with tuples as lists and non-finite floats as the strings
    ``"inf"``, ``"-inf"``, ``"nan"`` (strict JSON has no such numbers)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return repr(obj)
    if isinstance(obj, np.generic):
        return jsonable(obj.item())
    return obj


def unjson_float(v: Any) -> Any:
    """Inverse of :func:`jsonable` for one value: ``"inf"`` -> ``inf``."""
    if isinstance(v, str) and v in ("inf", "-inf", "nan"):
        return float(v)
    return v


def canonical_json(obj: Any) -> str:
    """Strict JSON with sorted keys and no spaces: the form hashed into run ids."""
    return json.dumps(jsonable(obj), sort_keys=True, separators=(",", ":"), allow_nan=False)
