"""What the joint-action baselines share (docs/spec.md §2): parameters, row helpers, the shell.

All four act with *concurrent* joint moves: one joint step is one :func:`drrql.rules.joint_move_into`
of all N robots at once (a joint step counts N local moves). The state is the offset-tuple code
only (:func:`drrql.rules.encode_state`; the absolute cells and obstacle flags are functions of it,
paper), there are no vetoes, the reward is :func:`drrql.rules.reward_of`, and one joint step is
discounted by d = γ^N, so a joint step and a round-robin cycle weigh the same [ours].
An episode starts at ``task.start_vertices`` and lasts at most ``task.max_cycles`` joint steps;
at a terminal step (goal or UTS) the target is the reward alone, at every other step — the last
one of a truncated episode included — it bootstraps. With ``slip`` p each robot's *executed*
action is replaced by a uniform one with probability p (:func:`drrql.rules.slip_action`); the
update is always for the *commanded* action. Exploration follows the LearnerConfig: Soft-Max at
τ_e (τ0 = 10 falling by τ0/n_e per episode, floored) or, with ``exploration = "epsilon"``, ε-greedy
at ε_e (:func:`drrql.explore.schedule`). Training-time greedy ties follow ``tie_break``; every
greedy evaluation breaks ties to the lowest action and never learns.

Recorded like :mod:`drrql.learners.round_robin`: the distinct tip cells of non-violating states
(start and goal state included), local moves (N per joint step), the first training episode that
reached the goal (1-based, −1 when none) and the number of training goals.

LearnerConfig fields of the D-RR-QL family (``lam``, ``trace_style``, ``max_traces``, ``watkins``,
``bootstrap``, ``optimistic``, ``update_on_failure``, ``goal_bootstrap``, ``veto_threshold``) do not
apply here and are ignored; ``vetoes = true`` is refused (the baselines have none, paper).

Kernels take the arrays one by one (numba reference-counts every array of a NamedTuple at each
call); the scalar parameters travel in :class:`JointParams`. Each learner lives in its own module:
:mod:`.team_ql`, :mod:`.independent` (D-QL, hysteretic), :mod:`.coordinated_rl`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ...constants import GOAL, N_ACTIONS
from ...errors import ConfigError
from ...explore import EPSILON_GREEDY, SOFTMAX
from ...rules import slip_action
from ...tables import SparseTable
from ..base import FIRST_TRAIN_GOAL, TRAIN_GOALS, TrainingRecord

ALL = (1 << N_ACTIONS) - 1  # the allowed-set bitmask of all five actions (no vetoes)
#: Initial payload budget of a table (Team-QL rows grow as 5^N).
_INITIAL_PAYLOAD_BYTES = 8 << 20


class JointParams(NamedTuple):
    """Scalar parameters of the kernels, derived from a LearnerConfig (see :func:`make_params`)."""

    alpha: float
    beta: float  # hysteretic negative rate (= alpha elsewhere)
    discount: float  # γ^N per joint step
    exploration: int  # SOFTMAX or EPSILON_GREEDY
    temp0: float  # τ0 or ε0
    temp_min: float
    n_episodes: int
    lowest_ties: bool  # training-time greedy ties
    all_actions: int  # ALL, as a run-time value (a literal would make numba specialize again)


def make_params(task, cfg, beta: float | None = None) -> JointParams:
    """Kernel parameters from a HoseTask and a LearnerConfig."""
    exploration = {"softmax": SOFTMAX, "epsilon": EPSILON_GREEDY}[cfg.exploration]
    temp0, temp_min = (
        (cfg.tau0, cfg.tau_min) if exploration == SOFTMAX else (cfg.epsilon0, cfg.epsilon_min)
    )
    return JointParams(
        alpha=float(cfg.alpha),
        beta=float(cfg.alpha if beta is None else beta),
        discount=float(cfg.gamma**task.n_robots),
        exploration=exploration,
        temp0=float(temp0),
        temp_min=float(temp_min),
        n_episodes=int(cfg.episodes),
        lowest_ties=cfg.tie_break == "lowest",
        all_actions=ALL,
    )


# --------------------------------------------------------------------------- shared pieces


@njit(cache=True, inline="always")
def note_goal(episode, counters):
    counters[TRAIN_GOALS] += 1
    if counters[FIRST_TRAIN_GOAL] < 0:
        counters[FIRST_TRAIN_GOAL] = episode


@njit(cache=True, inline="always")
def decode_joint(joint, actions):
    """actions[i] = digit i of the joint index in base 5 (robot 1 least significant)."""
    for i in range(actions.shape[0]):
        actions[i] = joint % N_ACTIONS
        joint //= N_ACTIONS


@njit(cache=True, inline="always")
def slip_all(actions, executed, lay, rng):
    for i in range(actions.shape[0]):
        executed[i] = slip_action(actions[i], lay, rng)


@njit(cache=True, inline="always")
def row_max(values) -> float:
    best = -np.inf
    for a in range(values.shape[0]):
        if values[a] > best:
            best = values[a]
    return best


@njit(cache=True)
def row_greedy(values, rng, lowest_ties) -> int:
    """argmax of a row of any length; ties to the lowest index or uniformly at random."""
    best = row_max(values)
    if lowest_ties:
        for a in range(values.shape[0]):
            if values[a] == best:
                return a
    n_best = 0
    for a in range(values.shape[0]):
        if values[a] == best:
            n_best += 1
    pick = rng.integers(0, n_best)
    for a in range(values.shape[0]):
        if values[a] == best:
            if pick == 0:
                return a
            pick -= 1
    return values.shape[0] - 1  # unreachable


@njit(cache=True)
def row_softmax(values, tau, rng) -> int:
    """Sample index a with probability ∝ exp((values_a − max) / τ); stable at any τ > 0."""
    top = row_max(values)
    total = 0.0
    for a in range(values.shape[0]):
        total += np.exp((values[a] - top) / tau)
    u = rng.random() * total
    for a in range(values.shape[0]):
        u -= np.exp((values[a] - top) / tau)
        if u < 0.0:
            return a
    return values.shape[0] - 1  # rounding: u landed on the total


@njit(cache=True)
def joint_select(values, exploration, temperature, rng, lowest_ties) -> int:
    """Training-time choice over a row of 5^N joint values: Soft-Max at τ, or ε-greedy at ε."""
    if exploration == SOFTMAX:
        return row_softmax(values, temperature, rng)
    if rng.random() < temperature:
        return rng.integers(0, values.shape[0])
    return row_greedy(values, rng, lowest_ties)


# --------------------------------------------------------------------------- the Python shells


class JointLearner(TrainingRecord):
    """What the four baselines share: a SparseTable, the tip-cell record, counters, save/load.

    Subclasses set ``NAME``, build ``self.table`` in ``_build`` and implement ``_train_kernel``
    and ``_evaluate_kernel``. Owner o's part of the table is saved under the prefix ``owner{o}.``.
    """

    NAME = ""
    POLICIES: tuple[str, ...] = ("joint",)
    FORMAT_VERSION = 1

    def __init__(self, task, cfg) -> None:
        self.check(task, cfg)
        self.task, self.cfg = task, cfg
        self.params = make_params(task, cfg, self._beta(cfg))
        self._new_record(task)
        self.table = self._build()

    @classmethod
    def check(cls, task, cfg) -> None:
        """Refuse, by name, a config this learner cannot run, before any table is made."""
        if cfg.vetoes:
            raise ConfigError(
                "vetoes", f"{cls.NAME} has no vetoes (paper); leave vetoes unset or false"
            )

    def _beta(self, cfg) -> float | None:
        return None

    def _build(self) -> SparseTable:
        raise NotImplementedError

    @staticmethod
    def _initial_rows(row_bytes: int) -> int:
        return int(min(4096, max(64, _INITIAL_PAYLOAD_BYTES // max(1, row_bytes))))

    # ------------------------------------------------------------------ protocol interface

    def visited_states(self) -> int:
        """Distinct states visited (every owner holds a row for each: one count per state)."""
        return int(self.table.size[0])

    def nbytes(self) -> int:
        """Bytes of every array the learner holds (allocated capacity included)."""
        return self.table.nbytes() + self.tip_seen.nbytes + self.counters.nbytes

    def row_bytes(self) -> int:
        """Payload bytes one visited state costs, over all owners (index slots excluded)."""
        return sum(
            self.table.owners * int(np.prod(shape, dtype=np.int64)) * dt.itemsize
            for shape, dt, _ in self.table.specs.values()
        )

    def _train_kernel(self, first: int, last: int, rng: np.random.Generator) -> int:
        """Run the learner's training kernel from episode ``first``; the next episode to run."""
        raise NotImplementedError

    def _evaluate_kernel(self, max_steps: int, rng: np.random.Generator) -> tuple[float, int, int]:
        """One greedy episode of the learner's evaluation kernel."""
        raise NotImplementedError

    def train(self, first_episode: int, last_episode: int, rng: np.random.Generator) -> None:
        """Run training episodes first_episode … last_episode − 1 in the kernel."""
        headroom = self.task.max_cycles + 2
        episode = first_episode
        while episode < last_episode:
            self.table.reserve(headroom)
            episode = self._train_kernel(episode, last_episode, rng)

    def evaluate(
        self, policy: str, max_cycles: int, rng: np.random.Generator
    ) -> tuple[float, int, int]:
        """One greedy episode of the joint policy: (Σ γ^{N·j} r_j, outcome code, joint steps)."""
        if policy != "joint":
            raise ValueError(f"policy: {policy!r} is not allowed; {self.NAME} has only 'joint'")
        ret, outcome, steps = self._evaluate_kernel(int(max_cycles), rng)
        return float(ret), int(outcome), int(steps)

    def greedy_length(self, max_cycles: int | None = None) -> int | None:
        """Joint steps of the greedy policy to the goal (deterministic task), None if it fails."""
        rng = np.random.default_rng(0)
        _, outcome, steps = self.evaluate("joint", max_cycles or self.task.max_cycles, rng)
        return steps if outcome == GOAL else None

    # ------------------------------------------------------------------ save / load

    def state_arrays(self) -> dict[str, np.ndarray]:
        """Every array of the learner, each owner's table part under its own prefix."""
        out: dict[str, np.ndarray] = {"format_version": np.array(self.FORMAT_VERSION)}
        for owner in range(self.table.owners):
            out.update(self.table.owner_arrays(owner, prefix=f"owner{owner}."))
        out["tip_seen"] = self.tip_seen
        out["counters"] = self.counters
        out.update(self._extra_arrays())
        return out

    def _extra_arrays(self) -> dict[str, np.ndarray]:
        return {}

    def _check_extra(self, arrays) -> None:
        pass

    def load_state_arrays(self, arrays) -> None:
        """Restore what :meth:`state_arrays` gave; training then continues exactly where it stopped."""
        version = int(arrays["format_version"])
        if version != self.FORMAT_VERSION:
            raise ValueError(
                f"format_version: {version} is not supported (expected {self.FORMAT_VERSION})"
            )
        self._check_extra(arrays)
        for owner in range(self.table.owners):
            self.table.load_owner(owner, arrays, prefix=f"owner{owner}.")
        self.tip_seen[:] = arrays["tip_seen"]
        self.counters[:] = arrays["counters"]
