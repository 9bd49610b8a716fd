"""Designs of experiments: which parameter values a study runs.

A design is a mapping with exactly one key:

``grid: {p: RANGE, ...}``
    Full factorial over every key, the first key varying slowest.
``zip: {p: RANGE, ...}``
    Parameters varied together; every range has the same length.
``list: [{p: VALUE, ...}, ...]``
    Explicit cases.
``random | lhs | sobol: {n: N, seed: S, scramble: B, parameters: {p: {low, high, scale}}}``
    ``n`` samples, uniform (``scale: log``: log-uniform) on ``[low, high]``: plain
    pseudo-random, Latin hypercube or Sobol (``scipy.stats.qmc``). ``seed`` defaults to
    the study's seed, so a sample is the same on every machine.
``product: [DESIGN, ...]``
    Cartesian product of designs, e.g. mismatch cases x integral action x h values.
``optimize: {parameters, objectives, constraints, trials, batch, sampler, seed, baselines}``
    No fixed cases: an optimiser (:mod:`taylor_npc.studies.optimize`) chooses each
    trial's values from the results of the trials before it. Only at the top level.
    This module turns a trial's values into a :class:`Case` (:func:`trial_case`) and
    reads the constraints (:func:`parse_constraint`).

A RANGE is a list of values, a single value, ``{start, stop, num, scale}`` (``num``
points, ends included, ``scale: log`` for geometric spacing) or ``{start, stop, step}``.
A key is a parameter, a named group (its VALUE a level name or one number per member
parameter) or ``seed`` (the run's seed).
"""

from __future__ import annotations

import inspect
import itertools
import math
import re
import warnings
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

import numpy as np

from .backends import Group

__all__ = ["Case", "expand_design", "design_size", "range_values", "Constraint", "parse_constraint",
           "trial_case", "probe_cases", "OPTIMIZE"]

#: The design kind whose cases an optimiser chooses while the study runs.
OPTIMIZE = "optimize"


@dataclass(frozen=True)
class Case:
    """One point of a design.

    Attributes
    ----------
    parameters : dict of str to float
        Values the design sets (group members expanded).
    labels : dict of str to object
        What the design said per key, for tables: a group's level name, a number.
    seed : int or None
        The run's seed when the design sets one.
    """

    parameters: Mapping[str, float] = field(default_factory=dict)
    labels: Mapping[str, Any] = field(default_factory=dict)
    seed: int | None = None

    def merged(self, other: "Case") -> "Case":
        """The case setting both this case's and ``other``'s values."""
        return Case(
            {**self.parameters, **other.parameters},
            {**self.labels, **other.labels},
            other.seed if other.seed is not None else self.seed,
        )


def range_values(spec: Any) -> list[Any]:
    """Values of a RANGE.

    Parameters
    ----------
    spec : list, scalar or mapping
        ``[v, ...]``, ``v``, ``{start, stop, num[, scale]}`` or ``{start, stop, step}``.

    Returns
    -------
    list
    """
    if isinstance(spec, list):
        return list(spec)
    if isinstance(spec, dict):
        start, stop = float(spec["start"]), float(spec["stop"])
        if "step" in spec:
            step = float(spec["step"])
            # Tolerance so that 0.005 + 3 * 0.005 reaches a stop of 0.02.
            n = int(np.floor((stop - start) / step + 1e-9)) + 1
            return [start + i * step for i in range(n)]
        num = int(spec["num"])
        if spec.get("scale", "linear") == "log":
            return [float(v) for v in np.geomspace(start, stop, num)]
        return [float(v) for v in np.linspace(start, stop, num)]
    return [spec]


def _point(key: str, value: Any, groups: Mapping[str, Group]) -> Case:
    if key == "seed":
        return Case({}, {"seed": int(value)}, int(value))
    if key in groups:
        g = groups[key]
        vec = g.levels[value] if isinstance(value, str) else value
        label = value if isinstance(value, str) else "[" + ", ".join(map(str, value)) + "]"
        return Case(dict(zip(g.parameters, map(float, vec))), {key: label})
    return Case({key: float(value)}, {key: float(value)})


