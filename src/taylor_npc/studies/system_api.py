"""What a study runs: the :class:`System` protocol every backend returns, and the
parameter :class:`Group` it may predefine. Below the backends and the runner, so that
a backend module needs nothing of the registry that loads it."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Protocol, runtime_checkable

from ..common.records import RunResult

__all__ = ["Group", "System"]


@dataclass(frozen=True)
class Group:
    """Named group of parameters set together, such as ``payload``.

    Parameters
    ----------
    parameters : tuple of str
        The parameters the group sets, in order.
    levels : dict of str to tuple of float
        Named value vectors, e.g. ``{"nominal": (0, 0, 0), "paper": (5, 0.3, 1/6)}``.
    """

    parameters: tuple[str, ...]
    levels: Mapping[str, tuple[float, ...]] = field(default_factory=dict)


@runtime_checkable
class System(Protocol):
    """What a backend returns: a simulable system with named parameters.

    Implementations must be cheap to construct (each worker process builds its own).
    Two optional methods, looked up with ``getattr``: ``fmus_for(parameters)``, the FMU
    files a run with these complete parameters loads, for a system whose runs do not
    all load :meth:`fmus` (their hashes enter that run's id and provenance, their model
    descriptions its file); and ``system_file()``, the file the system was read from,
    attached to every run file.
    """

    def identity(self) -> dict[str, Any]:
        """JSON-serialisable description that, with FMU hashes, identifies the system."""

    def parameters(self) -> dict[str, float]:
        """Names and default values of every parameter a study may set."""

    def groups(self) -> dict[str, Group]:
        """Predefined parameter groups (may be empty)."""

    def signal_names(self) -> list[str] | None:
        """Names of the signals :meth:`run` records, or None when not known before a run."""

    def fmus(self) -> dict[str, Path]:
        """FMU files the system runs, by instance name (empty for the core backend)."""

    def run(self, parameters: Mapping[str, float], seed: int) -> RunResult:
        """Simulate with the given parameter values; raise :class:`RunFailure` on failure."""
