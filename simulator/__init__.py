"""foamt1 simulator: the VF+ST film-network model of T1 relaxation (Zaccagnino, Audebert & Cox)
and the simpler DS, VF and ST models, in the paper's dimensionless units.

Imports numpy and scipy only (pandas lazily, for ``SimResult.history``).
"""

from .api import MODELS, simulate
from .errors import SimulationError
from .params import Geometry, Params
from .result import HISTORY_COLUMNS, SimResult, Snapshot

__all__ = ["MODELS", "simulate", "SimulationError", "Geometry", "Params", "SimResult",
           "Snapshot", "HISTORY_COLUMNS"]
__version__ = "0.1.0"
