"""Every learner of the project, one module per learner or family; :mod:`.registry` lists them.

- :mod:`.base` — the :class:`~.base.Learner` interface and the training record they share;
- :mod:`.round_robin` — the D-RR-QL family (the paper's learners);
- :mod:`.joint` — the joint-action baselines (Team-QL, D-QL, C-RL, hysteretic);
- :mod:`.variable_elimination` — exact variable elimination, used by Coordinated RL.
"""
