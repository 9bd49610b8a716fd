"""The YAML study file: loading with line numbers, and validation by JSON schema.

A study file is validated completely before any run starts. The JSON schema is built
for the study's system, so that a parameter the system does not have, a signal it does
not record, an unknown key, a wrong type and an empty range are all schema errors.
What a schema cannot say (a ``stop`` below ``start``, ``zip`` lists of unequal length)
is checked right after, with the same message format. Every problem gives one line::

    FILE:LINE: KEY.PATH: what is wrong

Study file layout
-----------------
::

    study: arm-mismatch                 # name, required
    description: free text
    system: {backend: core, model: arm} # or a path to a co-simulation system file
    seed: 0                             # default seed of every run and every sampler
    parameters: {controller.h: 0.01, mismatch: paper}  # fixed values (groups too)
    groups:                             # named parameter groups (added to the system's)
      payload:
        parameters: [delta_m2, delta_l2, delta_I2]
        levels: {nominal: [0, 0, 0], paper: [5, 0.3, 0.1666667]}
    design:                             # see :mod:`taylor_npc.studies.designs`
      product:
        - grid: {payload: [nominal, paper]}
        - grid: {h: {start: 0.005, stop: 0.02, num: 4}}
    metrics:                            # see :mod:`taylor_npc.studies.metrics`
      e_rms: {type: rms_error, signals: [q1, q2], references: [r1, r2], window: [2, 10]}
    executor: {workers: 2}              # or {scheduler: "tcp://host:8786"}
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping

import jsonschema

from ..common.limits import MAX_RUNS, MAX_SAMPLES, MAX_SUBSTEPS, controller_work
from ..common.yaml_marks import (Marks, Path_, YamlFileError, format_path, gc_paused,
                                 load_yaml_with_marks, read_yaml_text)
from .backends import Group, System, backend_names, backend_spec_schemas, resolve_system

__all__ = ["StudyError", "Study", "load_study", "build_schema"]

DESIGN_KINDS = ("grid", "zip", "list", "random", "lhs", "sobol", "product")
METRIC_TYPES = (
    "rms_error",
    "max_error",
    "steady_state_error",
    "settling_time",
    "max_control",
    "observer_error",
    "met_limits",
)
SEED_KEY = "seed"


class StudyError(YamlFileError):
    """An invalid study file; ``errors`` holds one line per problem."""


# --- The schema -------------------------------------------------------------------------

_NUM = {"type": "number"}
_NAME = {"type": "string", "pattern": r"^[A-Za-z_][A-Za-z0-9_]*$"}


def _keys(names: list[str], what: str) -> dict[str, Any]:
    """propertyNames schema restricting keys to ``names``."""
    return {"enum": sorted(names), "x-error": f"unknown {what} {{instance!r}}"}


def build_schema(
    parameters: list[str], groups: list[str], signals: list[str] | None
) -> dict[str, Any]:
    """JSON schema of a study file for a system with these names.

    Parameters
    ----------
    parameters : list of str
        The system's parameter names.
    groups : list of str
        Group names (the system's and the study's own).
    signals : list of str or None
        The signals the system records; None when not known before a run.

    Returns
    -------
    dict
        A JSON schema (draft 2020-12).
    """
    value = {
        "type": ["number", "boolean", "string", "array"],
        "items": _NUM,
        "minItems": 1,
        "x-error-type": "a number, a boolean, a group level name or a list of numbers",
    }
    range_obj = {
        "type": "object",
        "additionalProperties": False,
        "required": ["start", "stop"],
        "properties": {
            "start": _NUM,
            "stop": _NUM,
            "num": {"type": "integer", "minimum": 1},
            "step": {"type": "number", "exclusiveMinimum": 0},
            "scale": {"enum": ["linear", "log"]},
        },
        "oneOf": [
            {"required": ["num"], "not": {"required": ["step"]}},
            {"required": ["step"], "not": {"required": ["num"]}},
        ],
        "x-error-oneOf": "give exactly one of 'num' or 'step'",
    }
    rng = {
        "if": {"type": "array"},
        "then": {"type": "array", "minItems": 1, "items": {"$ref": "#/$defs/value"}},
        "else": {
            "if": {"type": "object"},
            "then": range_obj,
            "else": {"$ref": "#/$defs/value"},
        },
    }
    case_keys = list(parameters) + list(groups) + [SEED_KEY]
    keyed_ranges = {
        "type": "object",
        "minProperties": 1,
        "propertyNames": _keys(case_keys, "parameter"),
        "additionalProperties": {"$ref": "#/$defs/range"},
    }
    sampler = {
        "type": "object",
        "additionalProperties": False,
        "required": ["n", "parameters"],
        "properties": {
            "n": {"type": "integer", "minimum": 1},
            "seed": {"type": "integer", "minimum": 0},
            "scramble": {"type": "boolean"},
            "parameters": {
                "type": "object",
                "minProperties": 1,
                "propertyNames": _keys(list(parameters), "parameter"),
                "additionalProperties": {
                    "type": "object",
                    "additionalProperties": False,
                    "required": ["low", "high"],
                    "properties": {
                        "low": _NUM,
                        "high": _NUM,
                        "scale": {"enum": ["linear", "log"]},
                    },
                },
            },
        },
    }
    design = {
        "type": "object",
        "minProperties": 1,
        "maxProperties": 1,
        "x-error-minProperties": f"a design needs one of: {', '.join(DESIGN_KINDS)}",
        "x-error-maxProperties": f"a design has exactly one of: {', '.join(DESIGN_KINDS)}"
        " (combine several with 'product')",
        "additionalProperties": False,
        "properties": {
            "grid": keyed_ranges,
            "zip": keyed_ranges,
            "list": {
                "type": "array",
                "minItems": 1,
                "items": {
                    "type": "object",  # {} is a case: the system as it is
                    "propertyNames": _keys(case_keys, "parameter"),
                    "additionalProperties": {"$ref": "#/$defs/value"},
                },
            },
            "random": sampler,
            "lhs": sampler,
            "sobol": sampler,
            "product": {"type": "array", "minItems": 1, "items": {"$ref": "#/$defs/design"}},
        },
    }
    sig = {"type": "string"}
    if signals is not None:
        sig = {"enum": sorted(signals), "x-error": "the system records no signal {instance!r}"}
    siglist = {"type": "array", "minItems": 1, "items": sig}
    window = {"type": "array", "items": _NUM, "minItems": 2, "maxItems": 2}
    common = {"type": {"enum": list(METRIC_TYPES)}, "description": {"type": "string"}}
    by_type: dict[str, dict[str, Any]] = {
        "rms_error": {"signals": siglist, "references": siglist, "window": window},
        "max_error": {"signals": siglist, "references": siglist, "window": window},
        "steady_state_error": {
            "signals": siglist,
            "references": siglist,
            "tail": {"type": "number", "exclusiveMinimum": 0},
        },
        "settling_time": {
            "signals": siglist,
            "references": siglist,
            "tolerance": {"type": "number", "exclusiveMinimum": 0},
            "window": window,
        },
        "max_control": {"signals": siglist, "window": window},
        "observer_error": {
            "signals": siglist,
            "estimates": siglist,
            "window": window,
            "statistic": {"enum": ["rms", "max"]},
        },
        "met_limits": {
            "limits": {
                "type": "object",
                "minProperties": 1,
                "additionalProperties": {
                    "type": "object",
                    "minProperties": 1,
                    "additionalProperties": False,
                    "properties": {"max": _NUM, "min": _NUM},
                },
            }
        },
    }
    required = {
        "rms_error": ["signals", "references"],
        "max_error": ["signals", "references"],
        "steady_state_error": ["signals", "references"],
        "settling_time": ["signals", "references", "tolerance"],
        "max_control": ["signals"],
        "observer_error": ["signals", "estimates"],
        "met_limits": ["limits"],
    }
    metric = {
        "type": "object",
        "required": ["type"],
        "properties": {"type": common["type"]},
        "allOf": [
            {
                "if": {"properties": {"type": {"const": t}}, "required": ["type"]},
                "then": {
                    "properties": {**common, **props},
                    "required": required[t],
                    "additionalProperties": False,
                },
            }
            for t, props in by_type.items()
        ],
    }
    system = {
        "if": {"type": "string"},
        "then": {"type": "string", "minLength": 1},
        "else": {
            "type": "object",
            "required": ["backend"],
            "properties": {"backend": {"enum": backend_names()}},
            "allOf": [
                {"if": {"properties": {"backend": {"const": name}}, "required": ["backend"]},
                 "then": spec}
                for name, spec in sorted(backend_spec_schemas().items())
            ],
        },
    }
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "type": "object",
        "additionalProperties": False,
        "required": ["study", "system", "design"],
        "properties": {
            "study": {"type": "string", "minLength": 1},
            "description": {"type": "string"},
            "system": system,
            "seed": {"type": "integer", "minimum": 0},
            "parameters": {
                "type": "object",
                "propertyNames": _keys(list(parameters) + list(groups), "parameter"),
                "additionalProperties": {"$ref": "#/$defs/value"},
            },
            "groups": {
                "type": "object",
                "propertyNames": _NAME,
                "additionalProperties": {
                    "type": "object",
                    "additionalProperties": False,
                    "required": ["parameters"],
                    "properties": {
                        "parameters": {
                            "type": "array",
                            "minItems": 1,
                            "items": {
                                "enum": sorted(parameters),
                                "x-error": "unknown parameter {instance!r}",
                            },
                        },
                        "levels": {
                            "type": "object",
                            "additionalProperties": {
                                "type": "array",
                                "minItems": 1,
                                "items": _NUM,
                            },
                        },
                    },
                },
            },
            "design": {"$ref": "#/$defs/design"},
            "metrics": {
                "type": "object",
                "propertyNames": _NAME,
                "additionalProperties": {"$ref": "#/$defs/metric"},
            },
            "executor": {
                "type": "object",
                "additionalProperties": False,
                "properties": {
                    "workers": {"type": "integer", "minimum": 1},
                    "scheduler": {"type": "string", "minLength": 1},
                    "run_timeout": {"type": "number", "minimum": 0},
                },
            },
            "limits": {
                "type": "object",
                "additionalProperties": False,
                "properties": {
                    "runs": {"type": "integer", "minimum": 1},
                    "samples": {"type": "integer", "minimum": 1},
                    "substeps": {"type": "integer", "minimum": 1},
                },
            },
        },
        "$defs": {
            "value": value,
            "range": rng,
            "design": design,
            "metric": metric,
        },
    }


_TYPE_NAMES = {
    "number": "a number",
    "integer": "an integer",
    "string": "a string",
    "boolean": "a boolean",
    "array": "a list",
    "object": "a mapping",
    "null": "null",
}


def _describe(instance: Any) -> str:
    if isinstance(instance, bool):
        return f"boolean {instance}"
    if isinstance(instance, (int, float)):
        return f"number {instance}"
    if isinstance(instance, str):
        return f"string {instance!r}"
    if isinstance(instance, list):
        return "a list"
    if isinstance(instance, dict):
        return "a mapping"
    if instance is None:
        return "nothing (null)"
    return type(instance).__name__


def _schema_messages(error: jsonschema.ValidationError) -> list[tuple[Path_, bool, str]]:
    """Turn one jsonschema error into (path, points_at_key, message) triples."""
    path = tuple(error.absolute_path)
    v, schema, inst = error.validator, error.schema, error.instance
    custom = schema.get(f"x-error-{v}") if isinstance(schema, dict) else None
    if custom:
        return [(path, False, custom)]
    if v == "additionalProperties" and isinstance(inst, dict):
        known = sorted(schema.get("properties", {}))
        extra = [k for k in inst if k not in schema.get("properties", {})]
        hint = f" (expected one of: {', '.join(known)})" if known else ""
        return [(path + (k,), True, f"unknown key {k!r}{hint}") for k in extra]
    if v == "type":
        want = error.validator_value
        want = want if isinstance(want, list) else [want]
        if isinstance(schema, dict) and "x-error-type" in schema:
            expected = schema["x-error-type"]
        else:
            expected = " or ".join(_TYPE_NAMES.get(w, w) for w in want)
        return [(path, False, f"expected {expected}, got {_describe(inst)}")]
    if v == "enum":
        msg = schema.get("x-error") if isinstance(schema, dict) else None
        if msg:
            if error.relative_schema_path and "propertyNames" in error.relative_schema_path:
                return [(path + (inst,), True, msg.format(instance=inst))]
            return [(path, False, msg.format(instance=inst))]
        opts = ", ".join(map(str, error.validator_value))
        return [(path, False, f"expected one of: {opts}; got {_describe(inst)}")]
    if v == "required":
        missing = [k for k in error.validator_value if k not in inst]
        return [(path, True, f"missing required key {k!r}") for k in missing]
    if v == "minItems":
        n = error.validator_value
        if n == 1:
            return [(path, False, "empty list: at least one value is needed")]
        return [(path, False, f"needs at least {n} items, got {len(inst)}")]
    if v == "maxItems":
        return [(path, False, f"needs at most {error.validator_value} items, got {len(inst)}")]
    if v == "minProperties":
        return [(path, False, "empty mapping: at least one entry is needed")]
    if v in ("minimum", "exclusiveMinimum"):
        op = ">=" if v == "minimum" else ">"
        return [(path, False, f"must be {op} {error.validator_value}, got {inst}")]
    if v == "pattern":
        return [(path, True, f"{inst!r} is not a valid name (letters, digits, _)")]
    if v == "minLength":
        return [(path, False, "must not be empty")]
    return [(path, False, error.message)]


# --- The study --------------------------------------------------------------------------


@dataclass
class Study:
    """A validated study file.

    Attributes mirror the file's keys; ``groups`` merges the system's predefined groups
    with the file's own, and ``marks`` keeps the lines of every key.
    """

    name: str
    path: Path
    text: str
    system_spec: Mapping[str, Any] | str
    system: System
    seed: int
    parameters: dict[str, float]
    groups: dict[str, Group]
    design: dict[str, Any]
    metrics: dict[str, dict[str, Any]]
    executor: dict[str, Any]
    description: str = ""
    marks: Marks = field(default_factory=Marks)
    warnings: list[str] = field(default_factory=list)

    @property
    def base_dir(self) -> Path:
        """Folder of the study file; relative paths in it resolve against this."""
        return self.path.parent


def _design_warnings(design: Any, path: Path_ = ("design",)) -> list[tuple[Path_, bool, str]]:
    """Valid but doubtful designs: a study runs them, and says so."""
    out: list[tuple[Path_, bool, str]] = []
    if isinstance(design, dict):
        for kind, body in design.items():
            sub = path + (kind,)
            if kind == "sobol" and isinstance(body, dict) and isinstance(body.get("n"), int):
                n, dim = body["n"], len(body.get("parameters") or {})
                if n & (n - 1):
                    m = max(n.bit_length() - 1, 1)
                    out.append((sub + ("n",), False, f"warning: Sobol points are balanced only "
                                f"for n a power of 2; n = {n} loses that (use {2 ** m} or "
                                f"{2 ** (m + 1)})"))
                elif n < 2 ** max(dim, 1):
                    out.append((sub + ("n",), False, f"warning: n = {n} Sobol points for {dim} "
                                f"parameters leave most of the 2^{dim} corners of the box unvisited"))
            elif kind == "product" and isinstance(body, list):
                for i, item in enumerate(body):
                    out += _design_warnings(item, sub + (i,))
    return out


def _semantic_checks(
    data: dict[str, Any], groups: dict[str, Group], params: set[str]
) -> list[tuple[Path_, bool, str]]:
    """What a JSON schema cannot express: ranges that come out empty, lengths."""
    out: list[tuple[Path_, bool, str]] = []

    def check_value(v: Any, path: Path_, key: str) -> None:
        if key in groups:
            g = groups[key]
            if isinstance(v, str):
                if v not in g.levels:
                    levels = ", ".join(sorted(g.levels)) or "none defined"
                    out.append((path, False, f"group {key!r} has no level {v!r} (levels: {levels})"))
            elif isinstance(v, list):
                if len(v) != len(g.parameters):
                    out.append((path, False, f"group {key!r} sets {len(g.parameters)} "
                                f"parameters ({', '.join(g.parameters)}), got {len(v)} values"))
            else:
                out.append((path, False, f"group {key!r} takes a level name or a list of "
                            f"{len(g.parameters)} numbers, got {_describe(v)}"))
        elif key == SEED_KEY:
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                out.append((path, False, f"a seed is an integer >= 0, got {_describe(v)}"))
        elif isinstance(v, (str, list)):
            out.append((path, False, f"parameter {key!r} takes a number, got {_describe(v)}"))

    def check_range(r: Any, path: Path_, key: str) -> int:
        """Check one range; return its number of values (0 when empty or invalid)."""
        if isinstance(r, dict):
            start, stop, scale = r["start"], r["stop"], r.get("scale", "linear")
            if scale == "log" and (start <= 0 or stop <= 0):
                out.append((path, False, "a log range needs start > 0 and stop > 0"))
                return 0
            if "step" in r:
                if stop < start:
                    out.append((path, False, f"empty range: stop {stop} < start {start}"))
                    return 0
                if scale == "log":
                    out.append((path, False, "'step' works with a linear scale only; use 'num'"))
                    return 0
                return int(math.floor((stop - start) / r["step"] + 1e-9)) + 1
            if r["num"] > 1 and start == stop:
                out.append((path, False, f"start and stop are both {start}: use num: 1"))
            return r["num"]
        if isinstance(r, list):
            for i, v in enumerate(r):
                check_value(v, path + (i,), key)
            return len(r)
        check_value(r, path, key)
        return 1

    def check_design(d: Any, path: Path_, seen: dict[str, Path_]) -> None:
        if not isinstance(d, dict) or len(d) != 1:
            return
        (kind, body), = d.items()
        sub = path + (kind,)

        def claim(key: str, where: Path_) -> None:
            # A parameter set by two factors of one product would be silently overwritten.
            members = set(groups[key].parameters) if key in groups else {key}
            for m in members:
                if m in seen and seen[m][: len(sub)] != sub:
                    out.append((where, True, f"{m!r} is already set by {format_path(seen[m])}"))
                seen.setdefault(m, where)

        if kind in ("grid", "zip") and isinstance(body, dict):
            lengths = {}
            for key, r in body.items():
                lengths[key] = check_range(r, sub + (key,), key)
                claim(key, sub + (key,))
            if kind == "zip" and len(set(lengths.values()) - {0}) > 1:
                desc = ", ".join(f"{k}: {n}" for k, n in lengths.items())
                out.append((sub, False, f"zip needs lists of equal length, got {desc}"))
        elif kind == "list" and isinstance(body, list):
            keys: set[str] = set()
            for i, case in enumerate(body):
                for key, v in case.items():
                    check_value(v, sub + (i, key), key)
                    keys.add(key)
            for key in sorted(keys):
                claim(key, sub)
        elif kind in ("random", "lhs", "sobol") and isinstance(body, dict):
            for key, spec in body.get("parameters", {}).items():
                p = sub + ("parameters", key)
                claim(key, p)
                if spec["high"] <= spec["low"]:
                    out.append((p, False, f"empty range: high {spec['high']} <= low {spec['low']}"))
                elif spec.get("scale") == "log" and spec["low"] <= 0:
                    out.append((p, False, "a log range needs low > 0"))
        elif kind == "product" and isinstance(body, list):
            for i, item in enumerate(body):
                check_design(item, sub + (i,), seen)

    check_design(data.get("design"), ("design",), {})
    for key, v in (data.get("parameters") or {}).items():
        check_value(v, ("parameters", key), key)
    for gname in data.get("groups", {}):
        if gname in params:
            out.append((("groups", gname), True, f"group {gname!r} has the name of a parameter"))
    for gname, g in data.get("groups", {}).items():
        n = len(g.get("parameters", []))
        for lname, vec in g.get("levels", {}).items():
            if len(vec) != n:
                out.append((("groups", gname, "levels", lname), False,
                            f"level has {len(vec)} values for {n} parameters"))
    metrics = data.get("metrics", {}) or {}
    for mname, m in metrics.items():
        if not isinstance(m, dict):
            continue
        p = ("metrics", mname)
        for a, b in (("signals", "references"), ("signals", "estimates")):
            if a in m and b in m and len(m[a]) != len(m[b]):
                out.append((p + (b,), False, f"{len(m[b])} {b} for {len(m[a])} signals"))
        if "window" in m and m["window"][1] <= m["window"][0]:
            out.append((p + ("window",), False, f"empty window {m['window']}"))
        for ref in m.get("limits", {}) or {}:
            if ref not in metrics or ref == mname:
                out.append((p + ("limits", ref), True, f"no metric named {ref!r} to limit"))
            elif metrics[ref].get("type") == "met_limits":
                out.append((p + ("limits", ref), True, "a limit on another met_limits metric"))
    return out


def _plain_value(v: Any) -> bool:
    """Whether ``v`` is certainly valid as the schema's ``value`` (``$defs/value``): a
    number, a boolean, a string or a non-empty list of numbers. Unsure is False."""
    t = type(v)
    if t is float or t is int or t is str or t is bool:
        return True
    return t is list and bool(v) and all(type(x) is float or type(x) is int for x in v)


def _thin_design_lists(data: dict[str, Any], names: set[str] | None
                       ) -> tuple[dict[str, Any], dict[Path_, list[int]]]:
    """The study with its design's long lists cut to what the schema must look at.

    A generated study has design lists of 10^4 or 10^5 cases; jsonschema takes tens of
    microseconds for each. A case whose keys are all known names (``names``; None: any)
    and whose values are all plain (:func:`_plain_value`) is valid by the schema's
    ``list`` items, and a plain value valid in a grid or zip list, so only the first
    entry of each list (which keeps ``minItems`` as it is) and the other entries are
    validated. Returns the thinned document and, for each thinned list, the index in
    the original of each entry kept (to give messages the original paths).
    """
    where_from: dict[Path_, list[int]] = {}

    def keep(items: list[Any], ok: Callable[[Any], bool], path: Path_) -> list[Any]:
        kept = [0] + [i for i in range(1, len(items)) if not ok(items[i])]
        if len(kept) >= len(items):  # nothing to cut (or an empty list, for minItems)
            return items
        where_from[path] = kept
        return [items[i] for i in kept]

    def case_ok(case: Any) -> bool:
        if type(case) is not dict:
            return False
        for k, v in case.items():
            if (names is not None and k not in names) or not _plain_value(v):
                return False
        return True

    def design(d: Any, path: Path_) -> Any:
        if not isinstance(d, dict) or len(d) != 1:
            return d
        (kind, body), = d.items()
        sub = path + (kind,)
        if kind == "list" and isinstance(body, list):
            return {kind: keep(body, case_ok, sub)}
        if kind in ("grid", "zip") and isinstance(body, dict):
            return {kind: {k: keep(r, _plain_value, sub + (k,)) if isinstance(r, list) else r
                           for k, r in body.items()}}
        if kind == "product" and isinstance(body, list):
            return {kind: [design(x, sub + (i,)) for i, x in enumerate(body)]}
        return d

    if "design" not in data:
        return data, where_from
    thin = dict(data)
    thin["design"] = design(data["design"], ("design",))
    return thin, where_from


def _original_path(path: Path_, where_from: dict[Path_, list[int]]) -> Path_:
    """A path in the thinned document (:func:`_thin_design_lists`) in the original."""
    for i in range(len(path) - 1):
        kept = where_from.get(path[: i + 1])
        if kept is not None and isinstance(path[i + 1], int):
            return path[: i + 1] + (kept[path[i + 1]],) + path[i + 2:]
    return path


def _at(data: Any, path: Path_) -> Any:
    for p in path:
        data = data[p]
    return data


def _range_size(r: Any) -> float:
    if isinstance(r, dict):
        if "step" in r:
            return max(0.0, math.floor((r["stop"] - r["start"]) / r["step"] + 1e-9) + 1)
        return float(r["num"])
    return float(len(r)) if isinstance(r, list) else 1.0


def design_size(d: Mapping[str, Any], groups: Mapping[str, Group]) -> float:
    """Number of cases of a validated design, computed without expanding it."""
    (kind, body), = d.items()
    if kind == "grid":
        return math.prod(_range_size(r) for r in body.values())
    if kind == "zip":
        return max(_range_size(r) for r in body.values())
    if kind == "list":
        return float(len(body))
    if kind in ("random", "lhs", "sobol"):
        return float(body["n"])
    return math.prod(design_size(x, groups) for x in body)


#: The parameters (by variable name) that set a sampled controller's cost.
_COST_PARAMETERS = ("Ts", "theta", "observer", "observer_substeps")


def _run_checks(data: Mapping[str, Any], system: System, groups: Mapping[str, Group],
                marks: Marks, max_samples: int,
                max_substeps: int = MAX_SUBSTEPS) -> list[tuple[Path_, bool, str]]:
    """Checks of every case of the (already size-checked) design against the system.

    A Boolean FMU parameter takes true/false (0/1); an Integer one a whole number; the
    run's time span must be non-empty and not exceed ``max_samples``; a metric window
    must lie inside the run; a sampled controller's samples times observer sub-steps
    must not exceed ``max_substeps`` (:func:`~taylor_npc.common.limits.controller_work`).
    """
    from .designs import expand_design

    out: list[tuple[Path_, bool, str]] = []
    types = getattr(system, "parameter_types", lambda: {})()
    span = getattr(system, "time_span", None)
    fixed = _fixed_values(data.get("parameters") or {}, groups)
    defaults = system.parameters()

    def where(key: str) -> Path_:
        if key in (data.get("parameters") or {}):
            return ("parameters", key)
        return ("design",)

    seen: set[tuple[str, float]] = set()
    spans: set[tuple[float, float, float]] = set()

    def check_types(values: Mapping[str, float]) -> None:
        for key, v in values.items():
            if (key, v) in seen:
                continue
            seen.add((key, v))
            kind = types.get(key)
            if kind == "Boolean" and v not in (0.0, 1.0):
                out.append((where(key), False, f"{key} is a Boolean (true/false or 0/1), got {v:g}"))
            elif kind == "Integer" and not float(v).is_integer():
                out.append((where(key), False, f"{key} is an Integer, got {v:g}"))

    # A fixed value the design overrides is as meaningless when it is out of range, so
    # the fixed values are checked alone too, then each case over them.
    base = {**defaults, **fixed}
    cost_keys = [k for k in base if k.rpartition(".")[2] in _COST_PARAMETERS]
    costs_seen: set[tuple] = set()

    def check_costs(values: Mapping[str, float], t_span: tuple[float, ...]) -> None:
        costly = tuple((k, values[k]) for k in cost_keys)
        if (t_span, costly) not in costs_seen:
            costs_seen.add((t_span, costly))
            for key, msg in controller_work(dict(costly), t_span[0], t_span[1], max_substeps):
                out.append((where(key), False, msg))

    check_types(fixed)
    if span is not None:
        spans.add(tuple(span(base)))
        check_costs(base, tuple(span(base)))
    for case in expand_design(data["design"], groups, int(data.get("seed", 0))):
        check_types(case.parameters)
        if span is not None:
            view = _Over(case.parameters, base)
            t_span = tuple(span(view))
            spans.add(t_span)
            check_costs(view, t_span)
    for start, stop, step in sorted(spans):
        where_t = where("experiment.stop")
        if not stop > start:
            out.append((where_t, False, f"experiment.stop {stop:g} must be greater than "
                        f"start {start:g}"))
        elif (stop - start) / step > max_samples:
            out.append((where_t, False, f"{(stop - start) / step:.6g} samples per run "
                        f"(stop {stop:g} s, step {step:g} s), the limit is {max_samples} "
                        "(raise it with limits.samples or --max-samples)"))
        for mname, m in (data.get("metrics") or {}).items():
            w = m.get("window") if isinstance(m, dict) else None
            if w and (w[0] < start or w[0] >= stop):
                out.append((("metrics", mname, "window"), False,
                            f"window {w} starts outside the run [{start:g}, {stop:g}] s"))
    return sorted(set(out), key=lambda m: (m[0] != ("design",), str(m)))[:20]


class _Over(Mapping[str, float]):
    """``{**base, **top}`` as a view: a case over the complete values, without copying
    the system's every default for each of 10^5 cases."""

    __slots__ = ("top", "base")

    def __init__(self, top: Mapping[str, float], base: Mapping[str, float]) -> None:
        self.top, self.base = top, base

    def __getitem__(self, key: str) -> float:
        top = self.top
        return top[key] if key in top else self.base[key]

    def __iter__(self) -> Iterator[str]:
        yield from self.top
        yield from (k for k in self.base if k not in self.top)

    def __len__(self) -> int:
        return len(self.top) + sum(k not in self.top for k in self.base)


