"""drrql-plus, the learner beyond the paper (docs/spec.md §6): D-RR-QL's distributed round-robin
structure — one table, one model and one veto set per robot, turns in order, no messages while
learning — with model-based backups (prioritized sweeping or Dyna-Q over each robot's own cycle
model), directed exploration (optimism and a novelty bonus from its own counts), vetoes that
survive noise, and, under noise, a joint planner for the composed policy.

- :mod:`.kernel` — the compiled training loop, the backups and the priority queue;
- :mod:`.greedy` — the greedy round-robin and composed policies;
- :mod:`.joint_plan` — each robot's joint planner (RTDP over its own model);
- :mod:`.shell` — :class:`PlusLearner`, the class the protocol drives.
"""

from .shell import PlusLearner, make_plus_params

__all__ = ["PlusLearner", "make_plus_params"]
