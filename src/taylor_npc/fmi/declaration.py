"""The variable table the FMI glue checks against, read from a model description.

Both kinds of FMU run on one FMI 2.0 glue (``native/src/fmi2.c``) that checks every value
a master sets against the FMU's declaration: type, causality, variability, ``min``/``max``,
and two facts FMI 2.0 has no attribute for, written by the Python adapter
(:class:`npc_fmu_adapter.UnitReal`) as a tool annotation of the variable::

    <Annotations><Tool name="taylor-npc"><Range minExclusive="true" integer="true"/></Tool></Annotations>

(``minExclusive``: the value must be > ``min``; ``integer``: a Real that must hold an
integer), plus one of the model (:attr:`npc_fmu_adapter.NpcSlave.SAMPLE_PERIOD`)::

    <VendorAnnotations><Tool name="taylor-npc"><Step samplePeriod="Ts" maxSamplesPerStep="100000"/></Tool></VendorAnnotations>

:func:`read_declaration` parses that once; :func:`c_table` writes it as the C initialiser
of a native model's ``config.h`` (:func:`taylor_npc.fmi.native.config_header`) and
:func:`cfg_text` as ``resources/npc_fmu/declaration.cfg``, which the Python FMUs' bridge
reads at ``fmi2Instantiate`` (:func:`taylor_npc.fmi.runtime.package_fmu`). So a range
declared once in an adapter is enforced, with one message, by both twins.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Optional, Tuple, Union
from xml.etree.ElementTree import Element, fromstring

__all__ = ["TOOL", "DeclarationError", "Variable", "Declaration", "read_declaration",
           "c_table", "cfg_text"]

#: The ``name`` of the tool annotations written and read here.
TOOL = "taylor-npc"

#: FMI type -> the glue's type code (npc_model.h: NPC_REAL, NPC_BOOLEAN, NPC_INTEGER, NPC_STRING).
TYPES = {"Real": 0, "Boolean": 1, "Integer": 2, "Enumeration": 2, "String": 3}
CAUSALITIES = ("parameter", "calculatedParameter", "input", "output", "local", "independent")
VARIABILITIES = ("constant", "fixed", "tunable", "discrete", "continuous")
_C_TYPES = ("NPC_REAL", "NPC_BOOLEAN", "NPC_INTEGER", "NPC_STRING")
_C_CAUSALITIES = ("NPC_PARAMETER", "NPC_CALCULATED_PARAMETER", "NPC_INPUT", "NPC_OUTPUT",
                  "NPC_LOCAL", "NPC_INDEPENDENT")
_C_VARIABILITIES = ("NPC_CONSTANT", "NPC_FIXED", "NPC_TUNABLE", "NPC_DISCRETE",
                    "NPC_CONTINUOUS")


class DeclarationError(ValueError):
    """The model description cannot be turned into the glue's table; names the variable."""


@dataclass(frozen=True)
class Variable:
    """One ``ScalarVariable`` as the glue checks it."""

    name: str
    vr: int
    type: str
    causality: str
    variability: str
    start: float
    min: Optional[float]
    max: Optional[float]
    min_exclusive: bool
    integer: bool


@dataclass(frozen=True)
class Declaration:
    """What the glue needs of a model description.

    Attributes
    ----------
    model_name : str
        ``modelName``.
    variables : tuple of Variable
        By value reference, ``0 .. n - 1``.
    sample_period : int or None
        Value reference of the sample period (a fixed Real parameter) bounding the work of
        one ``fmi2DoStep``; None for a model without one.
    max_samples_per_step : float
        The most samples one ``fmi2DoStep`` may span (with ``sample_period``).
    direct_feedthrough : bool
        Whether an output depends directly on the inputs.
    """

    model_name: str
    variables: Tuple[Variable, ...]
    sample_period: Optional[int]
    max_samples_per_step: float
    direct_feedthrough: bool


def _tool(node: Optional[Element], tag: str) -> Dict[str, str]:
    """Attributes of ``<Tool name="taylor-npc"><tag .../>`` under ``node`` (empty if none)."""
    if node is None:
        return {}
    for tool in node.iter("Tool"):
        if tool.get("name") == TOOL:
            element = tool.find(tag)
            if element is not None:
                return dict(element.attrib)
    return {}


def _number(text: Optional[str], where: str) -> float:
    try:
        return float(text) if text is not None else 0.0
    except ValueError:
        raise DeclarationError(f"{where}: {text!r} is not a number") from None


