"""Backend ``cosim``: a study's runs co-simulated by the master on the system's FMUs.

Study file::

    system: systems/arm.yaml                       # or {backend: cosim, file: systems/arm.yaml}

Parameters are every parameter of every FMU of the system, named
``component.variable`` as in the system file (``controller.theta``,
``plant.delta_m2``), with the system file's values (else the FMU's start
values) as defaults, plus ``experiment.stop``.  ``system.fmus``, the index in
:data:`taylor_npc.cosim.system.TWINS` of the twins that run, is set through the group
``fmus`` (``grid: {fmus: [python, native]}`` runs every case on both); unset, a run
uses the file's ``fmus`` key, so the parameters and run ids of a study that does not
name the twins are unchanged.  Boolean and Integer FMU variables take 0/1 and whole numbers.  Groups ``payload``, ``friction`` and
``mismatch`` exist when a component has the arm plant's mismatch parameters.
Signals are the recorded ``component.variable`` of the master.

The FMU instances are kept between the runs of a process (a study's worker): each run
takes them back through ``fmi2Reset`` (:class:`taylor_npc.cosim.master.InstanceCache`),
which records the same values to the bit as fresh instances and saves loading and
instantiating every FMU per run, the larger part of a short run's cost.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from .system_api import Group
from ..common.records import RunFailure, RunResult
from ..cosim.system import TWINS, SystemFileError, load_system

__all__ = ["CosimSystem", "TWINS_KEY"]

#: The study parameter that selects the twins (an index in ``taylor_npc.cosim.system.TWINS``).
TWINS_KEY = "system.fmus"

#: The paper's mismatch (Section 3.2), by plant parameter.
_PAPER_MISMATCH = {"delta_m2": 5.0, "delta_l2": 0.3, "delta_I2": 1.0 / 6.0, "f_v": 10.0, "f_c": 10.0}
_GROUPS = {
    "payload": ("delta_m2", "delta_l2", "delta_I2"),
    "friction": ("f_v", "f_c"),
    "mismatch": ("delta_m2", "delta_l2", "delta_I2", "f_v", "f_c"),
}


class CosimSystem:
    """A system file as a study :class:`~taylor_npc.studies.backends.System`."""

    def __init__(self, path: Path):
        # the master's cache of model descriptions: read here once, what the runs of
        # this process and the workers it forks find (each worker parsed them again)
        from ..cosim.master import describe

        self.path = Path(path)
        self._instances = None  # the process's InstanceCache, made by the first run
        self._conversions: dict[tuple, list] = {}  # parameter names -> _converters
        self.spec = load_system(self.path)
        self._specs = {self.spec.fmus: self.spec}
        self.descs = {n: describe(c.fmu) for n, c in self.spec.components.items()}
        self._defaults: dict[str, float] = {"experiment.stop": self.spec.stop}
        self._types: dict[str, str] = {"experiment.stop": "Real"}
        for name, desc in self.descs.items():
            given = self.spec.components[name].parameters
            for var in desc.variables.values():
                if var.causality != "parameter" or var.type not in ("Real", "Integer", "Boolean"):
                    continue
                key = f"{name}.{var.name}"
                value = given.get(var.name, var.start)
                if isinstance(value, str):  # fmpy keeps start values as written in the XML
                    value = value.strip().lower() in ("true", "1") if var.type == "Boolean" else float(value)
                self._defaults[key] = float(value) if value is not None else 0.0
                self._types[key] = var.type

    def __getstate__(self) -> dict[str, Any]:
        # FMU instances belong to the process that made them: a copy starts without
        return {**self.__dict__, "_instances": None}

    def identity(self) -> dict[str, Any]:
        return {"backend": "cosim", "system": self.spec.name, "file": self.path.name,
                "text": self.path.read_text()}

    def parameters(self) -> dict[str, float]:
        return dict(self._defaults)

    def groups(self) -> dict[str, Group]:
        out = {"fmus": Group((TWINS_KEY,), {n: (float(i),) for i, n in enumerate(TWINS)})}
        for comp, desc in self.descs.items():
            if all(p in desc.variables for p in _GROUPS["mismatch"]):
                for gname, names in _GROUPS.items():
                    keys = tuple(f"{comp}.{n}" for n in names)
                    out[gname] = Group(keys, {"nominal": tuple(0.0 for _ in names),
                                              "paper": tuple(_PAPER_MISMATCH[n] for n in names)})
        return out

    def signal_names(self) -> list[str] | None:
        from ..cosim.master import plan

        pl = plan(self.spec, self.descs)
        outs = [f"{c}.{o}" for lv in pl.levels for c, names in lv.items() for o in names]
        return outs + [f"{c}.{v}" for c, v in self.spec.record if f"{c}.{v}" not in outs]

    def fmus(self) -> dict[str, Path]:
        """The FMU files of the system file's own ``fmus`` key, by instance name."""
        return {n: c.fmu for n, c in self.spec.components.items()}

    def fmus_for(self, parameters: Mapping[str, float]) -> dict[str, Path]:
        """The FMU files a run with these parameters loads: those of the twins its
        ``system.fmus`` selects (the file's ``fmus`` key when unset), as resolved.

        Raises
        ------
        RunFailure
            When those twins cannot be loaded (not built).
        """
        return {n: c.fmu for n, c in self._spec_for(parameters).components.items()}

    def warm(self, parameters: Mapping[str, float]) -> None:
        """Read in this process what a run with ``parameters`` needs first: the model
        description of each FMU it loads, and the stepping kernel's module (forked
        workers inherit them, :func:`~taylor_npc.studies.execute.seed_system`)."""
        from ..cosim import kernel  # noqa: F401
        from ..cosim.master import describe

        try:
            components = self._spec_for(parameters).components.values()
        except RunFailure:
            return  # (the run says why)
        for c in components:
            try:
                describe(c.fmu)
            except Exception:  # noqa: BLE001 - a file it cannot read: the run says so
                pass

    def prime(self, parameters: Mapping[str, float]) -> None:
        """Load and instantiate in this process the FMUs a run with ``parameters``
        loads, for the runs to take (:meth:`taylor_npc.cosim.master.InstanceCache.prime`):
        a worker does it while its runner plans
        (:func:`~taylor_npc.studies.execute.prime_seeded`)."""
        from ..cosim.master import InstanceCache, describe

        if self._instances is None:
            self._instances = InstanceCache()
        for name, c in self._spec_for(parameters).components.items():
            self._instances.prime(name, describe(c.fmu))

    def system_file(self) -> Path:
        """The system file, as the study's ``system`` entry resolved it."""
        return self.path

    def time_span(self, parameters: Mapping[str, float]) -> tuple[float, float, float]:
        """(start, stop, step) of a run: the file's experiment, ``experiment.stop`` set."""
        return (self.spec.start, float(parameters.get("experiment.stop", self.spec.stop)),
                self.spec.step)

    def parameter_types(self) -> dict[str, str]:
        """FMI type of every parameter (Real, Integer, Boolean)."""
        return dict(self._types)

    def run(self, parameters: Mapping[str, float], seed: int) -> RunResult:
        from ..cosim.master import run_system

        spec = self._spec_for(parameters)
        overrides = {key: convert(parameters[key]) for key, convert in self._converters(parameters)}
        stop = parameters.get("experiment.stop", self.spec.stop)
        if self._instances is None:
            from ..cosim.master import InstanceCache

            self._instances = InstanceCache()
        res = run_system(spec.with_parameters(overrides), stop=stop, instances=self._instances)
        result = RunResult(res.t, res.signals, {**res.info, "fmus": spec.fmus})
        if res.error is not None:
            raise RunFailure(res.error, partial=result)
        return result

    def _converters(self, parameters: Mapping[str, float]) -> list[tuple[str, Any]]:
        """(name, bool, int or float) of each FMU parameter a run sets, by its FMI type;
        made once per set of names (every run of a study sets the same).

        Raises
        ------
        RunFailure
            For a name that is no parameter of the system.
        """
        names = tuple(parameters)
        found = self._conversions.get(names)
        if found is None:
            found = []
            for key in names:
                if key in ("experiment.stop", TWINS_KEY):
                    continue
                kind = self._types.get(key)
                if kind is None:
                    raise RunFailure(f"system {self.spec.name!r} has no parameter {key!r}")
                found.append((key, {"Boolean": bool, "Integer": int}.get(kind, float)))
            if len(self._conversions) > 64:
                self._conversions.clear()
            self._conversions[names] = found
        return found

    def _spec_for(self, parameters: Mapping[str, float]):
        """The system spec a run with these parameters loads (one function for what runs
        and what is hashed, recorded and attached)."""
        index = parameters.get(TWINS_KEY)
        return self.spec if index is None else self._twin(index)

    def _twin(self, index: float):
        """The system with the twins ``TWINS[index]`` (loaded once, validated like the file)."""
        i = int(index)
        if i != index or not 0 <= i < len(TWINS):
            raise RunFailure(f"{TWINS_KEY} must be one of 0..{len(TWINS) - 1} "
                             f"({', '.join(TWINS)}), got {index!r}")
        if TWINS[i] not in self._specs:
            try:
                self._specs[TWINS[i]] = load_system(self.path, fmus=TWINS[i])
            except SystemFileError as exc:
                raise RunFailure(str(exc)) from None
        return self._specs[TWINS[i]]


def load(spec: Mapping[str, Any], base_dir: Path) -> CosimSystem:
    """The backend ``cosim``: ``{backend: cosim, file: SYSTEM.yaml}`` (or just the path)."""
    return CosimSystem(Path(base_dir) / spec["file"])


#: JSON schema of the ``system`` mapping of the backend ``cosim``.
SPEC_SCHEMA = {
    "type": "object",
    "additionalProperties": False,
    "required": ["backend", "file"],
    "properties": {"backend": {"const": "cosim"}, "file": {"type": "string", "minLength": 1}},
}
