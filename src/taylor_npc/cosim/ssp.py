"""SSP 1.0 export of a system file: the closed loop as a package other tools load.

``taylor-npc export-ssp SYSTEM.yaml --out SYSTEM.ssp`` writes a zip with

* ``SystemStructure.ssd``: one ``ssd:Component`` per component
  (``type="application/x-fmu-sharedlibrary"``, ``source="resources/X.fmu"``) with its
  connectors (every input, output and parameter of the FMU, with its FMI type and
  unit; the units are defined once in ``ssd:Units`` from the FMUs' ``UnitDefinitions``)
  and the system file's parameter values as an inline ``ssv:ParameterSet`` in
  ``ssd:ParameterBindings``; the connections; the system's ``ssd:Annotations`` with
  OMSimulator's fixed-step master; an ``ssd:DefaultExperiment`` (start and stop time)
  carrying OSP's ``<osp:FixedStepAlgorithm baseStepSize=.../>``; and, only on a
  component that steps every m > 1 base steps, OSP's ``osp:StepSizeHint``;
* ``resources/X.fmu``: the FMUs, byte for byte.

One package for every importer
------------------------------
What each importer reads was checked in its source (references below); the SSD is
written to the intersection, so no importer needs an option to run it with every
parameter applied:

* **Parameters.** SSP 1.0 applies every binding of a component.  libcosim applies the
  first parameter set of each component by default and ignores bindings on the system;
  OMSimulator applies every inline set; ecos merges the sets *of the same name* across
  components and applies one of them only when ``init`` names it (it has no default).
  So each component carries one inline set, all named :data:`PARAMETER_SET`
  (``initialValues``, the name ecos' own SSP examples use): libcosim and OMSimulator
  apply it as it is, ecos with ``init(parameter_set="initialValues")``.
* **The system's type and step.**  OMSimulator's classic importer (``oms_importFile``
  and its command-line tool) needs an ``org.openmodelica`` annotation as the *first*
  ``ssc:Annotation`` of the system, with ``oms:SimulationInformation``; without it the
  system has no type (``[NewSystem] internal error``).  It carries the fixed-step master
  ``oms-ma`` with the base step.  The same element's attributes are the form OMSimulator's
  ``oms3`` Python API reads solver definitions in; named ``oms_ma_default``, the name
  ``oms3`` gives the solver of co-simulation FMUs that name none, it sets their step too.
  libcosim and ecos do not read the system's annotations.
* **OSP's annotations.** libcosim takes the base step from the default experiment's
  ``com.opensimulationplatform`` annotation (when ``from_ssp_file`` is given no step);
  OMSimulator reads only the first annotation there when it is its own, ecos only its
  scenario annotation: all three tolerate it.  On a component, OMSimulator's classic
  importer refuses any ``ssd:Annotations`` (``ComponentFMUCS::NewComponent``), so
  ``osp:StepSizeHint`` is written only where it changes something: a component stepping
  every m > 1 base steps, which libcosim and ecos decimate by it and OMSimulator (one
  step for a whole system) cannot run as such.

libcosim reads the SSD with boost's property tree and OMSimulator's classic importer and
ecos with pugixml: all three match element names *with their prefixes* (``ssd:``,
``ssc:``, ``ssv:``, ``osp:``, ``oms:``) and ignore the namespace URIs; the prefixes
written here are therefore the standard's and the vendors' own and must not change.
OMSimulator also requires the model, system and component names to be identifiers
(``^[a-zA-Z][a-zA-Z0-9_]*$``): the SSD names the system :func:`ssd_name` of the
system file's name.

References
----------
Modelica Association, *System Structure and Parameterization 1.0* (2019).
libcosim, ``src/cosim/ssp/ssp_parser.cpp`` and ``ssp_loader.cpp``.
OMSimulator, ``src/OMSimulatorLib/Model.cpp`` (``importFromSnapshot``, ``getSystemType``),
``System.cpp``, ``ComponentFMUCS.cpp``, ``Values.cpp``; ``src/OMSimulatorPython/utils.py``.
ecos 0.7.2, ``src/ecos/ssp/ssp.cpp`` and ``ssp_loader.cpp``, ``src/ecos/simulation.cpp``.
"""

from __future__ import annotations

import re
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, Any
from xml.etree import ElementTree as ET

if TYPE_CHECKING:  # fmpy is imported only when an SSD is built: `taylor-npc --help` needs none
    from ..fmi.description import FmuDescription
    from .system import SystemSpec

__all__ = ["NS", "PARAMETER_SET", "SSD_NAME", "build_ssd", "export_ssp", "ssd_name"]

