"""Typed configuration of a run: the task, the learner and the protocol, plus named presets.

A run is a function of (:class:`RunConfig`, seed). Every field has a docstring and the spec's
default; configs change by :func:`dataclasses.replace` / :meth:`RunConfig.with_overrides`, which
validate again. Flat ``field=value`` overrides (the CLI, TOML files) name task and learner
fields alike: the two sets of names are disjoint.

Presets (docs/spec.md §2.8):

- ``paper`` — the paper as written (the default): Eq. 12, no traces, γ^N bootstrap, learning
  from failures, hose crossing checked, −1 per UTS.
- ``authors-code`` — the authors' C++ code as run; each departure is its own field, so any one
  can be switched alone: ``lam=0.9`` with ``trace_style="authors"`` (a new trace gets e = λ, all
  decay by γλ per own turn, up to 49 traces, not cut after exploration), ``bootstrap="step"``
  (γ, not γ^N), ``optimistic=true`` (only δ > 0 applied), ``update_on_failure=false`` (no Q update
  on a turn with a negative reward, only a veto), ``goal_bootstrap=true`` (the last update at the
  goal uses the max at the state after the robot's own last turn), ``check_crossing=false``,
  ``penalty_per_class=true`` (−1 per violated class), ``tie_break="lowest"``.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field
from typing import Any

from .errors import ConfigError, shown
from .learners import registry
from .task import HoseTask, task_fields

EXPLORATIONS = ("softmax", "epsilon")
PLANS = ("prioritized", "dyna", "none")


@dataclass(frozen=True)
class LearnerConfig:
    """The learner and the training protocol (docs/spec.md §2–§3), with the paper's defaults."""

    learner: str = "drrql-msav"
    """Which learner: a name of :mod:`drrql.learners.registry` (default drrql-msav, the paper's)."""
    vetoes: bool | None = None
    """Use MSAV vetoes; None means the learner's own default (on for drrql-msav, drrql-comm, centralized)."""
    alpha: float = 0.1
    """Learning rate α [code]."""
    gamma: float = 0.9
    """Discount γ per local move [code]; a joint step or a cycle is discounted by γ^N."""
    lam: float = 0.0
    """Eligibility-trace λ (0 = Eq. 12 exactly; the authors' code used 0.9)."""
    max_traces: int = 49
    """Most (state, action) traces a robot keeps (the oldest is dropped) [code]."""
    watkins: bool = True
    """Cut the traces after an exploratory (non-greedy) action (Watkins' Q(λ))."""
    trace_style: str = "paper"
    """"paper": a new trace gets e = 1 and all decay by γ^N λ per cycle; "authors": e = λ and γλ."""
    exploration: str = "softmax"
    """"softmax" (Safe Soft-Max with vetoes; paper Exp. 1) or "epsilon" (ε-greedy; Exp. 2)."""
    tau0: float = 10.0
    """Initial Soft-Max temperature τ0, decreased by τ0/n_e after each episode [code]."""
    tau_min: float = 0.01
    """Floor of the temperature [code]."""
    epsilon0: float = 1.0
    """Initial ε of ε-greedy, decreased by ε0/n_e after each episode (paper)."""
    epsilon_min: float = 0.0
    """Floor of ε."""
    veto_threshold: float = 0.0
    """A pair is vetoed once it failed and its failure rate reaches this (0: first failure) [ours]."""
    bootstrap: str = "cycle"
    """Communication-free bootstrap discount: "cycle" = γ^N (Eq. 12), "step" = γ (authors' code)."""
    optimistic: bool = False
    """Apply only positive TD errors δ > 0 (authors' code)."""
    update_on_failure: bool = True
    """Update Q on a turn whose rewards include a UTS (False: only the veto, authors' code)."""
    goal_bootstrap: bool = False
    """At the goal, bootstrap the last update with γ·max Q at the state after the robot's own last
    turn (authors' code) instead of using the reward sum alone."""
    tie_break: str = "random"
    """Training-time greedy ties: "random" or "lowest" (authors' code). Evaluations: always lowest."""
    episodes: int = 10_000
    """n_e, the number of training episodes."""
    eval_start: int = 500
    """First evaluation after this many episodes (paper: 500)."""
    eval_every: int = 500
    """Evaluate the greedy policies every this many episodes (paper: 500)."""
    eval_cycles: int = 120
    """Evaluation cap in cycles (round-robin) or joint steps (composed, joint) [code]."""
    eval_episodes: int = 0
    """Evaluation episodes per evaluation point; 0 means 1 when slip = 0 (deterministic) else 10."""
    hysteretic_beta: float | None = None
    """Hysteretic Q-learning's rate for negative TD errors, β in [0, α]; None means α/10."""
    coordination_edges: tuple[tuple[int, ...], ...] | None = None
    """Coordinated RL's coordination graph as factor scopes of 0-based robots; None: the hose chain."""
    # drrql-plus (docs/spec.md §6); every other learner ignores these fields
    plan: str = "prioritized"
    """drrql-plus backups between turns: "prioritized" (sweeping), "dyna" (random replay), "none"."""
    plan_budget: int = 50
    """drrql-plus: backups (nodes swept, or entries replayed) between two turns of a robot."""
    plan_gamma: float = 0.99
    """drrql-plus: the discount γ_p per local move its planning uses (returns are reported at γ)."""
    plan_threshold: float = 1e-6
    """drrql-plus: smallest value change that is propagated to predecessors."""
    directed: bool = True
    """drrql-plus: directed exploration (the tip's sweep, then optimism bounded by the goal's
    distance) instead of the Soft-Max / ε-greedy schedule on Q."""
    optimism: float = 0.05
    """drrql-plus: while sweeping, the exploration value of an untried move that aims at no new
    tip cell (one aimed at a new cell is worth 1)."""
    caution: float = 0.25
    """drrql-plus: while sweeping, the factor on the value of an untried move whose veto pairs
    have not all been seen to succeed (its safety unknown to the robot's own modules)."""
    noise_proof_vetoes: bool = True
    """drrql-plus, failures blamed on the command: the confidence veto rule (first failure until
    noise is seen, then a Wilson bound) instead of the threshold rule."""
    optimism_after_goal: bool = True
    """drrql-plus: once a goal was seen, act on the optimistic value bounded by the goal's
    distance (false: on the greedy value, leaving exploration to the slips)."""
    imagine: bool = True
    """drrql-plus, once a robot has seen the goal and its own action slip: when a move of a node it saw is
    proven safe by its veto modules and leads to a node it has no row for, it creates that row
    (imagined: its entries filled the same way), so that the sweeps value routes no real move
    has taken yet — the routes back from where a slip pushed the hose."""
    imagine_depth: int = 3
    """drrql-plus with ``imagine``: how many proven moves beyond a real node imagined rows reach
    (1: the nodes one move off; 2: those too, and the nodes one proven move off them; and so on,
    up to 4)."""
    joint_trials: int = 30
    """drrql-plus's composed policy, once a robot has seen its own action slip and the goal: the
    trials of its joint planner (real-time dynamic programming over its own model, from the
    joint step's state) before each of its choices (0: Eq. 15's one-robot choice; docs/spec.md
    §6.4). Up to six robots (a backup costs 5^N); beyond, Eq. 15."""
    joint_gamma: float = 0.999
    """drrql-plus: the joint planner's discount per local move (near 1, so that a plan weighs a
    joint step's risk of breaking the hose against the goal, not against a step's delay)."""
    memory_budget_gb: float = 4.0
    """drrql-plus: the most GiB its arrays may hold (allocated capacity included). Training
    stops with a MemoryBudgetError naming this field before a growth would pass it, so a task
    too large for the machine fails by name instead of being killed (six robots at 10^4
    episodes was measured to need over 20 GiB)."""
    fear_slips: bool = True
    """drrql-plus: once a goal was seen, the exploration value's slip term counts a move the
    vetoes do not prove safe, never seen executed at the node, as a violation (instead of as
    much as the best choice), so that exploring seeks routes a slip does not break."""
    on_policy_noise: bool = False
    """drrql-plus: once a robot has seen its own action slip, it acts on the greedy value after the
    goal (overriding ``optimism_after_goal``), so that the nodes it visits are the greedy
    policy's own (off: measured worse, docs/spec.md §6.4)."""
    infer_safe: bool = True
    """drrql-plus: fill the model entries a robot's own veto modules prove safe (every pair the
    move touches seen to succeed): the mover's cell moves by the action's displacement, so the
    entry leads to that node when the robot has a row for it (or to the goal it saw)."""
    greedy_unseen: bool = True
    """drrql-plus: the greedy policies, at a node the robot has no row for, value each move its
    vetoes prove safe by where its displacement leads (instead of 0 for every action)."""
    sensed_flags: bool = True
    """drrql-plus: a node's obstacle flags are known only where they were sensed — robot i's own
    flags at a real state it was in. Elsewhere (a teammate's flags, an imagined or predicted
    state) they are unknown: the collision module neither vetoes nor proves a move there. Off:
    the flags of every node are computed from its state by the rules' flag function, an oracle
    the learner may not have (kept for comparison; docs/spec.md §6.2)."""
    simultaneous_safe: bool = True
    """drrql-plus, composed policy: each robot's action must also pass its collision module at
    the joint step's start state, so that it is safe whether or not the robots composed before
    it have moved yet (the joint move is simultaneous; Eq. 15 predicts them as done)."""
    veto_executed: bool = True
    """drrql-plus: a failure is blamed on the action the robot saw itself execute (its
    displacement), not the one it commanded; the rules being deterministic given the executed
    action, the first failure is then proof, with or without slip."""
    veto_z: float = 1.64
    """drrql-plus: z of the Wilson bound of the confidence veto rule."""
    veto_confidence: float = 0.5
    """drrql-plus: a pair is vetoed while its failure rate's Wilson lower bound reaches this."""

    def __post_init__(self) -> None:
        registry.get(self.learner)  # an unknown name is a ConfigError naming the field
        for name, lo, hi, lo_open in (
            ("alpha", 0.0, 1.0, True),
            ("gamma", 0.0, 1.0, False),
            ("lam", 0.0, 1.0, False),
            ("veto_threshold", 0.0, 1.0, False),
            ("epsilon0", 0.0, 1.0, False),
            ("epsilon_min", 0.0, 1.0, False),
            ("plan_gamma", 0.0, 1.0, True),
            ("joint_gamma", 0.0, 1.0, True),
            ("plan_threshold", 0.0, 1.0, False),
            ("optimism", 0.0, 1.0, False),
            ("caution", 0.0, 1.0, False),
            ("veto_z", 0.0, 10.0, True),
            ("veto_confidence", 0.0, 1.0, True),
            ("memory_budget_gb", 0.0, 1e4, True),
        ):
            value = _number(self, name)
            if not (lo < value <= hi if lo_open else lo <= value <= hi):
                raise ConfigError(
                    name,
                    f"{value} is not allowed; must lie in {'(' if lo_open else '['}{lo}, {hi}]",
                )
        for name in ("tau0", "tau_min"):
            value = _number(self, name)
            if not 0 < value <= MAX_TEMPERATURE:
                raise ConfigError(
                    name, f"{value} is not allowed; must lie in (0, {MAX_TEMPERATURE:g}]"
                )
        for name, lo, hi in INTEGER_BOUNDS:
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, numbers.Integral)
                or not lo <= int(value) <= hi
            ):
                raise ConfigError(
                    name, f"{shown(value)} is not allowed; must be an integer in {lo} … {hi:,}"
                )
            object.__setattr__(self, name, int(value))
        points = (
            (self.episodes - self.eval_start) // self.eval_every + 1
            if self.episodes >= self.eval_start
            else 0
        )
        if points * (self.eval_episodes or 10) > MAX_EVALUATIONS:
            raise ConfigError(
                "eval_every",
                f"{self.eval_every} gives {points:,} evaluation points of "
                f"{self.eval_episodes or 'up to 10'} episode(s) each over {self.episodes:,} "
                f"episodes; at most {MAX_EVALUATIONS:,} evaluation episodes per policy "
                "(raise eval_every or eval_start)",
            )
        for name, allowed in (
            ("trace_style", ("paper", "authors")),
            ("exploration", EXPLORATIONS),
            ("bootstrap", ("cycle", "step")),
            ("tie_break", ("random", "lowest")),
            ("plan", PLANS),
        ):
            if getattr(self, name) not in allowed:
                raise ConfigError(
                    name,
                    f"{shown(getattr(self, name))} is not allowed; choose one of {', '.join(allowed)}",
                )
        for name in (
            "watkins", "optimistic", "update_on_failure", "goal_bootstrap", "directed",
            "noise_proof_vetoes", "veto_executed", "optimism_after_goal", "on_policy_noise",
            "fear_slips", "imagine",
            "infer_safe", "greedy_unseen", "simultaneous_safe", "sensed_flags",
        ):  # fmt: skip
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(
                    name, f"{shown(getattr(self, name))} is not allowed; must be true or false"
                )
        if self.hysteretic_beta is not None:
            beta = _number(self, "hysteretic_beta")
            if not 0.0 <= beta <= self.alpha:
                raise ConfigError(
                    "hysteretic_beta",
                    f"{beta} is not allowed; must lie in [0, alpha = {self.alpha}]",
                )
        if self.coordination_edges is not None:
            object.__setattr__(
                self, "coordination_edges", _coordination_edges(self.coordination_edges)
            )
        if self.vetoes is not None and not isinstance(self.vetoes, bool):
            raise ConfigError(
                "vetoes", f"{shown(self.vetoes)} is not allowed; must be true, false or unset"
            )
        if self.variant == "communicating" and self.lam > 0:
            raise ConfigError(
                "lam",
                "eligibility traces need the TD errors of every robot: use the communication-free "
                "(drrql, drrql-msav) or centralized learner, or lam = 0",
            )

    @property
    def spec(self) -> registry.LearnerSpec:
        """The learner's registry row."""
        return registry.get(self.learner)

    @property
    def variant(self) -> str:
        """The D-RR-QL variant (communication_free, communicating, centralized), else the family."""
        return str(self.spec.options.get("variant", self.spec.family))

    @property
    def uses_vetoes(self) -> bool:
        """Whether MSAV vetoes are on (the field, else the learner's default)."""
        if self.vetoes is not None:
            return self.vetoes
        return bool(self.spec.defaults.get("vetoes", False))

    def eval_points(self) -> list[int]:
        """Episode counts after which the greedy policies are evaluated."""
        return list(range(self.eval_start, self.episodes + 1, self.eval_every))