def _case(values: Mapping[str, Any], groups: Mapping[str, Group]) -> Case:
    """``_combine(_point(k, v, groups) for k, v in values.items())``, without the
    intermediate cases."""
    parameters: dict[str, float] = {}
    labels: dict[str, Any] = {}
    seed = None
    for key, value in values.items():
        if key == "seed" or key in groups:
            point = _point(key, value, groups)
            parameters.update(point.parameters)
            labels.update(point.labels)
            seed = point.seed if point.seed is not None else seed
        else:
            parameters[key] = labels[key] = float(value)
    return Case(parameters, labels, seed)


def _combine(cases: Iterable[Case]) -> Case:
    out = Case()
    for c in cases:
        out = out.merged(c)
    return out


def _qmc_engine(kind: str, d: int, seed: int, scramble: bool) -> Any:
    # imported here: scipy.stats takes most of a second to import, which every command
    # (and every worker) would pay for the designs that do not sample
    from scipy.stats import qmc

    cls = qmc.LatinHypercube if kind == "lhs" else qmc.Sobol
    # scipy 1.15 renamed `seed` to `rng`; both draw the same stream for an int.
    key = "rng" if "rng" in inspect.signature(cls).parameters else "seed"
    return cls(d, scramble=scramble, **{key: seed})


def _sample(kind: str, body: Mapping[str, Any], default_seed: int) -> list[Case]:
    names = list(body["parameters"])
    specs = [body["parameters"][p] for p in names]
    n = int(body["n"])
    seed = int(body.get("seed", default_seed))
    if kind == "random":
        u = np.random.default_rng(seed).random((n, len(names)))
    else:
        engine = _qmc_engine(kind, len(names), seed, bool(body.get("scramble", True)))
        with warnings.catch_warnings():
            # Sobol warns when n is not a power of 2 (balance); the study asked for n.
            warnings.simplefilter("ignore", UserWarning)
            u = engine.random(n)
    cases = []
    for row in u:
        vals = {}
        for p, s, ui in zip(names, specs, row):
            lo, hi = float(s["low"]), float(s["high"])
            if s.get("scale", "linear") == "log":
                vals[p] = float(np.exp(np.log(lo) + ui * (np.log(hi) - np.log(lo))))
            else:
                vals[p] = float(lo + ui * (hi - lo))
        cases.append(Case(vals, dict(vals)))
    return cases


def expand_design(
    design: Mapping[str, Any], groups: Mapping[str, Group], seed: int = 0
) -> list[Case]:
    """All cases of a (validated) design, in a deterministic order.

    Parameters
    ----------
    design : mapping
        A design node as described in the module docstring.
    groups : mapping of str to Group
        Named parameter groups the design may use.
    seed : int
        Default seed of the samplers (the study's seed).

    Returns
    -------
    list of Case
    """
    (kind, body), = design.items()
    if kind == "grid":
        axes = [[_point(k, v, groups) for v in range_values(r)] for k, r in body.items()]
        return [_combine(combo) for combo in itertools.product(*axes)]
    if kind == "zip":
        axes = [[_point(k, v, groups) for v in range_values(r)] for k, r in body.items()]
        if len({len(a) for a in axes}) > 1:
            raise ValueError("zip needs ranges of equal length")
        return [_combine(combo) for combo in zip(*axes)]
    if kind == "list":  # one Case per entry, built at once: a generated list is 10^5 long
        return [_case(case, groups) for case in body]
    if kind in ("random", "lhs", "sobol"):
        return _sample(kind, body, seed)
    if kind == "product":
        factors = [expand_design(d, groups, seed) for d in body]
        return [_combine(combo) for combo in itertools.product(*factors)]
    if kind == OPTIMIZE:
        raise ValueError("an optimize design has no fixed cases: its trials are chosen while "
                         "the study runs (taylor_npc.studies.optimize)")
    raise ValueError(f"unknown design kind {kind!r}")


