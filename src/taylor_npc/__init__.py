"""taylor-npc: finite-horizon nonlinear predictive control by Taylor approximation.

The core package: plants, gains derived from the costs, control laws,
observer, references and a closed-loop simulator.  It imports numpy and
scipy only (no FMI).
"""

from .arm_model import ArmParameters
from .controllers import ArmController, UnicycleController
from .law_arm import ArmLaw
from .law_general import GeneralLaw
from .law_unicycle import UnicycleLaw
from .observer import GauthierObserver
from .references import ArmReference, UnicycleReference
from .scenarios import ArmScenario, UnicycleScenario
from .simulate import SimResult, simulate
from .unicycle_model import UnicycleParameters

__version__ = "0.1.0"

__all__ = [
    "ArmParameters",
    "UnicycleParameters",
    "ArmLaw",
    "UnicycleLaw",
    "GeneralLaw",
    "GauthierObserver",
    "ArmController",
    "UnicycleController",
    "ArmReference",
    "UnicycleReference",
    "ArmScenario",
    "UnicycleScenario",
    "SimResult",
    "simulate",
]