#: Largest Soft-Max temperature τ0 / τ_min.
MAX_TEMPERATURE = 1e6
#: (field, lowest, highest) of LearnerConfig's integer fields (the highest keep every counter in
#: 64 bits and every array the protocol allocates within memory).
INTEGER_BOUNDS = (
    ("max_traces", 1, 1_000_000),
    ("plan_budget", 0, 100_000),
    ("imagine_depth", 1, 4),
    ("joint_trials", 0, 10_000),
    ("episodes", 1, 1_000_000_000),
    ("eval_start", 1, 1_000_000_000),
    ("eval_every", 1, 1_000_000_000),
    ("eval_cycles", 1, 1_000_000),
    ("eval_episodes", 0, 1_000),
)
#: Most greedy evaluation episodes per policy in one run (points × episodes per point).
MAX_EVALUATIONS = 1_000_000
#: Most factor scopes of ``coordination_edges``.
MAX_EDGES = 1_000


def _coordination_edges(value: Any) -> tuple[tuple[int, ...], ...]:
    """``coordination_edges`` as a tuple of scopes, each of distinct robots ≥ 0 (checked
    against the task's robots by :class:`RunConfig`)."""
    where = "coordination_edges"
    if isinstance(value, str | bytes | dict) or not isinstance(value, list | tuple):
        raise ConfigError(where, f"{shown(value)} is not a list of robot tuples")
    if len(value) > MAX_EDGES:
        raise ConfigError(where, f"{len(value):,} scopes; at most {MAX_EDGES:,}")
    edges = []
    for e, scope in enumerate(value):
        if isinstance(scope, str | bytes | dict) or not isinstance(scope, list | tuple):
            raise ConfigError(where, f"edge {e} = {shown(scope)} is not a tuple of robots")
        for v in scope:
            if isinstance(v, bool) or not isinstance(v, numbers.Integral) or not 0 <= int(v) < 64:
                raise ConfigError(
                    where, f"edge {e} = {shown(scope)}: {shown(v)} is not a 0-based robot index"
                )
        if not scope or len(set(scope)) != len(scope):
            raise ConfigError(
                where, f"edge {e} = {shown(scope)} is not allowed; need distinct robots"
            )
        edges.append(tuple(int(v) for v in scope))
    return tuple(edges)