def _fixed_values(given: Mapping[str, Any], groups: Mapping[str, Group]) -> dict[str, float]:
    """The study's fixed values, groups expanded (``mismatch: paper``)."""
    out: dict[str, float] = {}
    for key, v in given.items():
        if key in groups:
            vec = groups[key].levels[v] if isinstance(v, str) else v
            out.update(zip(groups[key].parameters, map(float, vec)))
        else:
            out[key] = float(v)
    return out


def load_study(path: str | Path, max_runs: int | None = None,
               max_samples: int | None = None, max_substeps: int | None = None) -> Study:
    """Read and validate a study file.

    Parameters
    ----------
    path : str or Path
    max_runs, max_samples, max_substeps : int, optional
        Limits on the design's runs, on the samples of one run and on its controller
        samples times observer sub-steps; default the study's ``limits`` key, else
        :mod:`taylor_npc.common.limits`.

    Returns
    -------
    Study

    Raises
    ------
    StudyError
        With one line per problem, each naming the file, the line and the key path.
    """
    with gc_paused():  # see gc_paused: a generated design is a million small objects
        return _load_study(Path(path), max_runs, max_samples, max_substeps)


def _load_study(path: Path, max_runs: int | None, max_samples: int | None,
                max_substeps: int | None = None) -> Study:
    fname = str(path)
    try:
        text = read_yaml_text(path, fname)
        data, marks, errors = load_yaml_with_marks(text, fname)
    except YamlFileError as exc:
        raise StudyError(exc.errors) from None

    def fmt(items: list[tuple[Path_, bool, str]]) -> list[str]:
        rows = []
        for p, at_key, msg in items:
            rows.append((marks.line(p, of_key=at_key), f"{format_path(p)}: {msg}"))
        return [f"{fname}:{line}: {m}" for line, m in sorted(set(rows))]

    if not isinstance(data, dict):
        raise StudyError(errors + [f"{fname}:1: (top level): a study file is a mapping with "
                                   "keys study, system, design"])
    bad = marks.first_nonfinite
    if bad is not None:
        raise StudyError(errors + fmt([(bad, False, "expected a finite number, got "
                                        f"{_at(data, bad)!r}")]))

    # The system first: its parameter and signal names go into the schema.
    system = None
    sys_spec = data.get("system")
    params: list[str] = []
    sys_groups: dict[str, Group] = {}
    signals: list[str] | None = None
    generic = build_schema([], [], None)
    # Only the system key against the generic schema: the whole document against it would
    # flag every parameter name of the design (the generic schema knows none).
    system_only = {"type": "object", "properties": {"system": generic["properties"]["system"]}}
    sys_errors = list(jsonschema.Draft202012Validator(system_only).iter_errors(
        {"system": sys_spec}))
    if sys_spec is None:
        pass  # reported by the schema as a missing required key
    elif sys_errors:
        errors += fmt([m for e in sys_errors for m in _schema_messages(e)])
    else:
        try:
            system = resolve_system(sys_spec, path.parent)
            params = sorted(system.parameters())
            sys_groups = dict(system.groups())
            signals = system.signal_names()
        except Exception as exc:  # any failure to build the system is a study error
            where = ("system",) if isinstance(sys_spec, str) else ("system", "backend")
            errors += fmt([(where, False, f"cannot load the system: {exc}")])

    file_groups = {}
    if isinstance(data.get("groups"), dict):
        for gname, g in data["groups"].items():
            if isinstance(g, dict) and isinstance(g.get("parameters"), list):
                levels = g.get("levels") if isinstance(g.get("levels"), dict) else {}
                file_groups[gname] = Group(tuple(g["parameters"]),
                                           {k: tuple(v) for k, v in levels.items()
                                            if isinstance(v, list)})
    groups = {**sys_groups, **file_groups}

    if system is None and sys_spec is not None and not errors:
        errors += fmt([(("system",), False, "cannot load the system")])
    schema = build_schema(params, sorted(groups), signals) if system else generic
    validator = jsonschema.Draft202012Validator(schema)
    schema_errors = []
    names = set(params) | set(groups) | {SEED_KEY} if system is not None else None
    thin, where_from = _thin_design_lists(data, names)
    for e in validator.iter_errors(thin):
        if system is None and tuple(e.absolute_path)[:1] == ("system",):
            continue  # already reported
        if system is None and e.validator == "enum" and "propertyNames" in e.relative_schema_path:
            continue  # without a system every parameter name is "unknown"
        schema_errors.extend((_original_path(p, where_from), k, m)
                             for p, k, m in _schema_messages(e))
    if system is not None:
        try:
            semantic = _semantic_checks(data, groups, set(params))
        except (KeyError, TypeError, AttributeError, ValueError, ArithmeticError):
            # Only reached when the schema already failed on that part: its message
            # says what is wrong there.
            semantic = []
        reported = {p for p, _, _ in schema_errors}
        schema_errors += [m for m in semantic if m[0] not in reported]
    errors += fmt(schema_errors)
    if errors:
        raise StudyError(errors)
    assert system is not None
    limits = dict(data.get("limits") or {})
    max_runs = int(max_runs if max_runs is not None else limits.get("runs", MAX_RUNS))
    max_samples = int(max_samples if max_samples is not None
                      else limits.get("samples", MAX_SAMPLES))
    max_substeps = int(max_substeps if max_substeps is not None
                       else limits.get("substeps", MAX_SUBSTEPS))
    n_runs = design_size(data["design"], groups)
    if n_runs > max_runs:
        raise StudyError(fmt([(("design",), True, f"{n_runs:.6g} runs, the limit is {max_runs} "
                               "(raise it with limits.runs or --max-runs)")]))
    errors += fmt(_run_checks(data, system, groups, marks, max_samples, max_substeps))
    if errors:
        raise StudyError(errors)

    return Study(
        name=data["study"],
        description=data.get("description", ""),
        path=path,
        text=text,
        system_spec=sys_spec,
        system=system,
        seed=int(data.get("seed", 0)),
        parameters=_fixed_values(data.get("parameters") or {}, groups),
        groups=groups,
        design=data["design"],
        metrics=data.get("metrics") or {},
        executor=data.get("executor") or {},
        marks=marks,
        warnings=fmt(_design_warnings(data["design"])),
    )
