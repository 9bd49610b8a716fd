"""A thin test-side wrapper over fmpy's FMU2Slave: names instead of value references,
captured log messages, and FMI status codes instead of exceptions."""
import atexit
import shutil
import tempfile
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, calloc, fmi2CallbackAllocateMemoryTYPE,
                       fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                       fmi2CallbackLoggerTYPE, free)

OK, WARNING, DISCARD, ERROR, FATAL = range(5)


_EXTRACTED: dict = {}


def _extracted(fmu: Path) -> str:
    """One extraction per FMU file and test process, removed at exit (a self-contained
    FMU unpacks to about 60 MB: one per instance would fill the disk)."""
    key = (str(fmu.resolve()), fmu.stat().st_mtime_ns, fmu.stat().st_size)
    if key not in _EXTRACTED or not Path(_EXTRACTED[key], "modelDescription.xml").is_file():
        # (a test may delete an instance's folder after freeing it: isolation tests do)
        if not _EXTRACTED:
            root = tempfile.mkdtemp(prefix="npc-test-fmus-")
            atexit.register(shutil.rmtree, root, ignore_errors=True)
            _EXTRACTED["root"] = root
        _EXTRACTED[key] = extract(str(fmu), tempfile.mkdtemp(dir=_EXTRACTED["root"]))
    return _EXTRACTED[key]


class Instance:
    """One co-simulation instance of an FMU driven through fmpy.

    Parameters
    ----------
    fmu : pathlib.Path
        The FMU file.
    name : str
        Instance name.
    unzip_dir : str, optional
        An already extracted FMU (two instances may share one).
    """

    def __init__(self, fmu: Path, name: str = "instance", unzip_dir: Optional[str] = None):
        self.model_description = read_model_description(str(fmu))
        self.unzip_dir = unzip_dir or _extracted(Path(fmu))
        self.variables = {v.name: v for v in self.model_description.modelVariables}
        self.messages: List[Tuple[int, str, str]] = []
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.slave = FMU2Slave(
            guid=self.model_description.guid, unzipDirectory=self.unzip_dir,
            modelIdentifier=self.model_description.coSimulation.modelIdentifier,
            instanceName=name)
        self.slave.instantiate(callbacks=self._callbacks, loggingOn=True)

    def _log(self, env, instance, status, category, message):
        self.messages.append((status, (category or b"").decode(), message.decode()))

    def vr(self, name: str) -> int:
        """Value reference of ``name``."""
        return self.variables[name].valueReference

    def set(self, **values: float) -> None:
        """Set Real (or Boolean) variables by name."""
        for name, value in values.items():
            if self.variables[name].type == "Boolean":
                self.slave.setBoolean([self.vr(name)], [bool(value)])
            else:
                self.slave.setReal([self.vr(name)], [float(value)])

    def get(self, names: Sequence[str]) -> List[float]:
        """Get Real variables by name."""
        return self.slave.getReal([self.vr(n) for n in names])

    def initialize(self, start_time: float = 0.0, **parameters: float) -> int:
        """setupExperiment, enterInitializationMode, set ``parameters``, exit."""
        self.slave.setupExperiment(startTime=start_time)
        self.slave.enterInitializationMode()
        self.set(**parameters)
        return self.call(self.slave.exitInitializationMode)

    def step(self, t: float, dt: float) -> int:
        """``fmi2DoStep``; returns the FMI status."""
        return self.call(self.slave.doStep, t, dt)

    @staticmethod
    def call(function, *args) -> int:
        """Call an fmpy method and return the FMI status instead of raising."""
        try:
            function(*args)
        except FMICallException as exc:
            return exc.status
        return OK

    def errors(self) -> List[str]:
        """Messages logged with status fmi2Error or worse."""
        return [m for s, _, m in self.messages if s >= ERROR]

    def free(self) -> None:
        """``fmi2FreeInstance`` and unload."""
        self.slave.freeInstance()


def start_values(instance: Instance) -> Dict[str, float]:
    """The start values of all parameters, by name."""
    return {v.name: float(v.start) for v in instance.model_description.modelVariables
            if v.causality == "parameter" and v.type == "Real"}
