"""The PettingZoo environments of the hose task, versioned in PettingZoo's style.

* :mod:`drrql.envs.hose_v0` — the grid task (the line-segment hose of docs/spec.md §1).
* :mod:`drrql.envs.geds_hose_v0` — the same task with the GEDS spline hose underneath
  (docs/spec.md §4.6).
* :mod:`drrql.envs.geds_hose_continuous_v0` — robots anywhere in the plane commanding bounded
  displacements (Box actions) on the GEDS hose.

Each module exposes ``env()`` (round-robin, AEC), ``parallel_env()`` (joint moves) and
``raw_env`` (the AEC class). Import the module you need (``from drrql.envs import hose_v0``):
nothing is imported here, so the GEDS model is loaded only when asked for.
"""
