"""The D-RR-QL family (docs/spec.md §2.1–§2.6): communication-free D-RR-QL (Algorithm 1,
Eq. 12), its communicating one-step variant and the centralized C-RR-SG learner (Eq. 11), with
MSAV vetoes, eligibility traces, the learned model and the composed joint policy (Eq. 15).

- :mod:`.kernel` — the compiled training and evaluation loops and their update rules;
- :mod:`.compose` — the joint-policy composition by message passing;
- :mod:`.shell` — :class:`RoundRobinLearner`, the Python class the protocol drives.
"""

from .shell import RoundRobinLearner, make_params

__all__ = ["RoundRobinLearner", "make_params"]