#: The prefixes the importers match literally, with the SSP 1.0 and vendor namespaces.
NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
}
SSD_NAME = "SystemStructure.ssd"
FMU_MIME = "application/x-fmu-sharedlibrary"
OSP_ANNOTATION = "com.opensimulationplatform"
OMS_ANNOTATION = "org.openmodelica"
#: The name of every component's parameter set (the one set ecos' ``init`` is to name).
PARAMETER_SET = "initialValues"
#: oms3's name for the solver of co-simulation FMUs that name none (module docstring).
OMS3_DEFAULT_SOLVER = "oms_ma_default"
#: OMSimulator's default relative tolerance; it passes it to fmi2SetupExperiment.
OMS_TOLERANCE = 1e-4
#: FMI 2.0 type -> SSP connector / parameter type element (local name).
_TYPES = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "String": "String"}
_KINDS = ("input", "output", "parameter")
_BASE_UNIT = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def _fmu_units(fmu: Path) -> tuple[dict[str, str], dict[str, dict[str, str]]]:
    """``(variable -> unit name, unit name -> ssc:BaseUnit attributes)`` of an FMU."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu), validate=False)
    definitions = {}
    for unit in md.unitDefinitions:
        b = unit.baseUnit
        attrs = {} if b is None else {k: str(int(getattr(b, k))) for k in _BASE_UNIT if getattr(b, k)}
        if b is not None and b.factor != 1.0:
            attrs["factor"] = repr(float(b.factor))
        if b is not None and b.offset != 0.0:
            attrs["offset"] = repr(float(b.offset))
        definitions[unit.name] = attrs
    units = {}
    for v in md.modelVariables:
        unit = v.unit or (v.declaredType.unit if v.declaredType is not None else None)
        if unit:
            units[v.name] = unit
    return units, definitions


def _q(tag: str) -> str:
    prefix, _, local = tag.partition(":")
    return f"{{{NS[prefix]}}}{local}"


def _el(parent: ET.Element | None, tag: str, **attrib: str) -> ET.Element:
    return ET.Element(_q(tag), attrib) if parent is None else ET.SubElement(parent, _q(tag), attrib)


def _value_text(fmi_type: str, value: Any) -> str:
    if fmi_type == "Boolean":
        return "true" if value else "false"
    if fmi_type == "Integer":
        return str(int(value))
    if fmi_type == "Real":
        return repr(float(value))  # shortest text that round-trips the double
    return str(value)


def _annotation(parent: ET.Element, vendor: str = OSP_ANNOTATION) -> ET.Element:
    annotations = _el(parent, "ssd:Annotations")
    return _el(annotations, "ssc:Annotation", type=vendor)


def ssd_name(name: str) -> str:
    """``name`` as an identifier OMSimulator accepts for a model or system.

    Parameters
    ----------
    name : str
        A system file's ``system`` name.

    Returns
    -------
    str
        ``name`` with every character outside ``[A-Za-z0-9_]`` replaced by ``_``,
        prefixed with ``s_`` unless it then starts with a letter.
    """
    ident = re.sub(r"[^A-Za-z0-9_]", "_", name)
    return ident if ident[:1].isalpha() else f"s_{ident}"


def build_ssd(spec: "SystemSpec", descs: "dict[str, FmuDescription] | None" = None,
              sources: dict[str, str] | None = None) -> ET.ElementTree:
    """The ``SystemStructure.ssd`` of ``spec``.

    Parameters
    ----------
    spec : SystemSpec
        A validated system.
    descs : dict, optional
        Component -> model description (read from the FMUs if not given).
    sources : dict, optional
        Component -> ``source`` attribute (default ``resources/<FMU file name>``).

    Returns
    -------
    xml.etree.ElementTree.ElementTree

    Raises
    ------
    ValueError
        If a connected or parametrised variable has a type SSP export does not
        carry (Enumeration: libcosim cannot handle it).
    """
    from ..fmi.description import describe_fmu

    descs = descs or {name: describe_fmu(c.fmu) for name, c in spec.components.items()}
    sources = sources or {name: f"resources/{c.fmu.name}" for name, c in spec.components.items()}
    for prefix, uri in NS.items():  # the prefixes libcosim matches (module docstring)
        ET.register_namespace(prefix, uri)
    ident = ssd_name(spec.name)
    root = _el(None, "ssd:SystemStructureDescription", name=ident, version="1.0")
    system = _el(root, "ssd:System", name=ident)
    if spec.description:
        system.set("description", spec.description)
    elements = _el(system, "ssd:Elements")
    unit_defs: dict[str, dict[str, str]] = {}
    used_units: list[str] = []
    used = {(c.src, c.output) for c in spec.connections} | {(c.dst, c.input) for c in spec.connections}
    for name, comp in spec.components.items():
        desc = descs[name]
        used |= {(name, p) for p in comp.parameters}
        element = _el(elements, "ssd:Component", name=name, type=FMU_MIME, source=sources[name])
        var_units, definitions = _fmu_units(comp.fmu)
        for unit, attrs in definitions.items():
            if unit_defs.setdefault(unit, attrs) != attrs:
                raise ValueError(f"unit {unit!r} is defined differently in {comp.fmu.name} and another FMU")
        connectors = _el(element, "ssd:Connectors")
        for var in desc.variables.values():
            if var.causality not in _KINDS:
                continue
            if var.type not in _TYPES:
                if (name, var.name) in used:
                    raise ValueError(f"{name}.{var.name}: {var.type} variables cannot be exported to SSP "
                                     "(libcosim reads Real, Integer, Boolean and String only)")
                continue
            connector = _el(connectors, "ssd:Connector", name=var.name, kind=var.causality)
            unit = var_units.get(var.name) if var.type == "Real" else None
            if unit:
                if unit not in unit_defs:
                    raise ValueError(f"{comp.fmu.name}: {var.name} has unit {unit!r}, which it does not define")
                if unit not in used_units:
                    used_units.append(unit)
                _el(connector, "ssc:Real", unit=unit)
            else:
                _el(connector, f"ssc:{_TYPES[var.type]}")
        if comp.parameters:
            values = _el(_el(_el(element, "ssd:ParameterBindings"), "ssd:ParameterBinding"),
                         "ssd:ParameterValues")
            pset = _el(values, "ssv:ParameterSet", version="1.0", name=PARAMETER_SET)
            params = _el(pset, "ssv:Parameters")
            for pname, value in comp.parameters.items():
                fmi_type = desc.variables[pname].type
                p = _el(params, "ssv:Parameter", name=pname)
                _el(p, f"ssv:{_TYPES[fmi_type]}", value=_value_text(fmi_type, value))
        if comp.step != 1:  # OMSimulator refuses a component's annotations (module docstring)
            # The step as a duration: libcosim and ecos divide it by the base step.
            _el(_annotation(element), "osp:StepSizeHint", value=repr(comp.step * spec.step))
    if spec.connections:
        connections = _el(system, "ssd:Connections")
        for c in spec.connections:
            _el(connections, "ssd:Connection", startElement=c.src, startConnector=c.output,
                endElement=c.dst, endConnector=c.input)
    # OMSimulator's system type and step; the attributes are oms3's solver (module docstring).
    information = _el(_el(_annotation(system, OMS_ANNOTATION), "oms:Annotations"), "oms:SimulationInformation",
                      name=OMS3_DEFAULT_SOLVER, method="oms_ma", fixedStepSize=repr(spec.step),
                      relativeTolerance=repr(OMS_TOLERANCE))
    _el(information, "oms:FixedStepMaster", description="oms-ma", stepSize=repr(spec.step),
        relativeTolerance=repr(OMS_TOLERANCE))
    if used_units:
        units = _el(root, "ssd:Units")
        for unit in used_units:
            _el(_el(units, "ssc:Unit", name=unit), "ssc:BaseUnit", **unit_defs[unit])
    experiment = _el(root, "ssd:DefaultExperiment", startTime=repr(spec.start), stopTime=repr(spec.stop))
    algorithm = _el(_annotation(experiment), "osp:Algorithm")
    _el(algorithm, "osp:FixedStepAlgorithm", baseStepSize=repr(spec.step))
    tree = ET.ElementTree(root)
    ET.indent(tree)
    return tree


def export_ssp(spec: "SystemSpec", out: str | Path) -> Path:
    """Write ``spec`` as an SSP 1.0 package (see the module docstring).

    Parameters
    ----------
    spec : SystemSpec
        A validated system (its parameters are the values written).
    out : str or Path
        The ``.ssp`` file; its directory is created.

    Returns
    -------
    Path
        ``out``.
    """
    out = Path(out)
    sources: dict[str, str] = {}
    archived: dict[str, Path] = {}  # archive name -> FMU; one copy of an FMU used twice
    for name, comp in spec.components.items():
        arcname = f"resources/{comp.fmu.name}"
        if arcname in archived and archived[arcname].resolve() != comp.fmu.resolve():
            arcname = f"resources/{name}_{comp.fmu.name}"
        archived[arcname] = comp.fmu
        sources[name] = arcname
    tree = build_ssd(spec, sources=sources)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".part")
    try:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr(SSD_NAME, ET.tostring(tree.getroot(), encoding="UTF-8", xml_declaration=True))
            for arcname, fmu in archived.items():
                z.write(fmu, arcname, compress_type=zipfile.ZIP_STORED)  # an FMU is a zip already
        tmp.replace(out)  # a reader never sees a half-written package
    finally:
        tmp.unlink(missing_ok=True)
    return out
