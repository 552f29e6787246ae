"""The joint-action baselines the paper measured D-RR-QL against (docs/spec.md §2): Team-QL,
Distributed Q-learning, Coordinated RL, and hysteretic Q-learning. Shared conventions are in
:mod:`.base`; each learner has its own module."""