def read_declaration(description_xml: Union[str, bytes]) -> Declaration:
    """The glue's view of a ``modelDescription.xml``.

    Raises
    ------
    DeclarationError
        A value reference out of order, an unknown type, causality or variability, a
        sample period that is not a Real parameter.
    """
    root = fromstring(description_xml)
    types: Dict[str, Dict[str, str]] = {}
    for simple in root.iter("SimpleType"):
        child = next(iter(simple), None)
        if child is not None:
            types[simple.get("name")] = dict(child.attrib)
    variables = []
    for index, sv in enumerate(root.find("ModelVariables")):
        name = sv.get("name")
        vr = int(sv.get("valueReference"))
        if vr != index:
            raise DeclarationError(f"variable {name} has valueReference {vr}, expected "
                                   f"{index} (the glue indexes by value reference)")
        kind = next((c for c in sv if c.tag in TYPES), None)
        if kind is None:
            raise DeclarationError(f"variable {name} has no type the glue knows "
                                   f"({', '.join(TYPES)})")
        attrs = dict(types.get(kind.get("declaredType"), {}))
        attrs.update(kind.attrib)
        causality = sv.get("causality", "local")
        variability = sv.get("variability", "continuous")
        if causality not in CAUSALITIES or variability not in VARIABILITIES:
            raise DeclarationError(f"variable {name}: causality {causality!r} or variability "
                                   f"{variability!r} is not FMI 2.0's")
        if kind.tag == "Boolean":
            start = 1.0 if attrs.get("start") in ("true", "1") else 0.0
        elif kind.tag == "String":
            start = 0.0
        else:
            start = _number(attrs.get("start"), f"variable {name} start")
        extra = _tool(sv.find("Annotations"), "Range")
        variables.append(Variable(
            name=name, vr=vr, type=kind.tag, causality=causality, variability=variability,
            start=start,
            min=_number(attrs["min"], f"variable {name} min") if "min" in attrs else None,
            max=_number(attrs["max"], f"variable {name} max") if "max" in attrs else None,
            min_exclusive=extra.get("minExclusive") == "true",
            integer=extra.get("integer") == "true"))
    step = _tool(root.find("VendorAnnotations"), "Step")
    sample_period = None
    if "samplePeriod" in step:
        by_name = {v.name: v for v in variables}
        period = by_name.get(step["samplePeriod"])
        if period is None or period.type != "Real" or period.causality != "parameter" \
                or period.variability != "fixed":
            raise DeclarationError(f"samplePeriod {step['samplePeriod']!r} is not a fixed Real "
                                   f"parameter of {root.get('modelName')}")
        sample_period = period.vr
    structure = root.find("ModelStructure")
    outputs = structure.find("Outputs") if structure is not None else None
    feedthrough = any((u.get("dependencies") is None or u.get("dependencies").strip())
                      for u in (outputs if outputs is not None else []))
    return Declaration(model_name=root.get("modelName", ""), variables=tuple(variables),
                       sample_period=sample_period,
                       max_samples_per_step=_number(step.get("maxSamplesPerStep"),
                                                    "maxSamplesPerStep"),
                       direct_feedthrough=feedthrough)


def _c_double(value: Optional[float]) -> str:
    value = 0.0 if value is None else value
    if value != value:
        return "(0.0 / 0.0)"
    if abs(value) == float("inf"):
        return "(1.0 / 0.0)" if value > 0 else "(-1.0 / 0.0)"
    return value.hex()


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def c_table(decl: Declaration) -> str:
    """The rows of the C initialiser ``NPC_VARIABLE_TABLE`` (npc_model.h's npc_variable)."""
    rows = []
    for v in decl.variables:
        rows.append(
            f"    {{{_c_string(v.name)}, {_C_TYPES[TYPES[v.type]]}, "
            f"{_C_CAUSALITIES[CAUSALITIES.index(v.causality)]}, "
            f"{_C_VARIABILITIES[VARIABILITIES.index(v.variability)]}, {_c_double(v.start)}, "
            f"{int(v.min is not None)}, {_c_double(v.min)}, {int(v.max is not None)}, "
            f"{_c_double(v.max)}, {int(v.min_exclusive)}, {int(v.integer)}}}")
    return ", \\\n".join(rows)


def cfg_text(decl: Declaration) -> str:
    """``declaration.cfg``: the same table as lines the Python bridge parses (exact
    hexadecimal numbers; the name last, as it is the only free text)."""
    lines = ["# taylor-npc FMU declaration (taylor_npc.fmi.declaration), read by "
             "python_bridge.c", f"model={decl.model_name}", f"variables={len(decl.variables)}"]
    if decl.sample_period is not None:
        lines += [f"samplePeriod={decl.sample_period}",
                  f"maxSamplesPerStep={decl.max_samples_per_step!r}"]
    for v in decl.variables:
        lines.append(" ".join(map(str, (
            f"variable={v.vr}", TYPES[v.type], CAUSALITIES.index(v.causality),
            VARIABILITIES.index(v.variability), float(v.start).hex(), int(v.min is not None),
            float(v.min or 0.0).hex(), int(v.max is not None), float(v.max or 0.0).hex(),
            int(v.min_exclusive), int(v.integer), v.name))))
    return "\n".join(lines) + "\n"
