"""Picking runs from the archive by their full identity (issue 19, point 3).

Every figure, claim and table of the report that takes runs from the archive says which
with a :class:`Need`: the parameter values its runs must have, the stop time always
among them, and optionally the study they come from. :func:`select_one` returns the one
run that has them, and raises :class:`SelectionError` when none or several do: a figure
is never drawn from whichever run happens to come first.

Two runs are *the same run* when their system, FMU hashes and seed are equal and their
complete parameters equal to rounding (they have the same id, or differ only in a
parameter written out at its default, such as ``system.fmus: python``, or in the last
digit of a swept value); the archive may hold it in several study folders, and then any
copy will do (the first, in study order). Runs that differ in
anything else are different runs, and a need that both meet is ambiguous: it must name
the parameter that tells them apart.

``system.fmus`` (0: the Python implementation, 1: the native C twins) is filled in for
runs that do not set it, from what ran (the run record's ``info.fmus``); a run of the
core backend runs the same Python core as the Python FMUs and counts as 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Sequence

__all__ = ["Need", "SelectionError", "TWINS_KEY", "matches", "select_all", "select_one",
           "describe"]

#: The parameter that says which implementation ran (cosim backend's ``fmus`` group).
TWINS_KEY = "system.fmus"
STOP = "experiment.stop"
_TWINS = {"python": 0.0, "native": 1.0}


class SelectionError(Exception):
    """No run, or several different runs, have what a figure or claim needs."""


@dataclass(frozen=True)
class Need:
    """The runs one figure, claim or table takes.

    Parameters
    ----------
    values : mapping of str to float
        Parameter values every selected run must have (``component.variable``; relative
        tolerance 1e-6). Must include ``experiment.stop``.
    study : str, optional
        Only runs of this study (by its name).
    """

    values: Mapping[str, float]
    study: str | None = None
    label: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        if STOP not in self.values:
            raise ValueError(f"a run selection must name {STOP} "
                             f"({self.label or dict(self.values)})")

    def plus(self, values: Mapping[str, float]) -> "Need":
        """A copy with ``values`` added."""
        return Need({**self.values, **values}, self.study, self.label)


def describe(need: Need) -> str:
    """The need in one line: study and every value."""
    where = f"study {need.study!r}: " if need.study else ""
    return where + ", ".join(f"{k} = {v:g}" for k, v in need.values.items())


def _close(x: Any, v: float) -> bool:
    try:
        return math.isclose(float(x), float(v), rel_tol=1e-6, abs_tol=1e-300)
    except (TypeError, ValueError):
        return False


def matches(parameters: Mapping[str, Any], values: Mapping[str, float]) -> bool:
    """True when every value of ``values`` holds in ``parameters``."""
    return all(k in parameters and _close(parameters[k], v) for k, v in values.items())


def twins_value(parameters: Mapping[str, Any], info: Mapping[str, Any]) -> float:
    """``system.fmus`` of a run: its own parameter, else what ran (0 without FMUs)."""
    if TWINS_KEY in parameters:
        return float(parameters[TWINS_KEY])
    return _TWINS.get(str(info.get("fmus", "python")), 0.0)


def _candidates(studies: Sequence[Any], need: Need, status: str | None = "ok"
                ) -> list[tuple[Any, dict[str, Any]]]:
    out = []
    for st in studies:
        if need.study is not None and st.name != need.study:
            continue
        for r in st.runs:
            p = st.parameters.get(r["id"])
            if p is None or (status is not None and r["status"] != status):
                continue
            if matches(p, need.values):
                out.append((st, r))
    return out


def _same_run(a: tuple[Any, Mapping[str, Any]], b: tuple[Any, Mapping[str, Any]]) -> bool:
    """Same system, FMU hashes and seed, and every parameter equal to rounding (a sweep's
    ``logspace`` writes 50.000000000000014 for 50)."""
    (sa, ra), (sb, rb) = a, b
    if (sa.manifest.get("system") != sb.manifest.get("system")
            or sa.fmu_hashes.get(ra["id"], {}) != sb.fmu_hashes.get(rb["id"], {})
            or ra.get("seed") != rb.get("seed")):
        return False
    pa, pb = sa.parameters.get(ra["id"], {}), sb.parameters.get(rb["id"], {})
    return set(pa) == set(pb) and all(_close(pa[k], pb[k]) for k in pa)


def select_all(studies: Sequence[Any], need: Need) -> list[tuple[Any, dict[str, Any]]]:
    """Every different ok run with what ``need`` names (one copy of each: the first, in
    study and design order)."""
    out: list[tuple[Any, dict[str, Any]]] = []
    for hit in _candidates(studies, need):
        if not any(_same_run(hit, kept) for kept in out):
            out.append(hit)
    return out


def select_one(studies: Sequence[Any], need: Need, what: str) -> tuple[Any, dict[str, Any]]:
    """The one ok run with what ``need`` names.

    Raises
    ------
    SelectionError
        One line naming ``what``, the need, and the runs found (failed ones too): none,
        or several different ones (the need must name what tells them apart).
    """
    found = select_all(studies, need)
    if len(found) == 1:
        return found[0]
    if not found:
        failed = _candidates(studies, need, status=None)
        why = ("; the matching runs did not finish ok: " + ", ".join(
            f"{st.name}/{r['id'][:10]} ({r['status']}: {r.get('error', '')})" for st, r in failed)
            if failed else "")
        raise SelectionError(f"{what}: no ok run with {describe(need)}{why}")
    raise SelectionError(
        f"{what}: {len(found)} different runs have {describe(need)}: "
        + ", ".join(f"{st.name}/{r['id'][:10]} ({_differ(st, r, found)})" for st, r in found)
        + "; the selection must name the parameter that tells them apart")


def _differ(st: Any, r: Mapping[str, Any], found: Iterable[tuple[Any, dict[str, Any]]]) -> str:
    """The parameters in which this run differs from the others found."""
    mine = st.parameters.get(r["id"], {})
    keys: set[str] = set()
    for st2, r2 in found:
        other = st2.parameters.get(r2["id"], {})
        keys |= {k for k in set(mine) | set(other) if not _close(mine.get(k), other.get(k))
                 or (k in mine) != (k in other)}
    shown = sorted(keys)[:4]
    text = ", ".join(f"{k} = {mine[k]:g}" if k in mine else f"no {k}" for k in shown)
    if not keys:
        text = "other FMUs or system"
    return text + (", ..." if len(keys) > 4 else "")
