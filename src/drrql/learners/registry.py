"""The learner registry: every learner the project can train, one row each.

A row (:class:`LearnerSpec`) names the learner, its family, the name figures and reports show,
where its class lives (``"module:Class"``, imported only when a run needs it), the keyword
arguments the class is built with, and the config defaults that are this learner's own. The
config, the protocol, the plots, the report, the benchmarks and the tests all read this table;
nothing else lists learners.

Adding a learner: write a class that satisfies :class:`drrql.learners.base.Learner` in a new
module, then add one row to :data:`LEARNERS`. ``drrql train --learner NAME`` then trains it and
``drrql plot`` draws it. From outside the package, a distribution may instead declare its row
as an entry point in the group ``drrql.learners`` (the value names a :class:`LearnerSpec`); it
is registered on import, in every process, so sweeps on a pool see it too. :func:`register`
adds a row at run time (the tests do that with a toy learner; it reaches only this process).
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from ..errors import ConfigError

#: The families: how a learner acts. Round-robin learners are evaluated with the round-robin
#: greedy policy and the composed joint policy (Eq. 15); joint learners with their joint policy.
FAMILIES = ("round_robin", "joint")


@dataclass(frozen=True)
class LearnerSpec:
    """One learner: what the rest of the project needs to know about it."""

    name: str
    """The name in configs and on the command line (``--learner NAME``)."""
    family: str
    """``round_robin`` (one robot acts per local move) or ``joint`` (concurrent joint moves)."""
    display_name: str
    """The name in figures and reports."""
    target: str
    """``"package.module:Class"``; the class is imported when a run needs it."""
    summary: str
    """One line for ``--help`` and the docs: the rule and its source."""
    options: Mapping[str, Any] = field(default_factory=dict)
    """Keyword arguments the class is built with (e.g. the D-RR-QL variant)."""
    defaults: Mapping[str, Any] = field(default_factory=dict)
    """This learner's own value of config fields whose default is None ("the learner's default")."""
    colour: str | None = None
    """A fixed figure colour, so the learner looks the same in every figure (None: assigned)."""
    robot: str | None = None
    """``"package.module:Class"`` of the process that runs one robot of this learner
    (``--agents processes|ray``, :mod:`drrql.distributed`); None: it has no per-robot split."""
    episode_seconds: float = 1e-3
    """Training seconds per episode on the paper's task at n_e = 10^4 (defaults, one core of the
    2-core development machine; ``benchmarks/bench_episode_cost.py``, docs/benchmarks/
    episode_cost.json): sweeps estimate their time from it."""

    def __post_init__(self) -> None:
        if self.family not in FAMILIES:
            raise ValueError(f"family: {self.family!r} is not allowed; choose {FAMILIES}")
        for name in ("target", "robot"):
            value = getattr(self, name)
            if value is not None and ":" not in value:
                raise ValueError(f"{name}: {value!r} is not 'module:Class'")
        object.__setattr__(self, "options", MappingProxyType(dict(self.options)))
        object.__setattr__(self, "defaults", MappingProxyType(dict(self.defaults)))

    def load(self) -> type:
        """The learner class (imported now)."""
        return _import(self.target)

    def check(self, config: Any) -> None:
        """Refuse, by name (a ConfigError), a run config the class cannot run, before any work:
        its ``check(task, learner_config)`` when it has one (the learner's own rules)."""
        check = getattr(self.load(), "check", None)
        if check is not None:
            check(config.task, config.learner)

    def robot_class(self) -> type[Any]:
        """The class of this learner's robot process (imported now; see ``robot``)."""
        if not self.robot:
            raise ConfigError("agents", f"learner {self.name!r} has no per-robot split")
        return _import(self.robot)


def _import(target: str) -> type[Any]:
    module, _, name = target.partition(":")
    return getattr(importlib.import_module(module), name)


_RR = "drrql.learners.round_robin.shell:RoundRobinLearner"
_RR_ROBOT = "drrql.distributed.robot:Robot"

