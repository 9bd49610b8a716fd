"""The runs of a study before they run: their content-derived ids and values.

A run id is the hash of the system's identity, the hashes of the FMUs *that run*
loads, the complete parameter values and the seed, so the same case gets the same id
on any machine and under any executor, and a rebuilt FMU changes the ids of exactly
the runs that load it.

Which FMU files a run loads is a function of the system and the run's parameters
(:func:`run_fmus`): a system may switch its FMUs per run (the co-simulation backend's
``fmus`` group picks the Python FMUs or their native twins), and the paths are
resolved as the system resolves them (``$TAYLOR_NPC_FMU_DIR``, ``fmu_dir``, ...). The
planner, the provenance record, the attachments of the run file and the check in the
worker all use that one function.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

from ..common.records import RunFailure, canonical_json
from ..fmi.description import fmu_sha256
from .designs import expand_design
from .schema import Study

__all__ = ["PlannedFmu", "PlannedRun", "base_parameters", "plan_runs", "run_id", "run_fmus",
           "planned_fmus", "fmu_hashes"]


def run_id(identity: Mapping[str, Any], fmu_hashes: Mapping[str, str],
           parameters: Mapping[str, float], seed: int) -> str:
    """Deterministic id of a run from its content.

    Parameters
    ----------
    identity : mapping
        The system's identity (:meth:`System.identity`).
    fmu_hashes : mapping of str to str
        SHA-256 of each FMU the run loads, by instance name.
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


class _Fragments:
    """The canonical JSON of ``{**base, **varying}`` from the ``"key":value`` fragments
    of ``base``, written once, and those of the few ``varying`` values: a run of a
    study sets two of its system's sixty parameters, and encoding all sixty (sorting
    the keys, formatting each number) was most of what planning cost per run.

    The text is the one ``json.dumps(..., sort_keys=True, separators=(",", ":"))``
    writes: keys in sorted order, each as ``json.dumps`` quotes it, each finite float
    by ``float.__repr__`` (what both of json's encoders use).
    """

    def __init__(self, base: Mapping[str, Any]) -> None:
        self.keys = sorted(base)
        self.pos = {k: i for i, k in enumerate(self.keys)}
        self.heads = [json.dumps(k) + ":" for k in self.keys]
        values = [float(base[k]) for k in self.keys]
        self.finite = all(map(math.isfinite, values))
        self.frags = [h + repr(v) for h, v in zip(self.heads, values)]

    def body(self, varying: Mapping[str, Any]) -> str | None:
        """The JSON, or None where it cannot be assembled here (a key that is not in
        ``base``, a value JSON cannot hold as a number)."""
        if not self.finite:
            return None
        frags = self.frags.copy()
        for k, v in varying.items():
            i = self.pos.get(k)
            v = float(v)
            if i is None or not math.isfinite(v):
                return None
            frags[i] = self.heads[i] + repr(v)
        return "{" + ",".join(frags) + "}"


def _run_ids(identity: Mapping[str, Any], fmu_hashes: Mapping[str, str],
             base: Mapping[str, Any] | None = None) -> Callable[..., str]:
    """:func:`run_id` for one system: the same ids, with the JSON of the system's
    identity and of the FMU hashes written once instead of once per run (a study of
    10^5 runs spent most of its planning there).

    The canonical JSON of the content is its four keys in sorted order, so it is the
    concatenation of their parts. With ``base`` (the values every run starts from),
    ``rid(parameters, seed, varying)`` for ``parameters == {**base, **varying}``
    writes only the ``varying`` values (:class:`_Fragments`).
    """
    head = '{"fmus":' + canonical_json(dict(fmu_hashes)) + ',"parameters":'
    tail = ',"system":' + canonical_json(identity) + "}"
    fragments = _Fragments(base) if base is not None else None

    def rid(parameters: Mapping[str, float], seed: int,
            varying: Mapping[str, Any] | None = None) -> str:
        body = (fragments.body(varying) if fragments is not None and varying is not None
                else None)
        if body is not None:
            text = f'{head}{body},"seed":{int(seed)}{tail}'
            return hashlib.sha256(text.encode()).hexdigest()[:20]
        values = {k: float(v) for k, v in parameters.items()}
        if all(map(math.isfinite, values.values())):  # what jsonable would leave as it is
            body = json.dumps(values, sort_keys=True, separators=(",", ":"), allow_nan=False)
        else:
            body = canonical_json(values)
        text = f'{head}{body},"seed":{int(seed)}{tail}'
        return hashlib.sha256(text.encode()).hexdigest()[:20]

    return rid


