"""``documentation/index.html`` of an FMU, generated from its declaration.

The page is written from the model description the adapter's declaration produced
(:meth:`NpcSlave.to_xml`: every variable with causality, variability, unit, start,
range and description) and from the adapter module's docstring (what it computes, with
the paper's equation numbers), so it cannot drift from the FMU it ships in. FMI 2.0
(section 2.4) names ``documentation/index.html`` as the entry point of an FMU's
documentation.
"""
from __future__ import annotations

import html
import xml.etree.ElementTree as ET
from typing import List, Optional

__all__ = ["documentation_html"]

_STYLE = ("body{font-family:sans-serif;max-width:70em;margin:2em auto;line-height:1.4}"
          "table{border-collapse:collapse}td,th{border:1px solid #bbb;padding:2px 6px;"
          "text-align:left;vertical-align:top}pre{background:#f4f4f4;padding:8px}"
          "code{background:#f4f4f4}")


def _variables(root: ET.Element) -> List[dict]:
    types = {t.get("name"): t[0].attrib for t in root.iterfind("TypeDefinitions/SimpleType")}
    out = []
    for sv in root.iterfind("ModelVariables/ScalarVariable"):
        kind = sv[0]
        attrs = dict(types.get(kind.get("declaredType"), {}))
        attrs.update(kind.attrib)
        out.append({"name": sv.get("name"), "vr": sv.get("valueReference"),
                    "causality": sv.get("causality", "local"),
                    "variability": sv.get("variability", "continuous"),
                    "type": kind.tag, "declared": kind.get("declaredType", ""),
                    "unit": attrs.get("unit", ""), "display": attrs.get("displayUnit", ""),
                    "start": attrs.get("start", ""), "min": attrs.get("min"),
                    "max": attrs.get("max"), "description": sv.get("description", "")})
    return out


def _range(v: dict) -> str:
    lo, hi = v["min"], v["max"]
    if lo is None and hi is None:
        return ""
    text = f"[{lo if lo is not None else '-inf'}, {hi if hi is not None else 'inf'}]"
    if lo is not None and "itself is refused" in v["description"]:
        text = f"({lo}, {hi if hi is not None else 'inf'}" + ("]" if hi is not None else ")")
    return text


def _feedthrough(root: ET.Element) -> bool:
    return any(u.get("dependencies") for u in root.iterfind("ModelStructure/Outputs/Unknown"))


def _call_order(feedthrough: bool, sampled: bool) -> str:
    if feedthrough:
        return (
            "<p>The outputs depend directly on the inputs at the same communication point "
            "(<code>ModelStructure/Outputs</code> lists the inputs). At every communication "
            "point <i>t</i> a master must, for this FMU:</p><ol>"
            "<li><code>fmi2SetReal</code> the inputs of <i>t</i> (the plant's outputs and "
            "the reference at <i>t</i>);</li>"
            "<li><code>fmi2GetReal</code> the outputs: at a sample instant "
            "<i>t<sub>k</sub> = t<sub>start</sub> + k Ts</i> they are computed from the "
            "inputs just set; between samples they are held (zero-order hold);</li>"
            "<li>set those outputs as the plant's inputs, then <code>fmi2DoStep(t, dt)</code> "
            "on this FMU and on the plant.</li></ol>"
            "<p>That is a Gauss-Seidel master with this controller first. A Jacobi master "
            "(every output read before any input of <i>t</i> is set) gives the plant the "
            "value computed from the inputs of the previous communication point: one "
            "communication step of delay in the loop, which is not the paper's closed loop "
            "and, with a horizon close to the step, can destabilise it. "
            "Use <code>dt = Ts</code> (or a divisor of it) so that every sample instant is "
            "a communication point; a step spanning several samples takes them inside "
            "<code>fmi2DoStep</code> with the inputs held.</p>")
    text = ("<p>The outputs do not depend directly on the inputs "
            "(<code>dependencies=\"\"</code>): they are the values at the current "
            "communication point and can be read before the inputs are set. At every "
            "communication point <i>t</i>: <code>fmi2GetReal</code> the outputs, "
            "<code>fmi2SetReal</code> the inputs (held over the step), "
            "<code>fmi2DoStep(t, dt)</code>. Any master order (Gauss-Seidel or Jacobi) "
            "gives the same result for this FMU.</p>")
    return text