#: Every shipped learner, in the order ``--help``, figures and tables list them.
LEARNERS: tuple[LearnerSpec, ...] = (
    LearnerSpec(
        "drrql-msav", "round_robin", "D-RR-QL+MSAV", _RR,
        "communication-free D-RR-QL (Eq. 12) with modular state-action vetoes (the paper's learner)",
        options={"variant": "communication_free"}, defaults={"vetoes": True}, colour="#1f77b4",
        robot=_RR_ROBOT, episode_seconds=0.00041,
    ),
    LearnerSpec(
        "drrql", "round_robin", "D-RR-QL", _RR,
        "communication-free D-RR-QL (Eq. 12) without vetoes",
        options={"variant": "communication_free"}, defaults={"vetoes": False}, colour="#ff7f0e",
        robot=_RR_ROBOT, episode_seconds=4.6e-06,
    ),
    LearnerSpec(
        "drrql-comm", "round_robin", "D-RR-QL comm.", _RR,
        "communicating one-step D-RR-QL: the next robot's max is the message; with MSAV",
        options={"variant": "communicating"}, defaults={"vetoes": True}, colour="#17becf",
        robot=_RR_ROBOT, episode_seconds=0.00055,
    ),
    LearnerSpec(
        "centralized", "round_robin", "centralized RR-QL", _RR,
        "centralized round-robin Q-learning C-RR-SG (Eq. 11): one table Q(s, a, i); with MSAV",
        options={"variant": "centralized"}, defaults={"vetoes": True}, colour="#8c564b",
        episode_seconds=0.00044,
    ),
    LearnerSpec(
        "drrql-plus", "round_robin", "drrql-plus", "drrql.learners.plus.shell:PlusLearner",
        "D-RR-QL's robots with their own cycle models: prioritized sweeping, directed "
        "exploration, noise-proof vetoes (beyond the paper)",
        defaults={"vetoes": True}, colour="#000000",
        robot="drrql.distributed.plus_robot:PlusRobot",
        episode_seconds=0.00063,
    ),
    LearnerSpec(
        "team-ql", "joint", "Team-QL", "drrql.learners.joint.team_ql:TeamQLearner",
        "Team Q-learning (Littman 2001): one Q over states × 5^N joint actions",
        colour="#d62728",
        episode_seconds=1.8e-05,
    ),
    LearnerSpec(
        "distributed-ql", "joint", "D-QL", "drrql.learners.joint.independent:DistributedQLearner",
        "Distributed Q-learning (Lauer & Riedmiller 2000): optimistic Q_i, π on strict improvement",
        colour="#2ca02c",
        episode_seconds=2.1e-06,
    ),
    LearnerSpec(
        "coordinated-rl", "joint", "C-RL",
        "drrql.learners.joint.coordinated_rl:CoordinatedRLearner",
        "Coordinated RL (Guestrin et al. 2002): edge factors on the hose chain, variable elimination",
        colour="#9467bd",
        episode_seconds=6.5e-06,
    ),
    LearnerSpec(
        "hysteretic-ql", "joint", "Hysteretic-QL",
        "drrql.learners.joint.independent:HystereticQLearner",
        "Hysteretic Q-learning (Matignon et al. 2007): independent Q_i, rates α (δ ≥ 0), β < α",
        colour="#e377c2",
        episode_seconds=2.2e-06,
    ),
)  # fmt: skip

#: The entry-point group through which other distributions add learners.
ENTRY_POINT_GROUP = "drrql.learners"

_REGISTRY: dict[str, LearnerSpec] = {spec.name: spec for spec in LEARNERS}


def register(spec: LearnerSpec) -> LearnerSpec:
    """Add a learner at run time (a plug-in, or a test's toy learner); refuses a taken name."""
    if spec.name in _REGISTRY:
        raise ValueError(f"name: learner {spec.name!r} is already registered")
    _REGISTRY[spec.name] = spec
    return spec


def unregister(name: str) -> None:
    """Remove a learner added by :func:`register` (shipped learners cannot be removed)."""
    if any(spec.name == name for spec in LEARNERS):
        raise ValueError(f"name: {name!r} is a shipped learner")
    _REGISTRY.pop(name, None)


def learner_names() -> tuple[str, ...]:
    """Every learner the protocol can train, in registry order."""
    return tuple(_REGISTRY)


def get(name: str) -> LearnerSpec:
    """The row of learner ``name``; an unknown name is a ConfigError naming the field."""
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ConfigError(
            "learner", f"{name!r} is not a learner; allowed: {', '.join(learner_names())}"
        ) from None


def names_of(family: str) -> tuple[str, ...]:
    """The learners of one family."""
    return tuple(name for name, spec in _REGISTRY.items() if spec.family == family)


def distributable() -> tuple[str, ...]:
    """The learners that can run one process per robot (their row names a ``robot`` class)."""
    return tuple(name for name, spec in _REGISTRY.items() if spec.robot)


def display_name(name: str) -> str:
    """The figure and report name of a learner (the name itself when it is not registered)."""
    spec = _REGISTRY.get(name)
    return spec.display_name if spec else name


def colour(name: str) -> str | None:
    """A registered learner's fixed figure colour, or None."""
    spec = _REGISTRY.get(name)
    return spec.colour if spec else None


def _register_entry_points() -> None:
    """Register the rows other installed distributions declare (a broken one is skipped with a
    warning, so that one bad plug-in does not stop the project)."""
    import warnings
    from importlib.metadata import entry_points

    for point in entry_points(group=ENTRY_POINT_GROUP):
        try:
            spec = point.load()
            if not isinstance(spec, LearnerSpec):
                raise TypeError(f"{point.value} is not a LearnerSpec")
            register(spec)
        except Exception as err:  # a plug-in's failure is reported, not fatal
            warnings.warn(f"learner entry point {point.name!r} skipped: {err}", stacklevel=2)


_register_entry_points()