@dataclass(frozen=True)
class PlannedFmu:
    """One FMU file a run loads, as it was when the study was planned.

    Attributes
    ----------
    path : str
        Resolved absolute path.
    sha256 : str
    size : int
        Bytes; with ``mtime_ns`` what the worker checks before the run (cheaper than
        hashing again, and any rebuild changes the modification time).
    mtime_ns : int
    """

    path: str
    sha256: str
    size: int
    mtime_ns: int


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
    fmus : dict of str to PlannedFmu
        The FMU files this run loads, by instance name (empty for a system without
        FMUs, and for a run whose FMUs cannot be resolved: it then fails when it runs,
        with the reason).
    """

    id: str
    parameters: dict[str, float]
    study_set: dict[str, float]
    labels: dict[str, Any]
    seed: int
    fmus: dict[str, PlannedFmu] = field(default_factory=dict)

    @property
    def fmu_sha256(self) -> dict[str, str]:
        """SHA-256 of each FMU the run loads, by instance name."""
        return {n: f.sha256 for n, f in self.fmus.items()}


_PATH = type(Path())


def run_fmus(system: Any, parameters: Mapping[str, float]) -> dict[str, Path]:
    """The FMU files a run of ``system`` with these complete parameters loads.

    A system that switches its FMUs per run says so with a method
    ``fmus_for(parameters)``; otherwise every run loads ``system.fmus()``.

    Raises
    ------
    RunFailure
        When the system cannot resolve the run's FMUs (the native twins not built).
    """
    fmus_for = getattr(system, "fmus_for", None)
    found = fmus_for(parameters) if fmus_for is not None else system.fmus()
    # the system's own Path objects as they are (they cache their text): a Path made
    # again per run and FMU was half of what planning a short study cost
    return {n: p if type(p) is _PATH else Path(p) for n, p in sorted(found.items())}


def base_parameters(study: Study) -> dict[str, float]:
    """What every run of a study starts from: the system's defaults, then the study's
    fixed values (a run's complete parameters are these with its case's over them)."""
    return {**{k: float(v) for k, v in study.system.parameters().items()}, **study.parameters}


def plan_runs(study: Study) -> list[PlannedRun]:
    """Every distinct run of a study, in design order (duplicates dropped)."""
    identity = study.system.identity()
    base = base_parameters(study)
    files: dict[tuple, dict[str, PlannedFmu]] = {}
    ids: dict[tuple, Callable[..., str]] = {}  # per set of FMU files
    out, seen = [], set()
    # A system that loads the same FMUs in every run (no fmus_for) is resolved once.
    per_run = getattr(study.system, "fmus_for", None) is not None
    fmus = planned_fmus(study.system, base, files)
    for case in expand_design(study.design, study.groups, study.seed):
        set_values = {**study.parameters, **case.parameters}
        full = {**base, **case.parameters}
        seed = case.seed if case.seed is not None else study.seed
        if per_run:
            fmus = planned_fmus(study.system, full, files)
        key = tuple(sorted((n, f.sha256) for n, f in fmus.items()))
        if key not in ids:
            ids[key] = _run_ids(identity, dict(key), base)
        rid = ids[key](full, seed, case.parameters)
        if rid in seen:
            continue
        seen.add(rid)
        out.append(PlannedRun(rid, full, set_values, dict(case.labels), seed, fmus))
    return out


def planned_fmus(system: Any, parameters: Mapping[str, float],
                 cache: dict[tuple, dict[str, PlannedFmu]] | None = None
                 ) -> dict[str, PlannedFmu]:
    """:func:`run_fmus` with each file's hash, size and modification time; empty when
    the run's FMUs cannot be resolved (the run reports why when it runs).

    ``cache`` keeps the result per set of paths: planning 10^5 runs on the same three
    files looks each up once.
    """
    try:
        paths = run_fmus(system, parameters)
    except RunFailure:
        return {}
    key = tuple((n, str(p)) for n, p in paths.items())
    if cache is not None and key in cache:
        return cache[key]
    out = {}
    for name, p in paths.items():
        resolved = p.resolve()
        st = os.stat(resolved)
        out[name] = PlannedFmu(str(resolved), _sha256(resolved, st), st.st_size, st.st_mtime_ns)
    if cache is not None:
        cache[key] = out
    return out


_HASHES: dict[tuple[str, int, int], str] = {}


def _sha256(path: Path, st: os.stat_result) -> str:
    # Each file is hashed once per process while it keeps its size and modification
    # time: a study plans hundreds of runs on the same three FMUs.
    key = (str(path), st.st_mtime_ns, st.st_size)
    if key not in _HASHES:
        _HASHES[key] = fmu_sha256(path)
    return _HASHES[key]


def fmu_hashes(study: Study) -> dict[str, str]:
    """SHA-256 of each FMU file of the study's system as its file names them, by
    instance name (a run may load others: :attr:`PlannedRun.fmus` has those)."""
    out = {}
    for name, p in sorted(study.system.fmus().items()):
        resolved = Path(p).resolve()
        out[name] = _sha256(resolved, os.stat(resolved))
    return out
