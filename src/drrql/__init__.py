"""drrql — Distributed Round-Robin Q-Learning with Modular State-Action Vetoes for the
multirobot hose transportation task (Fernandez-Gauna, Etxeberria-Agiriano, Graña; PLoS ONE 2015).
"""

from __future__ import annotations

from .constants import ACTION_NAMES, OUTCOME_NAMES, VIOLATION_NAMES
from .errors import ConfigError
from .task import HoseTask, MoveResult

__version__ = "0.1.0"

__all__ = [
    "ACTION_NAMES",
    "OUTCOME_NAMES",
    "VIOLATION_NAMES",
    "ConfigError",
    "HoseTask",
    "MoveResult",
    "__version__",
]
