"""The grid hose task's PettingZoo environments under their first import path.

Everything lives in :mod:`drrql.envs.hose_v0` (its docstring documents the environments); this
module re-exports it, so ``from drrql.env import env, parallel_env`` keeps working.
"""

from __future__ import annotations

from .envs.hose_v0 import (
    OBSERVATIONS,
    HoseAECEnv,
    HoseParallelEnv,
    env,
    parallel_env,
    raw_env,
)

__all__ = ["OBSERVATIONS", "HoseAECEnv", "HoseParallelEnv", "env", "parallel_env", "raw_env"]
