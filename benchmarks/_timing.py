"""Timing helpers shared by the benchmarks: medians over repeats, no assertions."""

from __future__ import annotations

import statistics
import time
from typing import Callable


def per_call_us(fn: Callable[[], object], number: int, repeat: int = 15) -> float:
    """Median over ``repeat`` batches of the time per call, microseconds."""
    samples = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        samples.append((time.perf_counter() - t0) / number * 1e6)
    return statistics.median(samples)


def row(label: str, value: float, unit: str, ratio: float | None = None, note: str = "") -> str:
    r = f"  ratio {ratio:7.2f}" if ratio is not None else " " * 15
    return f"{label:48s} {value:10.3f} {unit:6s}{r}  {note}"
