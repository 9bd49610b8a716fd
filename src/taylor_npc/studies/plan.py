"""The runs of a study before they run: their content-derived ids and values.

A run id is the hash of the system's identity, its FMU hashes, the complete parameter
values and the seed, so the same case gets the same id on any machine and under any
executor.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from ..common.records import canonical_json
from ..fmi.description import fmu_sha256
from .designs import expand_design
from .schema import Study

__all__ = ["PlannedRun", "plan_runs", "run_id", "fmu_hashes"]


def run_id(identity: Mapping[str, Any], fmu_hashes: Mapping[str, str],
           parameters: Mapping[str, float], seed: int) -> str:
    """Deterministic id of a run from its content.

    Parameters
    ----------
    identity : mapping
        The system's identity (:meth:`System.identity`).
    fmu_hashes : mapping of str to str
        SHA-256 of each FMU, by instance name.
    parameters : mapping of str to float
        The complete parameter values.
    seed : int

    Returns
    -------
    str
        20 hex digits of a SHA-256 over the canonical JSON of the four.
    """
    content = {"system": identity, "fmus": dict(fmu_hashes),
               "parameters": {k: float(v) for k, v in parameters.items()}, "seed": int(seed)}
    return hashlib.sha256(canonical_json(content).encode()).hexdigest()[:20]


@dataclass(frozen=True)
class PlannedRun:
    """One run of a study, before it runs.

    Attributes
    ----------
    id : str
    parameters : dict of str to float
        Complete values: system defaults, then the study's fixed values, then the case.
    study_set : dict of str to float
        Only what the study set (fixed values and the case).
    labels : dict
        The design's values per key, as written (group level names).
    seed : int
    """

    id: str
    parameters: dict[str, float]
    study_set: dict[str, float]
    labels: dict[str, Any]
    seed: int


def plan_runs(study: Study) -> list[PlannedRun]:
    """Every distinct run of a study, in design order (duplicates dropped)."""
    defaults = study.system.parameters()
    hashes = fmu_hashes(study)
    out, seen = [], set()
    for case in expand_design(study.design, study.groups, study.seed):
        set_values = {**study.parameters, **case.parameters}
        full = {**{k: float(v) for k, v in defaults.items()}, **set_values}
        seed = case.seed if case.seed is not None else study.seed
        rid = run_id(study.system.identity(), hashes, full, seed)
        if rid in seen:
            continue
        seen.add(rid)
        out.append(PlannedRun(rid, full, set_values, dict(case.labels), seed))
    return out


_HASHES: dict[tuple[str, int, int], str] = {}


def fmu_hashes(study: Study) -> dict[str, str]:
    """SHA-256 of each of the study's FMU files, by instance name (each file hashed once
    per process while it keeps its size and modification time)."""
    out = {}
    for name, p in sorted(study.system.fmus().items()):
        st = os.stat(p)
        key = (str(Path(p).resolve()), st.st_mtime_ns, st.st_size)
        if key not in _HASHES:  # the index is rewritten every second: hash each file once
            _HASHES[key] = fmu_sha256(p)
        out[name] = _HASHES[key]
    return out
