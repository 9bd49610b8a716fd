"""What a master needs from an FMU's modelDescription.xml, read with fmpy."""

from __future__ import annotations

import hashlib
import os
import zipfile
from pathlib import Path

from dataclasses import dataclass, field

from fmpy import read_model_description

__all__ = ["Variable", "FmuDescription", "describe_fmu"]


@dataclass(frozen=True)
class Variable:
    name: str
    vr: int
    type: str  # Real, Integer, Boolean, String, Enumeration
    causality: str
    variability: str
    initial: str | None
    start: object


@dataclass
class FmuDescription:
    """Variables by name and the direct-feedthrough dependencies of the outputs.

    ``feedthrough[output]`` lists the inputs the output depends on directly;
    an output whose ``dependencies`` attribute is absent depends on every
    input (FMI 2.0 standard, section 2.2.8).
    """

    path: Path
    fmu_name: str
    model_identifier: str
    guid: str
    variables: dict[str, Variable]
    feedthrough: dict[str, list[str]] = field(default_factory=dict)
    can_get_set_state: bool = False
    fmi_version: str = "2.0"

    def inputs(self) -> list[str]:
        return [n for n, v in self.variables.items() if v.causality == "input"]

    def outputs(self) -> list[str]:
        return [n for n, v in self.variables.items() if v.causality == "output"]


def describe_fmu(path: str | Path) -> FmuDescription:
    """Read ``path``'s model description (co-simulation FMUs only)."""
    path = Path(path)
    md = read_model_description(str(path), validate=False)
    if md.coSimulation is None:
        raise ValueError(f"{path.name} is not a co-simulation FMU")
    variables = {
        v.name: Variable(v.name, v.valueReference, v.type, v.causality, v.variability, v.initial, v.start)
        for v in md.modelVariables
    }
    inputs = [n for n, v in variables.items() if v.causality == "input"]
    feedthrough: dict[str, list[str]] = {n: list(inputs) for n, v in variables.items() if v.causality == "output"}
    for u in md.outputs:
        if u.dependencies is not None:
            kinds = u.dependenciesKind or ["dependent"] * len(u.dependencies)
            feedthrough[u.variable.name] = [
                d.name for d, k in zip(u.dependencies, kinds) if d.causality == "input" and k != "constant"
            ] if kinds else []
    return FmuDescription(
        path=path,
        fmu_name=path.name,
        model_identifier=md.coSimulation.modelIdentifier,
        guid=md.guid,
        variables=variables,
        feedthrough=feedthrough,
        can_get_set_state=bool(md.coSimulation.canGetAndSetFMUstate),
        fmi_version=md.fmiVersion,
    )


def fmu_sha256(path: Path) -> str:
    """SHA-256 of an FMU file, hex."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


_MODEL_DESCRIPTIONS: dict[tuple[str, int, int], bytes] = {}


def fmu_model_description(path: Path) -> bytes:
    """The ``modelDescription.xml`` inside an FMU."""
    # Read once per process while the file keeps its size and modification time: an
    # optimisation attaches it to the tasks of every batch (reading the zip's directory
    # took 0.3 ms per FMU, each time).
    st = os.stat(path)
    key = (os.path.abspath(path), st.st_size, st.st_mtime_ns)
    if key not in _MODEL_DESCRIPTIONS:
        with zipfile.ZipFile(path) as z:
            _MODEL_DESCRIPTIONS[key] = z.read("modelDescription.xml")
    return _MODEL_DESCRIPTIONS[key]