def _example(model_identifier: str, variables: List[dict]) -> str:
    inputs = [v["name"] for v in variables if v["causality"] == "input"]
    outputs = [v["name"] for v in variables if v["causality"] == "output"]
    lines = [
        "import shutil",
        "",
        "from fmpy import extract, read_model_description",
        "from fmpy.fmi2 import FMU2Slave",
        "",
        f'fmu = "{model_identifier}.fmu"',
        "md = read_model_description(fmu)",
        "vr = {v.name: v.valueReference for v in md.modelVariables}",
        "unzipdir = extract(fmu)  # a new temporary folder, removed at the end",
        "slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,",
        "                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName='x')",
        "slave.instantiate()",
        "slave.setupExperiment(startTime=0.0)",
        "slave.enterInitializationMode()",
        "slave.exitInitializationMode()",
        "t, dt = 0.0, 1e-3",
        f"inputs = {inputs!r}",
        f"outputs = {outputs!r}",
        "for _ in range(100):",
    ]
    if inputs:
        lines.append("    slave.setReal([vr[n] for n in inputs], [0.0] * len(inputs))"
                     "  # your signals at t")
    lines += ["    y = slave.getReal([vr[n] for n in outputs])",
              "    slave.doStep(currentCommunicationPoint=t, communicationStepSize=dt)",
              "    t += dt",
              "slave.terminate()",
              "slave.freeInstance()",
              "shutil.rmtree(unzipdir, ignore_errors=True)"]
    return "\n".join(lines)


def documentation_html(model_description: bytes, summary: Optional[str] = None) -> bytes:
    """The ``documentation/index.html`` of the FMU with this model description.

    Parameters
    ----------
    model_description : bytes
        The FMU's ``modelDescription.xml``.
    summary : str, optional
        What the FMU computes (the adapter module's docstring, with the paper's equation
        numbers); the model description's ``description`` if not given.

    Returns
    -------
    bytes
        UTF-8 HTML.
    """
    root = ET.fromstring(model_description)
    cs = root.find("CoSimulation")
    model_identifier = cs.get("modelIdentifier") if cs is not None else root.get("modelName")
    variables = _variables(root)
    sampled = any(v["causality"] == "output" and v["variability"] == "discrete"
                  for v in variables)
    esc = html.escape
    parts = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{esc(model_identifier)}.fmu</title><style>{_STYLE}</style></head><body>",
        f"<h1>{esc(model_identifier)}.fmu</h1>",
        f"<p>{esc(root.get('description', ''))}</p>",
        f"<p>FMI {esc(root.get('fmiVersion', ''))} co-simulation, version "
        f"{esc(root.get('version', ''))}, {esc(root.get('license', ''))} licence, "
        f"by {esc(root.get('author', ''))}. Equation numbers refer to the paper the "
        f"<code>taylor-npc</code> project implements (its docs/fmus.md describes every "
        f"FMU).</p>",
        "<h2>What it computes</h2>",
        f"<pre>{esc((summary or root.get('description', '')).strip())}</pre>",
    ]
    if sampled:
        parts.append(
            "<p>The outputs are declared <code>variability=\"discrete\"</code>: the "
            "controller is sampled at <i>t<sub>k</sub> = t<sub>start</sub> + k Ts</i> and "
            "holds its outputs between samples (zero-order hold); they change only at "
            "communication points (FMI 2.0, section 2.2.7).</p>")
    parts += ["<h2>Variables</h2>",
              "<p>Ranges are FMI's inclusive <code>min</code>/<code>max</code>; where the "
              "range is open (written <code>(a, b]</code> here, \"&gt; a\" in the "
              "description) the FMU refuses the bound itself with <code>fmi2Error</code> "
              "at <code>fmi2ExitInitializationMode</code> (or at the setter, after "
              "initialisation). Angles are shown in degrees by tools that honour "
              "<code>displayUnit</code>; values are always set and read in SI units.</p>",
              "<table><tr><th>name</th><th>valueReference</th><th>causality</th>"
              "<th>variability</th><th>type</th><th>unit</th><th>start</th>"
              "<th>range</th><th>description</th></tr>"]
    for v in variables:
        unit = v["unit"] + (f" (shown in {v['display']})" if v["display"] else "")
        kind = v["type"] + (f" ({v['declared']})" if v["declared"] else "")
        parts.append(
            "<tr>" + "".join(f"<td>{esc(str(x))}</td>" for x in (
                v["name"], v["vr"], v["causality"], v["variability"], kind, unit,
                v["start"], _range(v), v["description"])) + "</tr>")
    parts += ["</table>", "<h2>Call order</h2>", _call_order(_feedthrough(root), sampled),
              "<h2>A minimal example (Python, fmpy)</h2>",
              f"<pre>{esc(_example(model_identifier, variables))}</pre>",
              "</body></html>", ""]
    return "\n".join(parts).encode("utf-8")