def _number(cfg: Any, name: str) -> float:
    """A real field as a float (set back on the frozen config); refuses non-numbers and ±inf/nan."""
    value = getattr(cfg, name)
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigError(name, f"{shown(value)} is not a number")
    try:
        finite = math.isfinite(float(value))
    except OverflowError:  # an integer beyond any float
        raise ConfigError(name, f"{shown(value)} is too large for a number") from None
    if not finite:
        raise ConfigError(name, f"{shown(value)} is not allowed; must be a finite number")
    object.__setattr__(cfg, name, float(value))
    return float(value)


def learner_fields() -> tuple[str, ...]:
    """The names of LearnerConfig's fields."""
    return tuple(f.name for f in dataclasses.fields(LearnerConfig))


PRESETS: dict[str, dict[str, Any]] = {
    "paper": {},
    "authors-code": {
        "lam": 0.9,
        "trace_style": "authors",
        "watkins": False,
        "max_traces": 49,
        "bootstrap": "step",
        "optimistic": True,
        "update_on_failure": False,
        "goal_bootstrap": True,
        "tie_break": "lowest",
        "check_crossing": False,
        "penalty_per_class": True,
    },
}


@dataclass(frozen=True)
class RunConfig:
    """Everything a run depends on but its seed."""

    task: HoseTask = field(default_factory=HoseTask)
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    preset: str = "paper"

    def __post_init__(self) -> None:
        if not isinstance(self.preset, str):
            raise ConfigError("preset", f"{shown(self.preset)} is not a preset name")
        self.task.check_solvable()  # nothing to learn when the goal can never be reached
        edges = self.learner.coordination_edges
        n = self.task.n_robots
        for e, scope in enumerate(edges or ()):
            if max(scope) >= n:
                raise ConfigError(
                    "coordination_edges",
                    f"edge {e} = {scope} is not allowed; the task's robots are 0 … {n - 1}",
                )

    @classmethod
    def from_overrides(
        cls, overrides: dict[str, Any] | None = None, preset: str = "paper"
    ) -> RunConfig:
        """A config from a preset and flat ``field=value`` overrides (task and learner fields)."""
        if not isinstance(preset, str) or preset not in PRESETS:
            raise ConfigError(
                "preset", f"{shown(preset)} is not a preset; allowed: {', '.join(PRESETS)}"
            )
        if overrides is not None and not isinstance(overrides, dict):
            raise ConfigError("overrides", f"{shown(overrides)} is not a table of field = value")
        return cls(preset=preset).with_overrides({**PRESETS[preset], **(overrides or {})})

    def with_overrides(self, overrides: dict[str, Any]) -> RunConfig:
        """A copy with flat overrides applied; unknown names raise ConfigError naming the key."""
        task_names, learner_names_ = set(task_fields()), set(learner_fields())
        task_changes, learner_changes = {}, {}
        for key, value in overrides.items():
            if key in task_names:
                task_changes[key] = value
            elif key in learner_names_:
                learner_changes[key] = value
            elif key in RETIRED_FIELDS:
                raise ConfigError(key, f"retired; {RETIRED_FIELDS[key]}")
            else:
                raise ConfigError(
                    key, "unknown field; allowed: " + ", ".join(sorted(task_names | learner_names_))
                )
        task = self.task.replace(**task_changes) if task_changes else self.task
        learner = (
            dataclasses.replace(self.learner, **learner_changes)
            if learner_changes
            else self.learner
        )
        return dataclasses.replace(self, task=task, learner=learner)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON/TOML friendly) of the full config."""
        task = {name: _plain(getattr(self.task, name)) for name in task_fields()}
        learner = {name: _plain(getattr(self.learner, name)) for name in learner_fields()}
        return {"preset": self.preset, "task": task, "learner": learner}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunConfig:
        """Inverse of :meth:`to_dict`."""
        unknown = set(data) - {"preset", "task", "learner"}
        if unknown:
            raise ConfigError(sorted(unknown)[0], "unknown key; allowed: preset, task, learner")
        flat = {**data.get("task", {}), **data.get("learner", {})}
        for name in RETIRED_FIELDS:  # a config saved by an earlier version
            flat.pop(name, None)
        return cls(preset=data.get("preset", "paper")).with_overrides(flat)


#: Fields of earlier versions: a saved config drops them, a new one naming them is an error.
RETIRED_FIELDS = {
    "joint_lookahead": "drrql-plus's composed policy now plans by joint_trials (docs/spec.md §6.4)",
}


def _plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


#: The largest run-config file read (as the experiment files' limit).
MAX_CONFIG_BYTES = 16 * 2**20


def read_toml_overrides(path: str) -> tuple[dict[str, Any], str | None]:
    """Flat overrides and the preset (if any) of a TOML run-config file.

    Keys may be flat (``alpha = 0.2``) or grouped in ``[task]`` and ``[learner]`` tables; a
    top-level ``preset`` names a preset. Unknown keys are refused by the config itself.
    """
    import tomllib

    try:
        with open(path, "rb") as fh:
            raw = fh.read(MAX_CONFIG_BYTES + 1)  # a bounded read: /dev/zero is no config
        if len(raw) > MAX_CONFIG_BYTES:
            raise ConfigError("config", f"{path}: larger than {MAX_CONFIG_BYTES // 2**20} MB")
        data = tomllib.loads(raw.decode("utf-8"))
    except OSError as err:
        raise ConfigError("config", f"cannot read {path!r}: {err.strerror or err}") from None
    except UnicodeDecodeError:
        raise ConfigError("config", f"{path}: not a UTF-8 text file") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError("config", f"{path}: not valid TOML ({err})") from None
    preset = data.pop("preset", None)
    if preset is not None and (not isinstance(preset, str) or preset not in PRESETS):
        raise ConfigError(
            "preset", f"{shown(preset)} is not a preset; allowed: {', '.join(PRESETS)}"
        )
    flat: dict[str, Any] = {}
    tables = {"task": set(task_fields()), "learner": set(learner_fields())}
    for key, value in data.items():
        if key in tables and isinstance(value, dict):
            for name, v in value.items():
                if name not in tables[key]:
                    raise ConfigError(
                        f"{key}.{name}",
                        f"not a {key} field; allowed: {', '.join(sorted(tables[key]))}",
                    )
                if name in flat:
                    raise ConfigError(f"{key}.{name}", "is given twice in the file")
                flat[name] = v
        else:
            if key in flat:
                raise ConfigError(key, "is given twice in the file")
            flat[key] = value
    return flat, preset