def design_size(design: Mapping[str, Any]) -> int:
    """The number of cases of a (validated) design, without making them: what
    :func:`expand_design` returns, before a planner drops duplicates and finished runs
    (so at least as many as the runs to do).

    Raises
    ------
    ValueError
        For an ``optimize`` design (its trials are chosen as the study runs).
    """
    (kind, body), = design.items()
    if kind == "grid":
        return math.prod(len(range_values(r)) for r in body.values())
    if kind == "zip":
        return min((len(range_values(r)) for r in body.values()), default=0)
    if kind == "list":
        return len(body)
    if kind in ("random", "lhs", "sobol"):
        return int(body["n"])
    if kind == "product":
        return math.prod(design_size(d) for d in body)
    raise ValueError(f"design kind {kind!r} has no fixed number of cases")


# --- optimize -----------------------------------------------------------------------------

_CONSTRAINT = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(<=|>=)\s*"
                         r"([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*$")


@dataclass(frozen=True)
class Constraint:
    """``metric <= limit`` or ``metric >= limit`` on a metric of the study.

    Attributes
    ----------
    metric : str
    op : str
        ``"<="`` or ``">="``.
    limit : float
    """

    metric: str
    op: str
    limit: float

    @property
    def text(self) -> str:
        return f"{self.metric} {self.op} {self.limit:g}"

    def violation(self, metrics: Mapping[str, float]) -> float:
        """Optuna's convention: <= 0 when met, else by how much it is missed; inf when
        the metric is missing or not finite (a run that cannot show it meets nothing)."""
        v = float(metrics.get(self.metric, math.nan))
        if not math.isfinite(v):
            return math.inf
        return v - self.limit if self.op == "<=" else self.limit - v

    def met(self, metrics: Mapping[str, float]) -> bool:
        return self.violation(metrics) <= 0.0


def parse_constraint(text: Any) -> Constraint | None:
    """A :class:`Constraint` from ``"tau_max <= 1000"``; None when it is not one."""
    m = _CONSTRAINT.match(text) if isinstance(text, str) else None
    if m is None:
        return None
    limit = float(m.group(3))
    return Constraint(m.group(1), m.group(2), limit) if math.isfinite(limit) else None


def trial_case(parameters: Mapping[str, Mapping[str, Any]], values: Mapping[str, Any],
               groups: Mapping[str, Group]) -> Case:
    """The case one trial runs: what its values set, labelled by the optimiser's names.

    Parameters
    ----------
    parameters : mapping
        The ``optimize.parameters`` of a (validated) study: name -> ``{low, high, scale,
        type, step}`` or ``{choices}``, either with ``sets: [parameter, ...]`` when the
        name is one of its own (``R`` setting ``controller.R_11`` and ``R_22``).
    values : mapping
        One value per name (a number, or a group's level name).
    groups : mapping of str to Group

    Returns
    -------
    Case
    """
    out = Case()
    for name, spec in parameters.items():
        v = values[name]
        if "sets" in spec:
            out = out.merged(Case({p: float(v) for p in spec["sets"]}, {name: float(v)}))
        else:
            out = out.merged(_point(name, v, groups))
    return out


def probe_cases(body: Mapping[str, Any], groups: Mapping[str, Group]) -> list[Case]:
    """Cases that validation checks against the system before an optimisation starts:
    each end of every range, every choice, every baseline."""
    params = body.get("parameters", {})
    out = []
    for name, spec in params.items():
        ends = spec["choices"] if "choices" in spec else [spec["low"], spec["high"]]
        out += [trial_case({name: spec}, {name: v}, groups) for v in ends]
    for values in (body.get("baselines") or {}).values():
        out.append(trial_case(params, values, groups))
    return out
