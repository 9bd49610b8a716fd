"""Build ``Floor.fmu`` (``benchmarks/floor/Floor.c``): the trivial native FMU of the floors.

``build_floor(dest)`` writes the model description (``FLOOR_N`` Real inputs ``u1..uN``,
outputs ``y1..yN`` updated in doStep, so without direct feedthrough), compiles the C
file for linux64 (and win64 where mingw-w64 is installed, if asked) with
:func:`taylor_npc.fmi.toolchains.compile_shared`, and zips the FMU with its source.
"""
from __future__ import annotations

import uuid
import zipfile
from pathlib import Path
from typing import Sequence
from xml.sax.saxutils import quoteattr

from taylor_npc.fmi.toolchains import compile_shared

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
N = 10


def headers() -> Path:
    """The FMI 2.0 headers: the native FMUs' copy, else fmpy's."""
    own = ROOT / "native" / "include"
    if (own / "fmi2Functions.h").is_file():
        return own
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def model_description(guid: str, n: int = N) -> str:
    """``modelDescription.xml`` of a Floor with ``n`` inputs and ``n`` outputs."""
    variables, outputs = [], []
    for i in range(n):
        variables.append(f'    <ScalarVariable name="u{i + 1}" valueReference="{i}" '
                         f'causality="input" variability="continuous">'
                         f'<Real start="0"/></ScalarVariable>')
    for i in range(n):
        variables.append(f'    <ScalarVariable name="y{i + 1}" valueReference="{n + i}" '
                         f'causality="output" variability="continuous" initial="exact">'
                         f'<Real start="0"/></ScalarVariable>')
        outputs.append(f'      <Unknown index="{n + i + 1}" dependencies=""/>')
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Floor" guid={quoteattr(guid)}
    description="Trivial native FMU: y = u in doStep (benchmark floor)"
    generationTool="taylor-npc benchmarks/floor" variableNamingConvention="flat"
    numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Floor" canHandleVariableCommunicationStepSize="true"
      canNotUseMemoryManagementFunctions="true">
    <SourceFiles><File name="Floor.c"/></SourceFiles>
  </CoSimulation>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.001"/>
  <ModelVariables>
{chr(10).join(variables)}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{chr(10).join(outputs)}
    </Outputs>
  </ModelStructure>
</fmiModelDescription>
"""


def build_floor(dest: Path, platforms: Sequence[str] = ("linux64",), n: int = N) -> Path:
    """Compile and zip ``Floor.fmu`` into ``dest``; returns its path."""
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    guid = str(uuid.uuid5(uuid.NAMESPACE_URL, f"taylor-npc/benchmarks/Floor/{n}"))
    source = HERE / "Floor.c"
    defines = [f'FLOOR_GUID="{guid}"', f"FLOOR_N={n}"]
    binaries = {}
    for platform in platforms:
        ext = "dll" if platform == "win64" else "so"
        binaries[platform] = compile_shared(platform, [source], [headers()],
                                            dest / f"Floor.{platform}.{ext}", defines)
    fmu = dest / "Floor.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", model_description(guid, n))
        z.write(source, "sources/Floor.c")
        for platform, binary in binaries.items():
            z.write(binary, f"binaries/{platform}/Floor.{binary.suffix[1:]}")
            binary.unlink()
    return fmu
