"""Actuator saturation: optional symmetric limits per input."""

from __future__ import annotations

import math
from typing import Sequence

from .errors import ParameterError

__all__ = ["Saturation"]


class Saturation:
    """Clip each input to ``[-u_max_i, u_max_i]``; ``None`` or ``inf`` means no limit."""

    __slots__ = ("u_max",)

    def __init__(self, u_max: Sequence[float | None] | None, m: int, name: str = "u_max"):
        if u_max is None:
            self.u_max = None
            return
        vals = [math.inf if v is None else float(v) for v in u_max]
        if len(vals) != m:
            raise ParameterError(f"{name} must have {m} entries, got {len(vals)}")
        for i, v in enumerate(vals):
            if not v > 0.0:
                raise ParameterError(f"{name}[{i}] must be > 0 (or None for no limit), got {v!r}")
        self.u_max = None if all(math.isinf(v) for v in vals) else tuple(vals)

    def __call__(self, u: list[float]) -> list[float]:
        if self.u_max is None:
            return u
        return [max(-lim, min(lim, ui)) for ui, lim in zip(u, self.u_max)]
