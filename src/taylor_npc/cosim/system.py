"""The YAML system file: FMUs, parameters, connections and the experiment.

Layout::

    system: arm-paper                  # name, required
    description: free text
    fmu_dir: ../build/fmus             # optional; where `fmu:` names are looked up
    fmus: python                       # optional: python (default) or native, the C twins
                                       # (`build_fmu.py --native`), looked up in native/
    experiment: {start: 0.0, stop: 3.0, step: 0.001}   # step: base communication step, s
    components:
      reference: {fmu: ArmReference.fmu}
      controller:
        fmu: ArmController.fmu
        step: 1                        # its step as a multiple of the base step (default 1),
                                       # or step_size: 0.002 in seconds (a multiple of it)
        parameters: {theta: 50.0, observer: true}
      plant: {fmu: TwoLinkArm.fmu, parameters: {delta_m2: 5.0}}
    connections:                       # "from_component.output -> to_component.input"
      - plant.q1 -> controller.q1
    record: [controller.e1_2]          # extra variables to record (connections always are)

An FMU named in ``fmu:`` is looked up, in order, relative to the system file,
in ``$TAYLOR_NPC_FMU_DIR``, in ``fmu_dir`` (relative to the system file) and in
``./build/fmus``; with ``fmus: native`` in the ``native/`` folder of each of these
(the native twin has the same file name, variables and behaviour).  The file is validated completely before anything runs:
structure by a JSON schema, then every name against the FMUs' model
descriptions.  Each problem is one line ``FILE:LINE: KEY.PATH: message``.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jsonschema

from ..common.limits import MAX_SAMPLES, MAX_SUBSTEPS, controller_work
from ..common.yaml_marks import (YamlFileError, first_nonfinite, format_path, load_yaml_with_marks,
                                 read_yaml_text)

__all__ = [
    "SystemFileError",
    "Connection",
    "ComponentSpec",
    "SystemSpec",
    "load_system",
    "system_from_dict",
    "cost_problems",
    "find_fmu",
]


class SystemFileError(YamlFileError):
    """An invalid system file; ``errors`` holds one line per problem."""


@dataclass(frozen=True)
class Connection:
    """``src.output -> dst.input``."""

    src: str
    output: str
    dst: str
    input: str

    def __str__(self) -> str:
        return f"{self.src}.{self.output} -> {self.dst}.{self.input}"


@dataclass
class ComponentSpec:
    """One FMU instance of the system."""

    name: str
    fmu: Path
    step: int = 1
    parameters: dict[str, Any] = field(default_factory=dict)


@dataclass
class SystemSpec:
    """A validated system: components in file order, connections, experiment."""

    name: str
    components: dict[str, ComponentSpec]
    connections: list[Connection]
    start: float
    stop: float
    step: float
    record: list[tuple[str, str]] = field(default_factory=list)
    description: str = ""
    source: Path | None = None
    fmus: str = "python"

    def with_parameters(self, overrides: dict[str, Any]) -> "SystemSpec":
        """A copy with ``{"component.parameter": value}`` overrides applied (not re-validated)."""
        comps = {}
        for name, c in self.components.items():
            comps[name] = ComponentSpec(c.name, c.fmu, c.step, dict(c.parameters))
        for key, value in overrides.items():
            comp, _, var = key.partition(".")
            if comp not in comps or not var:
                raise KeyError(f"no component {comp!r} in system {self.name!r} (override {key!r})")
            comps[comp].parameters[var] = value
        return SystemSpec(self.name, comps, list(self.connections), self.start, self.stop, self.step,
                          list(self.record), self.description, self.source, self.fmus)


#: The twins a system file can name with ``fmus:``: pythonfmu FMUs or their native C twins.
TWINS = ("python", "native")

_IDENT = r"[A-Za-z_][A-Za-z0-9_]*"
_CONN = re.compile(rf"^\s*({_IDENT})\.(\S+)\s*->\s*({_IDENT})\.(\S+)\s*$")
_VAR = {"type": "string", "pattern": rf"^{_IDENT}\.\S+$"}
_POS = {"type": "number", "exclusiveMinimum": 0}

SCHEMA: dict[str, Any] = {
    "type": "object",
    "additionalProperties": False,
    "required": ["system", "experiment", "components"],
    "properties": {
        "system": {"type": "string", "minLength": 1},
        "description": {"type": "string"},
        "fmu_dir": {"type": "string"},
        "fmus": {"enum": list(TWINS)},
        "experiment": {
            "type": "object",
            "additionalProperties": False,
            "required": ["stop", "step"],
            "properties": {"start": {"type": "number"}, "stop": {"type": "number"}, "step": _POS},
        },
        "components": {
            "type": "object",
            "minProperties": 1,
            "propertyNames": {"pattern": rf"^{_IDENT}$"},
            "additionalProperties": {
                "type": "object",
                "additionalProperties": False,
                "required": ["fmu"],
                "properties": {
                    "fmu": {"type": "string", "minLength": 1},
                    "step": {"type": "integer", "minimum": 1},
                    "step_size": _POS,
                    "parameters": {
                        "type": "object",
                        "additionalProperties": {"type": ["number", "boolean", "string"]},
                    },
                },
            },
        },
        "connections": {"type": "array", "items": {"type": "string", "pattern": _CONN.pattern}},
        "record": {"type": "array", "items": _VAR},
    },
}


def find_fmu(name: str, base_dir: Path, fmu_dir: str | None = None,
             fmus: str = "python") -> Path | None:
    """Resolve an FMU file name by the search order of the module docstring."""
    sub = "native" if fmus == "native" else ""
    candidates = [base_dir / sub / name]
    env = os.environ.get("TAYLOR_NPC_FMU_DIR")
    if env:  # an explicit choice for this run wins over the file's default folder
        candidates.append(Path(env) / sub / name)
    if fmu_dir:
        candidates.append(base_dir / fmu_dir / sub / name)
    candidates.append(Path.cwd() / "build" / "fmus" / sub / name)
    for c in candidates:
        if c.is_file():
            return c.resolve()
    return None


def _schema_message(err: jsonschema.ValidationError) -> str:
    if err.validator == "additionalProperties" and isinstance(err.instance, dict):
        allowed = set(err.schema.get("properties", {}))
        extra = [k for k in err.instance if k not in allowed]
        return f"unknown key {extra[0]!r} (expected one of: {', '.join(sorted(allowed))})"
    if err.validator == "pattern" and err.schema is SCHEMA["properties"]["connections"]["items"]:
        return f"{err.instance!r} is not a connection 'component.output -> component.input'"
    if err.validator == "pattern" and err.schema is _VAR:
        return f"{err.instance!r} is not a variable 'component.variable'"
    if err.validator == "type":
        return f"expected {err.validator_value}, got {type(err.instance).__name__} {err.instance!r}"
    return err.message


def load_system(path: str | Path, overrides: dict[str, Any] | None = None,
                fmus: str | None = None, max_samples: int = MAX_SAMPLES,
                max_substeps: int = MAX_SUBSTEPS) -> SystemSpec:
    """Read and validate a system file.

    Parameters
    ----------
    path : str or Path
    overrides : dict, optional
        ``{"component.parameter": value}`` applied before validation, so a
        study's parameters are checked against the FMUs like the file's own.
    fmus : {"python", "native"}, optional
        The twins to run, in place of the file's ``fmus`` key.
    max_samples, max_substeps : int
        Limits on the run's samples and on its controllers' samples times observer
        sub-steps (:mod:`taylor_npc.common.limits`).

    Raises
    ------
    SystemFileError
        With one line per problem; nothing has been run.
    """
    path = Path(path)
    if not path.exists():
        raise SystemFileError([f"{path}: system file not found"])
    try:  # read_yaml_text refuses a FIFO or a device before any read could block
        data, marks, errors = load_yaml_with_marks(read_yaml_text(path), str(path))
    except YamlFileError as exc:
        raise SystemFileError(exc.errors) from None
    return system_from_dict(data, path, marks, errors, overrides, fmus, max_samples,
                            max_substeps)


def system_from_dict(data: Any, path: Path, marks=None, errors: list[str] | None = None,
                     overrides: dict[str, Any] | None = None,
                     fmus: str | None = None,
                     max_samples: int = MAX_SAMPLES,
                     max_substeps: int = MAX_SUBSTEPS) -> SystemSpec:
    """Validate an already parsed system document (see :func:`load_system`)."""
    from ..fmi.description import describe_fmu  # fmpy is needed only from here on

    errors = list(errors or [])
    fname = str(path)

    def line(p: tuple) -> int:
        return marks.line(p) if marks is not None else 1

    def err(p: tuple, msg: str) -> None:
        errors.append(f"{fname}:{line(p)}: {format_path(p)}: {msg}")

    if not isinstance(data, dict):
        raise SystemFileError([f"{fname}:1: (top level): expected a mapping of system keys"])
    bad = first_nonfinite(data)
    if bad is not None:
        raise SystemFileError([f"{fname}:{line(bad)}: {format_path(bad)}: expected a finite "
                               "number, got " + repr(_get(data, bad))])
    for e in sorted(jsonschema.Draft7Validator(SCHEMA).iter_errors(data), key=lambda e: list(e.absolute_path)):
        err(tuple(e.absolute_path), _schema_message(e))
    if errors:
        raise SystemFileError(errors)

    if fmus is not None and fmus not in TWINS:
        raise SystemFileError([f"{fname}: fmus: must be one of {', '.join(TWINS)}, got {fmus!r}"])
    twins = fmus or data.get("fmus", "python")
    exp = data["experiment"]
    start, stop, step = float(exp.get("start", 0.0)), float(exp["stop"]), float(exp["step"])
    if not stop > start:
        err(("experiment", "stop"), f"stop ({stop:g}) must be greater than start ({start:g})")
    elif (stop - start) / step > max_samples:
        err(("experiment", "step"), f"{(stop - start) / step:.6g} samples from start to stop, "
            f"the limit is {max_samples}")
    base = path.parent
    comps: dict[str, ComponentSpec] = {}
    descs = {}
    for name, c in data["components"].items():
        fmu = find_fmu(c["fmu"], base, data.get("fmu_dir"), twins)
        if fmu is None:
            where, build = ("native/ of ", " --native") if twins == "native" else ("", "")
            err(("components", name, "fmu"), f"FMU {c['fmu']!r} not found (looked in {where}the file's "
                f"folder, $TAYLOR_NPC_FMU_DIR, fmu_dir and ./build/fmus; build them with "
                f"`taylor-npc build-fmus{build}`)")
            continue
        try:
            descs[name] = describe_fmu(fmu)
        except Exception as exc:  # a broken zip or XML: one line, not a traceback
            err(("components", name, "fmu"), f"cannot read {fmu}: {exc}")
            continue
        multiple = int(c.get("step", 1))
        if "step_size" in c:
            ratio = float(c["step_size"]) / step
            if "step" in c:
                err(("components", name, "step_size"), "give either step (a multiple) or step_size (seconds), not both")
            elif abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
                err(("components", name, "step_size"),
                    f"{c['step_size']:g} s is not a multiple of the base step {step:g} s")
            else:
                multiple = int(round(ratio))
        params = dict(c.get("parameters", {}))
        for key, value in (overrides or {}).items():
            comp, _, var = key.partition(".")
            if comp == name:
                params[var] = value
        comps[name] = ComponentSpec(name, fmu, multiple, params)
        for pname, value in params.items():
            p = ("components", name, "parameters", pname)
            key = f"{name}.{pname}"
            if key in (overrides or {}):  # blame the command line, not the file
                where = lambda msg, key=key: errors.append(f"--set {key}: {msg}")  # noqa: E731
            else:
                where = lambda msg, p=p: err(p, msg)  # noqa: E731
            v = descs[name].variables.get(pname)
            if v is None:
                where(f"{c['fmu']} has no variable {pname!r}")
            elif v.causality not in ("parameter", "input") and v.initial not in ("exact", "approx"):
                where(f"{c['fmu']}.{pname} is {v.causality} and cannot be set")
            elif not _type_ok(v.type, value):
                where(f"{c['fmu']}.{pname} is {v.type}, got {type(value).__name__} {value!r}")
            elif isinstance(value, float) and not math.isfinite(value):
                where(f"{c['fmu']}.{pname}: expected a finite number, got {value!r}")
    if not errors and stop > start:
        for key, msg in controller_work(_cost_values(comps, descs), start, stop, max_substeps):
            comp, _, var = key.partition(".")
            if key in (overrides or {}):
                errors.append(f"--set {key}: {msg}")
            elif var in (data["components"][comp].get("parameters") or {}):
                err(("components", comp, "parameters", var), msg)
            else:
                err(("components", comp), f"{msg} ({var} is the FMU's start value)")
    for key in overrides or {}:
        if key.partition(".")[0] not in data["components"]:
            errors.append(f"--set {key}: no component {key.partition('.')[0]!r} in {fname} "
                          f"(components: {', '.join(data['components'])})")

    connections: list[Connection] = []
    seen_inputs: dict[tuple[str, str], int] = {}
    for i, text in enumerate(data.get("connections", [])):
        m = _CONN.match(text)
        assert m is not None  # the schema checked the pattern
        conn = Connection(*m.groups())
        p = ("connections", i)
        ok = True
        for comp, var, want in ((conn.src, conn.output, "output"), (conn.dst, conn.input, "input")):
            if comp not in data["components"]:
                err(p, f"no component {comp!r} (components: {', '.join(data['components'])})")
                ok = False
            elif comp in descs:
                v = descs[comp].variables.get(var)
                if v is None:
                    err(p, f"{comp} ({descs[comp].fmu_name}) has no variable {var!r}")
                    ok = False
                elif v.causality != want:
                    err(p, f"{comp}.{var} is {v.causality}, expected {want}")
                    ok = False
        if ok and conn.src in descs and conn.dst in descs:
            t_out = descs[conn.src].variables[conn.output].type
            t_in = descs[conn.dst].variables[conn.input].type
            if t_out != t_in:
                err(p, f"type mismatch: {conn.src}.{conn.output} is {t_out}, {conn.dst}.{conn.input} is {t_in}")
            key = (conn.dst, conn.input)
            if key in seen_inputs:
                err(p, f"input {conn.dst}.{conn.input} is already connected (connections[{seen_inputs[key]}])")
            seen_inputs.setdefault(key, i)
        connections.append(conn)

    record = []
    for i, text in enumerate(data.get("record", [])):
        comp, _, var = text.partition(".")
        if comp not in data["components"]:
            err(("record", i), f"no component {comp!r}")
        elif comp in descs and var not in descs[comp].variables:
            err(("record", i), f"{comp} ({descs[comp].fmu_name}) has no variable {var!r}")
        record.append((comp, var))
    if errors:
        raise SystemFileError(errors)
    return SystemSpec(
        name=data["system"], components=comps, connections=connections, start=start, stop=stop, step=step,
        record=record, description=data.get("description", ""), source=path, fmus=twins,
    )


#: The parameters (by variable name) that set a sampled controller's cost.
_COST_VARIABLES = ("Ts", "theta", "observer", "observer_substeps")


def _cost_values(comps: dict[str, ComponentSpec], descs: dict[str, Any]) -> dict[str, float]:
    """``component.variable`` -> value of the cost parameters (the FMU's start value
    where the system sets none)."""
    out = {}
    for name, c in comps.items():
        if name not in descs:
            continue
        for var in _COST_VARIABLES:
            v = descs[name].variables.get(var)
            value = c.parameters.get(var, v.start if v is not None else None)
            if isinstance(value, str):  # fmpy keeps start values as written in the XML
                value = {"true": 1.0, "false": 0.0}.get(value.strip().lower(), value)
            try:
                out[f"{name}.{var}"] = float(value)
            except (TypeError, ValueError):
                continue
    return out


def cost_problems(spec: SystemSpec, stop: float | None = None,
                  limit: int = MAX_SUBSTEPS) -> list[tuple[str, str]]:
    """:func:`~taylor_npc.common.limits.controller_work` of a loaded system run to
    ``stop`` (default its own): the controllers over ``limit``, and why."""
    from ..fmi.description import describe_fmu

    descs = {name: describe_fmu(c.fmu) for name, c in spec.components.items()}
    return controller_work(_cost_values(spec.components, descs), spec.start,
                           spec.stop if stop is None else float(stop), limit)


def _get(data: Any, path: tuple) -> Any:
    for p in path:
        data = data[p]
    return data


def _type_ok(fmi_type: str, value: Any) -> bool:
    if fmi_type == "Boolean":  # true/false, or the integers 0/1
        return isinstance(value, bool) or (type(value) is int and value in (0, 1))
    if fmi_type == "String":
        return isinstance(value, str)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    if fmi_type in ("Integer", "Enumeration"):
        return float(value).is_integer()
    return True  # Real: any number; a non-finite one is the FMU's to reject
