"""drrql — Distributed Round-Robin Q-Learning with Modular State-Action Vetoes for the
multirobot hose transportation task (Fernandez-Gauna, Etxeberria-Agiriano, Graña; PLoS ONE 2015).
"""

from __future__ import annotations

from typing import Any

from .constants import ACTION_NAMES, OUTCOME_NAMES, VIOLATION_NAMES
from .errors import ConfigError
from .task import HoseTask, MoveResult

__version__ = "0.1.0"


def __getattr__(name: str) -> Any:
    """``drrql.results`` and ``drrql.load_policy`` on first use (``import drrql`` stays light)."""
    if name == "results":
        import importlib

        return importlib.import_module(".results", __name__)
    if name == "load_policy":
        from .policy import load_policy

        return load_policy
    raise AttributeError(f"module 'drrql' has no attribute {name!r}")


__all__ = [
    "ACTION_NAMES",
    "OUTCOME_NAMES",
    "VIOLATION_NAMES",
    "ConfigError",
    "HoseTask",
    "MoveResult",
    "__version__",
    "load_policy",
    "results",
]
