"""taylor-npc: finite-horizon nonlinear predictive control by Taylor approximation.

The package is layered; each subpackage imports only those below it::

    cli                      the ``taylor-npc`` command
    report                   figures, report.md, Foxglove layouts, the peers table
    studies                  study files, designs, metrics, backends, the runner
    cosim                    system files, the fmpy master, SSP export
    archive | fmi            MCAP run files and index | model descriptions, FMU build
    common                   the run-result type, YAML with line marks
    peers                    computed torque, Kanayama, NMPC (on top of control)
    control                  the paper: models, gains, laws, observer, simulator

The public API below is imported lazily, so ``import taylor_npc.control`` (what every
FMU does) loads numpy and scipy only.

Examples
--------
>>> from taylor_npc import presets, simulate
>>> res = simulate(presets.get("arm-integral-tight").with_(t_final=0.01))
>>> res["q"].shape
(11, 2)
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

#: public name -> (module, attribute or None for the module itself)
_API = {
    # the paper (control)
    "simulate": ("taylor_npc.control.simulate", "simulate"),
    "SimResult": ("taylor_npc.control.simulate", "SimResult"),
    "presets": ("taylor_npc.control.presets", None),
    "ArmScenario": ("taylor_npc.control.scenarios", "ArmScenario"),
    "UnicycleScenario": ("taylor_npc.control.scenarios", "UnicycleScenario"),
    "ArmParameters": ("taylor_npc.control.arm_model", "ArmParameters"),
    "UnicycleParameters": ("taylor_npc.control.unicycle_model", "UnicycleParameters"),
    "ArmLaw": ("taylor_npc.control.law_arm", "ArmLaw"),
    "UnicycleLaw": ("taylor_npc.control.law_unicycle", "UnicycleLaw"),
    "GeneralLaw": ("taylor_npc.control.law_general", "GeneralLaw"),
    "GauthierObserver": ("taylor_npc.control.observer", "GauthierObserver"),
    "ArmController": ("taylor_npc.control.controllers", "ArmController"),
    "UnicycleController": ("taylor_npc.control.controllers", "UnicycleController"),
    "ArmReference": ("taylor_npc.control.references", "ArmReference"),
    "UnicycleReference": ("taylor_npc.control.references", "UnicycleReference"),
    # co-simulation
    "load_system": ("taylor_npc.cosim.system", "load_system"),
    "run_system": ("taylor_npc.cosim.master", "run_system"),
    "export_ssp": ("taylor_npc.cosim.ssp", "export_ssp"),
    # studies and the archive
    "load_study": ("taylor_npc.studies.schema", "load_study"),
    "run_study": ("taylor_npc.studies.runner", "run_study"),
    "read_run": ("taylor_npc.archive.runs", "read_run"),
    "read_index": ("taylor_npc.archive.runs", "read_index"),
    "RunResult": ("taylor_npc.common.records", "RunResult"),
    # report
    "build_report": ("taylor_npc.report.document", "build_report"),
}

__all__ = sorted(_API)


def __getattr__(name: str) -> Any:
    try:
        module, attr = _API[name]
    except KeyError:
        raise AttributeError(f"module 'taylor_npc' has no attribute {name!r}") from None
    # Relative to this package's own name: inside an FMU the package is bundled under a
    # content-hashed name (taylor_npc.fmi.runtime), and must never import another copy.
    value = importlib.import_module("." + module.partition(".")[2], __name__)
    if attr is not None:
        value = getattr(value, attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))
