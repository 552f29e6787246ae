"""The joint-action baselines the paper measured D-RR-QL against (SPEC §2 "Baselines").

All four act with *concurrent* joint moves: one joint step is one :func:`drrql.rules.joint_move_into`
of all N robots at once (a joint step counts N local moves). The state is the offset-tuple code
only (:func:`drrql.rules.encode_state`; the absolute cells and obstacle flags are functions of it,
paper), there are no vetoes, the reward is :func:`drrql.rules.reward_of`, and one joint step is
discounted by d = γ^N, so a joint step and a round-robin cycle weigh the same [SPEC, ours].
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

**Team-QL** — Littman (2001), "Value-function reinforcement learning in Markov games",
Cognitive Systems Research 2(1):55–66 (team games). One table over states × 5^N joint actions
(a = Σ_i a_i·5^i, robot 1 least significant), rows allocated when a state is first seen:

    Q(s, a) ← Q(s, a) + α [r + γ^N max_a' Q(s', a') − Q(s, a)]          (r alone at a terminal step)

Soft-Max over the 5^N joint values (stable: exp((Q − max Q)/τ)) or ε-greedy (a uniform joint action
= each robot uniform). Deviations: none beyond the shared conventions above.

**Distributed Q-learning (D-QL)** — Lauer & Riedmiller (2000), "An algorithm for distributed
reinforcement learning in cooperative multi-agent systems", ICML 2000, pp. 535–542. Robot i keeps
Q_i(s, a_i), initialized to 0, and a policy table π_i(s) (−1 = not yet set):

    Q_i(s, a_i) ← max{Q_i(s, a_i), r + γ^N max_a' Q_i(s', a')}             (no α: deterministic rule)
    π_i(s) ← a_i   only when max_a Q_i(s, a) strictly increased by that update

(their policy rule; the max increases only when the new Q_i(s, a_i) exceeds the old maximum, and
then a_i is the argmax). Each robot explores on its own: Soft-Max over Q_i(s, ·), or ε-greedy whose
greedy part is π_i(s) (the lowest argmax of Q_i when π_i(s) is unset, ``tie_break`` otherwise).
The greedy joint policy is (π_1(s), …, π_N(s)), an unset π_i(s) (equivalently Q_i(s, ·) all 0, see
below) read as the lowest-index argmax of Q_i(s, ·), i.e. ``up``. The update rule itself is
:func:`dql_update`, which the tests also drive on the climbing game.

*Guarantees on this task.* Lauer & Riedmiller prove, for deterministic cooperative multi-agent
MDPs with Q_i initialized to a lower bound (0 with non-negative rewards) and every (s, a) tried
infinitely often, that Q_i(s, a_i) converges to max_{a: a_i} Q*(s, a) and the π rule makes the
joint policy optimal (the strict-improvement rule resolves coordination among equally good joint
actions, since all robots see the same transitions). Here, with ``slip = 0``, the task is a
deterministic cooperative MDP with absorbing terminal states (goal, UTS), which the proof admits,
and truncation bootstraps, so the values are those of the untruncated task. Rewards are not
non-negative (−1 on a UTS), but a target below the initial 0 is never applied, so Q_i converges
to max(0, max_{a: a_i} Q*(s, a)): wherever the goal is reachable (V*(s) > 0) the limit and the
greedy joint policy are optimal; from states with V* ≤ 0 (every continuation fails) all values
stay 0 and π is the arbitrary ``up`` — harmless, as no policy does better there. What does *not*
hold: (1) with ``slip > 0`` the task is stochastic and the max rule keeps the luckiest outcome
ever seen: values overestimate and the convergence result is void (Lauer & Riedmiller say so
themselves); (2) the infinite-visits assumption: a finite n_e with decaying Soft-Max/ε-greedy
explores nowhere near every (s, a) of 49^N · 5 pairs; until a training episode reaches the goal
every Q_i stays exactly 0 (failures teach D-QL nothing), so on the paper's task it may never leave
the arbitrary initial policy; (3) the guarantee is asymptotic — no rate.

**Coordinated RL (C-RL)** — Guestrin, Lagoudakis & Parr (2002), "Coordinated reinforcement
learning", ICML 2002, pp. 227–234. The joint value is a sum of factors over a coordination graph
E (default: the chain of hose neighbours (i, i+1); any list of edges — in fact any factor scopes,
each a tuple of distinct robots — may be given; a robot in no factor gets a unary factor Q_i(s, a_i),
so N = 1 is the single factor Q_1(s, a_1)):

    Q(s, a) = Σ_{e ∈ E} Q_e(s, a_e)
    δ = r + γ^N max_a' Q(s', a') − Q(s, a)        (r − Q(s, a) at a terminal step)
    Q_e(s, a_e) ← Q_e(s, a_e) + α δ               for every factor e (the shared global TD error)

max_a' by exact variable elimination (:class:`VEPlan`) over the graph, written for general graphs:
variables are eliminated one at a time in a given order (default: greedy min-degree, which on the
chain eliminates robot 1, 2, …), each elimination building a max-marginal factor over the
eliminated variable's neighbours (scopes of any size, as elimination creates them) and a table of
best responses; the joint action is recovered by a backward pass. Soft-Max exploration samples
the joint action *exactly* from p(a) ∝ exp(Q(s, a)/τ) by the same elimination in the (log-sum-exp,
sum-product) semiring followed by backward sampling — no 5^N enumeration; ε-greedy uses a uniform
joint action or the VE greedy action. The greedy evaluation uses VE (max-sum). Deviations: the
factors are tabular in the full state code (Guestrin et al. use linear value functions over state
features; the paper's baselines use the offsets only); every factor moves by αδ, so Q(s, a) moves
by |E|·α·δ; greedy ties inside VE are broken in the backward pass variable by variable (lowest
action, or uniformly among the tied values of that variable with ``tie_break = "random"``), which
yields *a* maximizer, not necessarily the lowest joint index. The authors' code used a depth-first
pass instead of VE (SPEC §2); this is VE as the paper describes it.

**Hysteretic Q-learning** — Matignon, Laurent & Le Fort-Piat (2007), "Hysteretic Q-learning: an
algorithm for decentralized reinforcement learning in cooperative multi-agent teams", IROS 2007,
pp. 64–69. Independent learners Q_i(s, a_i) with two rates:

    δ_i = r + γ^N max_a' Q_i(s', a') − Q_i(s, a_i)        (r − Q_i(s, a_i) at a terminal step)
    Q_i(s, a_i) ← Q_i(s, a_i) + α δ_i  if δ_i ≥ 0,  else + β δ_i,   β < α

β is ``cfg.hysteretic_beta`` when the LearnerConfig has that field, else α/10 [ours]; β = α is plain
independent Q-learning (Claus & Boutilier 1998). Each robot explores on its own (Soft-Max /
ε-greedy over Q_i); the greedy joint policy is each robot's lowest argmax. The rule is
:func:`hysteretic_update`. Deviations: none beyond the shared conventions.

LearnerConfig fields of the D-RR-QL family (``lam``, ``trace_style``, ``max_traces``, ``watkins``,
``bootstrap``, ``optimistic``, ``update_on_failure``, ``goal_bootstrap``, ``veto_threshold``) do not
apply here and are ignored; ``vetoes = true`` is refused (the baselines have none, paper).

Kernels take the arrays one by one (numba reference-counts every array of a NamedTuple at each
call); the scalar parameters travel in :class:`JointParams`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numba import njit

from ..config import JOINT_LEARNERS
from ..constants import GOAL, N_ACTIONS, OK
from ..errors import ConfigError
from ..explore import EPSILON_GREEDY, SOFTMAX, greedy, schedule, select, softmax
from ..protocol import JOINT_LEARNER_CLASSES
from ..rules import copy_vertices, encode_state, joint_move_into, reward_of, slip_action
from ..tables import SparseTable, find_or_insert, find_row
from .common import (
    FIRST_TRAIN_GOAL,
    LOCAL_MOVES,
    TRAIN_GOALS,
    TrainingRecord,
    mark_tip,
)

ALL = (1 << N_ACTIONS) - 1  # the allowed-set bitmask of all five actions (no vetoes)
# variable-elimination semirings
VE_MAX, VE_LOGSUMEXP = 0, 1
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


# --------------------------------------------------------------------------- update rules


@njit(cache=True)
def dql_update(q, pi, owner, row, action, target) -> bool:
    """Lauer & Riedmiller's rule on Q_i = q[owner], π_i = pi[owner]; returns whether Q rose.

    Q_i(s, a) ← max(Q_i(s, a), target); π_i(s) ← a only when max_b Q_i(s, b) strictly increased.
    """
    if target > q[owner, row, action]:
        old_max = row_max(q[owner, row])
        q[owner, row, action] = target
        if target > old_max:
            pi[owner, row] = action
        return True
    return False


@njit(cache=True)
def hysteretic_update(q, owner, row, action, target, alpha, beta) -> float:
    """Matignon et al.'s rule: δ = target − Q; Q += α δ if δ ≥ 0 else β δ. Returns δ."""
    delta = target - q[owner, row, action]
    if delta >= 0.0:
        q[owner, row, action] += alpha * delta
    else:
        q[owner, row, action] += beta * delta
    return delta


# --------------------------------------------------------------------------- Team-QL kernels


@njit(cache=True)
def train_team(
    lay, disc_index, start, p, first_episode, last_episode, rng,
    keys, rowmap, size, q, tip_seen, counters,
):  # fmt: skip
    """Team-QL episodes first_episode … last_episode − 1; returns the next episode to run
    (early when the table may not hold another episode's rows: grow and call again)."""
    n = lay.n_robots
    row_capacity = min(q.shape[1], keys.shape[1] // 2)
    verts = np.empty_like(start)
    new = np.empty_like(start)
    actions = np.empty(n, dtype=np.int64)
    executed = np.empty(n, dtype=np.int64)
    for episode in range(first_episode, last_episode):
        if size.max() + lay.max_cycles + 2 > row_capacity:
            return episode
        temperature = schedule(p.temp0, p.temp_min, episode, p.n_episodes)
        copy_vertices(start, verts)
        row, _ = find_or_insert(keys, rowmap, size, 0, encode_state(verts, lay, disc_index))
        mark_tip(verts, lay, tip_seen, counters)
        for _ in range(lay.max_cycles):
            values = q[0, row]
            joint = joint_select(values, p.exploration, temperature, rng, p.lowest_ties)
            decode_joint(joint, actions)
            slip_all(actions, executed, lay, rng)
            outcome, bits = joint_move_into(verts, executed, lay, new)
            reward = reward_of(outcome, bits, lay)
            counters[LOCAL_MOVES] += n
            if outcome != OK:
                values[joint] += p.alpha * (reward - values[joint])
                if outcome == GOAL:
                    note_goal(episode, counters)
                    mark_tip(new, lay, tip_seen, counters)
                break
            next_row, _ = find_or_insert(keys, rowmap, size, 0, encode_state(new, lay, disc_index))
            target = reward + p.discount * row_max(q[0, next_row])
            values[joint] += p.alpha * (target - values[joint])
            copy_vertices(new, verts)
            row = next_row
            mark_tip(verts, lay, tip_seen, counters)
    return last_episode


@njit(cache=True)
def evaluate_team(lay, disc_index, start, p, max_steps, rng, keys, rowmap, q):
    """One greedy Team-QL episode (ties lowest, no learning): (return, outcome, joint steps)."""
    n = lay.n_robots
    verts = start.copy()
    new = np.empty_like(start)
    actions = np.empty(n, dtype=np.int64)
    executed = np.empty(n, dtype=np.int64)
    ret, discount, outcome, steps = 0.0, 1.0, OK, 0
    for _ in range(max_steps):
        row = find_row(keys, rowmap, 0, encode_state(verts, lay, disc_index))
        joint = row_greedy(q[0, row], rng, True) if row >= 0 else 0
        decode_joint(joint, actions)
        slip_all(actions, executed, lay, rng)
        outcome, bits = joint_move_into(verts, executed, lay, new)
        ret += discount * reward_of(outcome, bits, lay)
        discount *= p.discount
        steps += 1
        if outcome != OK:
            break
        copy_vertices(new, verts)
    return ret, outcome, steps


# --------------------------------------------------------------------------- independent learners

DQL, HYSTERETIC = 0, 1


@njit(cache=True, inline="always")
def independent_action(rule, values, policy, p, temperature, rng) -> int:
    """Robot i's own training-time choice over Q_i(s, ·)."""
    if p.exploration == SOFTMAX:
        return softmax(values, p.all_actions, temperature, rng)
    if rule == DQL:
        if rng.random() < temperature:
            return rng.integers(0, N_ACTIONS)
        if policy >= 0:
            return policy
        return greedy(values, p.all_actions, rng, p.lowest_ties)
    return select(values, p.all_actions, p.exploration, temperature, rng, p.lowest_ties)


@njit(cache=True, inline="always")
def independent_update(rule, q, pi, owner, row, action, target, p):
    if rule == DQL:
        dql_update(q, pi, owner, row, action, target)
    else:
        hysteretic_update(q, owner, row, action, target, p.alpha, p.beta)


@njit(cache=True)
def train_independent(
    rule, lay, disc_index, start, p, first_episode, last_episode, rng,
    keys, rowmap, size, q, pi, tip_seen, counters,
):  # fmt: skip
    """D-QL (``rule`` DQL) or hysteretic (HYSTERETIC) episodes; see :func:`train_team`.

    Robot i owns q[i] (rows, 5) and, for D-QL, pi[i] (rows,); hysteretic passes a dummy pi.
    """
    n = lay.n_robots
    row_capacity = min(q.shape[1], keys.shape[1] // 2)
    verts = np.empty_like(start)
    new = np.empty_like(start)
    actions = np.empty(n, dtype=np.int64)
    executed = np.empty(n, dtype=np.int64)
    rows = np.empty(n, dtype=np.int64)
    for episode in range(first_episode, last_episode):
        if size.max() + lay.max_cycles + 2 > row_capacity:
            return episode
        temperature = schedule(p.temp0, p.temp_min, episode, p.n_episodes)
        copy_vertices(start, verts)
        code = encode_state(verts, lay, disc_index)
        for i in range(n):
            rows[i], _ = find_or_insert(keys, rowmap, size, i, code)
        mark_tip(verts, lay, tip_seen, counters)
        for _ in range(lay.max_cycles):
            for i in range(n):
                policy = pi[i, rows[i]] if rule == DQL else -1
                actions[i] = independent_action(rule, q[i, rows[i]], policy, p, temperature, rng)
            slip_all(actions, executed, lay, rng)
            outcome, bits = joint_move_into(verts, executed, lay, new)
            reward = reward_of(outcome, bits, lay)
            counters[LOCAL_MOVES] += n
            if outcome != OK:
                for i in range(n):
                    independent_update(rule, q, pi, i, rows[i], actions[i], reward, p)
                if outcome == GOAL:
                    note_goal(episode, counters)
                    mark_tip(new, lay, tip_seen, counters)
                break
            code = encode_state(new, lay, disc_index)
            for i in range(n):
                next_row, _ = find_or_insert(keys, rowmap, size, i, code)
                target = reward + p.discount * row_max(q[i, next_row])
                independent_update(rule, q, pi, i, rows[i], actions[i], target, p)
                rows[i] = next_row
            copy_vertices(new, verts)
            mark_tip(verts, lay, tip_seen, counters)
    return last_episode


@njit(cache=True)
def evaluate_independent(rule, lay, disc_index, start, p, max_steps, rng, keys, rowmap, q, pi):
    """Greedy joint policy of independent learners: π_i(s) for D-QL (lowest argmax of Q_i when
    unset), the lowest argmax of Q_i for hysteretic. (return, outcome, joint steps)."""
    n = lay.n_robots
    verts = start.copy()
    new = np.empty_like(start)
    actions = np.empty(n, dtype=np.int64)
    executed = np.empty(n, dtype=np.int64)
    ret, discount, outcome, steps = 0.0, 1.0, OK, 0
    for _ in range(max_steps):
        code = encode_state(verts, lay, disc_index)
        for i in range(n):
            row = find_row(keys, rowmap, i, code)
            a = 0
            if row >= 0:
                a = pi[i, row] if rule == DQL else -1
                if a < 0:
                    a = greedy(q[i, row], p.all_actions, rng, True)
            actions[i] = a
        slip_all(actions, executed, lay, rng)
        outcome, bits = joint_move_into(verts, executed, lay, new)
        ret += discount * reward_of(outcome, bits, lay)
        discount *= p.discount
        steps += 1
        if outcome != OK:
            break
        copy_vertices(new, verts)
    return ret, outcome, steps


# --------------------------------------------------------------------------- variable elimination
#
# A *plan* fixes, once per graph and elimination order, which factors each elimination combines
# and where every factor lives in a flat workspace; the kernels only execute it. Factors 0 … F−1
# are the learner's (their values are the first ``n_init`` entries of a Q row, factor f at
# fscope[f, 1], entry Σ_m a_{scope[m]}·5^m); factor F + k is created by elimination step k.
#   fscope (F + n, 2 + n) int64: arity, workspace offset, the scope's variables (−1 padded)
#   steps  (n, 3 + maxF) int64: eliminated variable, number of factors combined, offset of its
#          best-response table in ``choice``, the combined factor ids
#   smap   (n, maxF, n) int64: for combined factor j, slot m of its scope → position of that
#          variable in the new factor's scope, −1 for the eliminated variable itself
#   final  (G,) int64: the factors left at the end (all with empty scope); their sum is the value


@njit(cache=True, inline="always")
def _step_values(k, fscope, steps, smap, ws, xd, vals):
    """vals[c] = Σ over the factors combined at step k of their value at (new scope = xd, v = c)."""
    nf = steps[k, 1]
    for c in range(N_ACTIONS):
        s = 0.0
        for j in range(nf):
            f = steps[k, 3 + j]
            idx = 0
            mul = 1
            for m in range(fscope[f, 0]):
                pos = smap[k, j, m]
                idx += (c if pos < 0 else xd[pos]) * mul
                mul *= N_ACTIONS
            s += ws[fscope[f, 1] + idx]
        vals[c] = s


@njit(cache=True, inline="always")
def _ve_forward(values, scale, n_init, fscope, steps, smap, final, ws, choice, xd, vals, mode):
    """Eliminate every variable in the plan's order (``mode`` VE_MAX: max-sum, recording the best
    responses in ``choice``; VE_LOGSUMEXP: log-sum-exp of scale · values). Returns the value."""
    n = steps.shape[0]
    n_factors = fscope.shape[0] - n
    for e in range(n_init):
        ws[e] = values[e] * scale
    for k in range(n):
        g = n_factors + k
        arity = fscope[g, 0]
        offset = fscope[g, 1]
        size = 1
        for _ in range(arity):
            size *= N_ACTIONS
        for x in range(size):
            rest = x
            for m in range(arity):
                xd[m] = rest % N_ACTIONS
                rest //= N_ACTIONS
            _step_values(k, fscope, steps, smap, ws, xd, vals)
            best = vals[0]
            best_c = 0
            for c in range(1, N_ACTIONS):
                if vals[c] > best:
                    best = vals[c]
                    best_c = c
            if mode == VE_MAX:
                ws[offset + x] = best
                choice[steps[k, 2] + x] = best_c
            else:
                total = 0.0
                for c in range(N_ACTIONS):
                    total += np.exp(vals[c] - best)
                ws[offset + x] = best + np.log(total)
    value = 0.0
    for j in range(final.shape[0]):
        value += ws[fscope[final[j], 1]]
    return value


@njit(cache=True)
def ve_max(values, n_init, fscope, steps, smap, final, ws, choice, xd, vals):
    """max_a Σ_f values_f(a) by variable elimination (max-sum); prepares :func:`ve_argmax`."""
    return _ve_forward(
        values, 1.0, n_init, fscope, steps, smap, final, ws, choice, xd, vals, VE_MAX
    )


@njit(cache=True)
def ve_logsumexp(values, scale, n_init, fscope, steps, smap, final, ws, choice, xd, vals):
    """log Σ_a exp(scale · Σ_f values_f(a)) by variable elimination; prepares :func:`ve_sample`."""
    return _ve_forward(
        values, scale, n_init, fscope, steps, smap, final, ws, choice, xd, vals, VE_LOGSUMEXP
    )


@njit(cache=True, inline="always")
def _scope_index(fscope, g, actions, xd) -> int:
    """Index of the already-fixed actions of factor g's scope (their digits into xd)."""
    x = 0
    mul = 1
    for m in range(fscope[g, 0]):
        d = actions[fscope[g, 2 + m]]
        xd[m] = d
        x += d * mul
        mul *= N_ACTIONS
    return x


@njit(cache=True)
def ve_argmax(fscope, steps, choice, xd, actions):
    """After :func:`ve_max`: a maximizer, each variable (reverse elimination order) taking its
    lowest best response to the variables fixed after it."""
    n = steps.shape[0]
    n_factors = fscope.shape[0] - n
    for k in range(n - 1, -1, -1):
        x = _scope_index(fscope, n_factors + k, actions, xd)
        actions[steps[k, 0]] = choice[steps[k, 2] + x]


@njit(cache=True, inline="always")
def _ve_backward(fscope, steps, smap, ws, xd, vals, actions, rng, mode):
    n = steps.shape[0]
    n_factors = fscope.shape[0] - n
    for k in range(n - 1, -1, -1):
        _scope_index(fscope, n_factors + k, actions, xd)
        _step_values(k, fscope, steps, smap, ws, xd, vals)
        top = vals[0]
        for c in range(1, N_ACTIONS):
            if vals[c] > top:
                top = vals[c]
        chosen = N_ACTIONS - 1
        if mode == VE_MAX:
            n_best = 0
            for c in range(N_ACTIONS):
                if vals[c] == top:
                    n_best += 1
            pick = rng.integers(0, n_best)
            for c in range(N_ACTIONS):
                if vals[c] == top:
                    if pick == 0:
                        chosen = c
                        break
                    pick -= 1
        else:
            total = 0.0
            for c in range(N_ACTIONS):
                total += np.exp(vals[c] - top)
            u = rng.random() * total
            for c in range(N_ACTIONS):
                u -= np.exp(vals[c] - top)
                if u < 0.0:
                    chosen = c
                    break
        actions[steps[k, 0]] = chosen


@njit(cache=True)
def ve_argmax_random(fscope, steps, smap, ws, xd, vals, actions, rng):
    """After :func:`ve_max`: a maximizer, each variable's tied best responses broken uniformly."""
    _ve_backward(fscope, steps, smap, ws, xd, vals, actions, rng, VE_MAX)


@njit(cache=True)
def ve_sample(fscope, steps, smap, ws, xd, vals, actions, rng):
    """After :func:`ve_logsumexp` at scale 1/τ: an exact draw from p(a) ∝ exp(Q(s, a)/τ), each
    variable (reverse elimination order) sampled from its conditional given those fixed after it."""
    _ve_backward(fscope, steps, smap, ws, xd, vals, actions, rng, VE_LOGSUMEXP)


@njit(cache=True, inline="always")
def factor_entry(fscope, f, actions) -> int:
    """Index into a Q row of factor f's entry for the joint action ``actions``."""
    idx = 0
    mul = 1
    for m in range(fscope[f, 0]):
        idx += actions[fscope[f, 2 + m]] * mul
        mul *= N_ACTIONS
    return fscope[f, 1] + idx


@njit(cache=True)
def factored_value(values, fscope, n_factors, actions) -> float:
    """Q(s, a) = Σ_f Q_f(s, a_f) for the joint action ``actions``."""
    s = 0.0
    for f in range(n_factors):
        s += values[factor_entry(fscope, f, actions)]
    return s


def min_degree_order(n_vars: int, scopes: Sequence[Sequence[int]]) -> tuple[int, ...]:
    """A greedy min-degree elimination order (ties to the lowest variable) for factor scopes."""
    nbrs = {v: set() for v in range(n_vars)}
    for scope in scopes:
        for v in scope:
            nbrs[v].update(w for w in scope if w != v)
    order = []
    remaining = set(range(n_vars))
    while remaining:
        v = min(remaining, key=lambda u: (len(nbrs[u] & remaining), u))
        live = nbrs[v] & remaining
        for w in live:
            nbrs[w].update(live - {w})
        remaining.remove(v)
        order.append(v)
    return tuple(order)


class VEPlan:
    """Exact variable elimination over factors with the given scopes, in the given order.

    ``scopes``: one tuple of distinct variables (0 … n_vars − 1) per factor, any arity ≥ 1. The
    factor values are one flat row: factor f occupies ``offsets[f]`` … + 5^|scope_f|, entry
    Σ_m a_{scope[m]}·5^m. ``order`` defaults to :func:`min_degree_order`. The value never depends
    on the order (tests check this); the cost does (5^(largest created scope + 1) per step).
    """

    def __init__(
        self,
        n_vars: int,
        scopes: Sequence[Sequence[int]],
        order: Sequence[int] | None = None,
    ) -> None:
        if n_vars < 1:
            raise ValueError(f"n_vars: {n_vars} is not allowed; must be ≥ 1")
        clean = []
        for f, scope in enumerate(scopes):
            s = tuple(int(v) for v in scope)
            if not s or len(set(s)) != len(s) or not all(0 <= v < n_vars for v in s):
                raise ValueError(
                    f"scopes[{f}]: {tuple(scope)} is not allowed; need distinct variables in "
                    f"0 … {n_vars - 1}"
                )
            clean.append(s)
        order = min_degree_order(n_vars, clean) if order is None else tuple(int(v) for v in order)
        if sorted(order) != list(range(n_vars)):
            raise ValueError(f"order: {order} is not a permutation of 0 … {n_vars - 1}")
        self.n_vars, self.scopes, self.order = n_vars, tuple(clean), order
        n_factors = len(clean)
        all_scopes: list[tuple[int, ...]] = list(clean)
        offsets, cursor = [], 0
        for s in clean:
            offsets.append(cursor)
            cursor += N_ACTIONS ** len(s)
        self.n_init = cursor
        live = list(range(n_factors))
        step_rows, maps, choice_cursor = [], [], 0
        for v in order:
            involved = [f for f in live if v in all_scopes[f]]
            new_scope = tuple(sorted({w for f in involved for w in all_scopes[f]} - {v}))
            all_scopes.append(new_scope)
            offsets.append(cursor)
            cursor += N_ACTIONS ** len(new_scope)
            step_rows.append((v, len(involved), choice_cursor, involved))
            choice_cursor += N_ACTIONS ** len(new_scope)
            maps.append(
                [[-1 if w == v else new_scope.index(w) for w in all_scopes[f]] for f in involved]
            )
            live = [f for f in live if f not in involved] + [len(all_scopes) - 1]
        max_f = max(1, max(r[1] for r in step_rows))
        self.fscope = np.full((len(all_scopes), 2 + n_vars), -1, dtype=np.int64)
        for f, s in enumerate(all_scopes):
            self.fscope[f, 0], self.fscope[f, 1] = len(s), offsets[f]
            self.fscope[f, 2 : 2 + len(s)] = s
        self.steps = np.full((n_vars, 3 + max_f), -1, dtype=np.int64)
        self.smap = np.full((n_vars, max_f, n_vars), -1, dtype=np.int64)
        for k, (v, nf, co, involved) in enumerate(step_rows):
            self.steps[k, :3] = (v, nf, co)
            self.steps[k, 3 : 3 + nf] = involved
            for j, m in enumerate(maps[k]):
                self.smap[k, j, : len(m)] = m
        self.final = np.array(live, dtype=np.int64)
        self.offsets = np.array(offsets[:n_factors], dtype=np.int64)
        self.ws = np.zeros(cursor, dtype=np.float64)
        self.choice = np.zeros(max(1, choice_cursor), dtype=np.int64)
        self.xd = np.zeros(n_vars, dtype=np.int64)
        self.vals = np.zeros(N_ACTIONS, dtype=np.float64)
        self.largest_scope = max(len(s) for s in all_scopes[n_factors:])

    def nbytes(self) -> int:
        """Bytes of the plan and its workspaces."""
        return sum(
            a.nbytes for a in (self.fscope, self.steps, self.smap, self.final, self.ws, self.choice)
        )

    def _check(self, values) -> np.ndarray:
        values = np.ascontiguousarray(values, dtype=np.float64)
        if values.shape != (self.n_init,):
            raise ValueError(f"values: shape {values.shape} is not allowed; need ({self.n_init},)")
        return values

    def maximize(
        self, values, rng: np.random.Generator | None = None, lowest_ties: bool = True
    ) -> tuple[float, np.ndarray]:
        """(max_a Σ_f values_f(a), a maximizing joint action)."""
        values = self._check(values)
        rng = np.random.default_rng(0) if rng is None else rng
        best = ve_max(
            values, self.n_init, self.fscope, self.steps, self.smap, self.final, self.ws,
            self.choice, self.xd, self.vals,
        )  # fmt: skip
        actions = np.zeros(self.n_vars, dtype=np.int64)
        if lowest_ties:
            ve_argmax(self.fscope, self.steps, self.choice, self.xd, actions)
        else:
            ve_argmax_random(
                self.fscope, self.steps, self.smap, self.ws, self.xd, self.vals, actions, rng
            )
        return float(best), actions

    def log_partition(self, values, tau: float = 1.0) -> float:
        """log Σ_a exp(Σ_f values_f(a) / τ)."""
        values = self._check(values)
        return float(
            ve_logsumexp(
                values, 1.0 / tau, self.n_init, self.fscope, self.steps, self.smap, self.final,
                self.ws, self.choice, self.xd, self.vals,
            )
        )  # fmt: skip

    def sample(self, values, tau: float, rng: np.random.Generator) -> np.ndarray:
        """A joint action drawn from p(a) ∝ exp(Σ_f values_f(a) / τ)."""
        self.log_partition(values, tau)
        actions = np.zeros(self.n_vars, dtype=np.int64)
        ve_sample(self.fscope, self.steps, self.smap, self.ws, self.xd, self.vals, actions, rng)
        return actions

    def value(self, values, actions) -> float:
        """Σ_f values_f(a) for one joint action."""
        values = self._check(values)
        return float(
            factored_value(
                values, self.fscope, len(self.scopes), np.asarray(actions, dtype=np.int64)
            )
        )


# --------------------------------------------------------------------------- Coordinated RL kernels


@njit(cache=True)
def train_coordinated(
    lay, disc_index, start, p, first_episode, last_episode, rng,
    keys, rowmap, size, q, fscope, steps, smap, final, ws, choice, xd, vals, tip_seen, counters,
):  # fmt: skip
    """Coordinated-RL episodes (one owner; a row holds every factor of a state); see
    :func:`train_team`."""
    n = lay.n_robots
    n_factors = fscope.shape[0] - n
    n_init = q.shape[2]
    row_capacity = min(q.shape[1], keys.shape[1] // 2)
    verts = np.empty_like(start)
    new = np.empty_like(start)
    actions = np.empty(n, dtype=np.int64)
    executed = np.empty(n, dtype=np.int64)
    for episode in range(first_episode, last_episode):
        if size.max() + lay.max_cycles + 2 > row_capacity:
            return episode
        temperature = schedule(p.temp0, p.temp_min, episode, p.n_episodes)
        copy_vertices(start, verts)
        row, _ = find_or_insert(keys, rowmap, size, 0, encode_state(verts, lay, disc_index))
        mark_tip(verts, lay, tip_seen, counters)
        for _ in range(lay.max_cycles):
            values = q[0, row]
            if p.exploration == SOFTMAX:
                ve_logsumexp(
                    values, 1.0 / temperature, n_init, fscope, steps, smap, final, ws, choice,
                    xd, vals,
                )  # fmt: skip
                ve_sample(fscope, steps, smap, ws, xd, vals, actions, rng)
            elif rng.random() < temperature:
                for i in range(n):
                    actions[i] = rng.integers(0, N_ACTIONS)
            else:
                ve_max(values, n_init, fscope, steps, smap, final, ws, choice, xd, vals)
                if p.lowest_ties:
                    ve_argmax(fscope, steps, choice, xd, actions)
                else:
                    ve_argmax_random(fscope, steps, smap, ws, xd, vals, actions, rng)
            slip_all(actions, executed, lay, rng)
            outcome, bits = joint_move_into(verts, executed, lay, new)
            reward = reward_of(outcome, bits, lay)
            counters[LOCAL_MOVES] += n
            target = reward
            next_row = -1
            if outcome == OK:
                next_row, _ = find_or_insert(
                    keys, rowmap, size, 0, encode_state(new, lay, disc_index)
                )
                target += p.discount * ve_max(
                    q[0, next_row], n_init, fscope, steps, smap, final, ws, choice, xd, vals
                )
            step = p.alpha * (target - factored_value(values, fscope, n_factors, actions))
            for f in range(n_factors):
                values[factor_entry(fscope, f, actions)] += step
            if outcome != OK:
                if outcome == GOAL:
                    note_goal(episode, counters)
                    mark_tip(new, lay, tip_seen, counters)
                break
            copy_vertices(new, verts)
            row = next_row
            mark_tip(verts, lay, tip_seen, counters)
    return last_episode


@njit(cache=True)
def evaluate_coordinated(
    lay, disc_index, start, p, max_steps, rng, keys, rowmap, q,
    fscope, steps, smap, final, ws, choice, xd, vals,
):  # fmt: skip
    """Greedy C-RL episode: the VE joint action (ties lowest). (return, outcome, joint steps)."""
    n = lay.n_robots
    n_init = q.shape[2]
    zeros = np.zeros(n_init)
    verts = start.copy()
    new = np.empty_like(start)
    actions = np.empty(n, dtype=np.int64)
    executed = np.empty(n, dtype=np.int64)
    ret, discount, outcome, steps_done = 0.0, 1.0, OK, 0
    for _ in range(max_steps):
        row = find_row(keys, rowmap, 0, encode_state(verts, lay, disc_index))
        values = q[0, row] if row >= 0 else zeros
        ve_max(values, n_init, fscope, steps, smap, final, ws, choice, xd, vals)
        ve_argmax(fscope, steps, choice, xd, actions)
        slip_all(actions, executed, lay, rng)
        outcome, bits = joint_move_into(verts, executed, lay, new)
        ret += discount * reward_of(outcome, bits, lay)
        discount *= p.discount
        steps_done += 1
        if outcome != OK:
            break
        copy_vertices(new, verts)
    return ret, outcome, steps_done


# --------------------------------------------------------------------------- the Python shells


class JointLearner(TrainingRecord):
    """What the four baselines share: a SparseTable, the tip-cell record, counters, save/load.

    Subclasses set ``NAME``, build ``self.table`` in ``_build`` and implement ``_train_kernel``
    and ``_evaluate_kernel``. Owner o's part of the table is saved under the prefix ``owner{o}.``.
    """

    NAME = ""
    POLICIES = ("joint",)
    FORMAT_VERSION = 1

    def __init__(self, task, cfg) -> None:
        if cfg.vetoes:
            raise ConfigError(
                "vetoes", f"{self.NAME} has no vetoes (paper); leave vetoes unset or false"
            )
        self.task, self.cfg = task, cfg
        self.params = make_params(task, cfg, self._beta(cfg))
        self._new_record(task)
        self.table = self._build()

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


class TeamQLearner(JointLearner):
    """Team-QL (Littman 2001): one Q(s, a) over 5^N joint actions; see the module docstring."""

    NAME = "team-ql"

    def _build(self) -> SparseTable:
        n_joint = N_ACTIONS**self.task.n_robots
        return SparseTable(
            1, {"q": ((n_joint,), "float64", 0.0)}, rows=self._initial_rows(8 * n_joint)
        )

    def _train_kernel(self, first, last, rng):
        task, t = self.task, self.table
        return train_team(
            task.layout, task.disc_index, task.start_vertices, self.params, first, last, rng,
            t.keys, t.rowmap, t.size, t["q"], self.tip_seen, self.counters,
        )  # fmt: skip

    def _evaluate_kernel(self, max_steps, rng):
        task, t = self.task, self.table
        return evaluate_team(
            task.layout, task.disc_index, task.start_vertices, self.params, max_steps, rng,
            t.keys, t.rowmap, t["q"],
        )  # fmt: skip

    def q_values(self, positions) -> np.ndarray:
        """Q(s, ·) over the 5^N joint actions (zeros for an unvisited state)."""
        row = self.table.row(0, self.task.encode(positions))
        q = self.table["q"]
        return q[0, row].copy() if row >= 0 else np.zeros(q.shape[2])


class _IndependentLearner(JointLearner):
    RULE = DQL

    def _train_kernel(self, first, last, rng):
        task, t = self.task, self.table
        return train_independent(
            self.RULE, task.layout, task.disc_index, task.start_vertices, self.params, first,
            last, rng, t.keys, t.rowmap, t.size, t["q"], self._pi(), self.tip_seen, self.counters,
        )  # fmt: skip

    def _evaluate_kernel(self, max_steps, rng):
        task, t = self.task, self.table
        return evaluate_independent(
            self.RULE, task.layout, task.disc_index, task.start_vertices, self.params, max_steps,
            rng, t.keys, t.rowmap, t["q"], self._pi(),
        )  # fmt: skip

    def _pi(self) -> np.ndarray:
        return self._dummy_pi

    def q_values(self, robot: int, positions) -> np.ndarray:
        """Q_i(s, ·) of robot i (zeros for an unvisited state)."""
        row = self.table.row(robot, self.task.encode(positions))
        return self.table["q"][robot, row].copy() if row >= 0 else np.zeros(N_ACTIONS)


class DistributedQLearner(_IndependentLearner):
    """Distributed Q-learning (Lauer & Riedmiller 2000); see the module docstring."""

    NAME = "distributed-ql"
    RULE = DQL

    def _build(self) -> SparseTable:
        n = self.task.n_robots
        return SparseTable(
            n,
            {"q": ((N_ACTIONS,), "float64", 0.0), "pi": ((), "int8", -1)},
            rows=self._initial_rows(n * (8 * N_ACTIONS + 1)),
        )

    def _pi(self) -> np.ndarray:
        return self.table["pi"]

    def policy(self, positions) -> np.ndarray:
        """(π_1(s), …, π_N(s)); −1 where unset (the greedy policy then uses argmax Q_i)."""
        code = self.task.encode(positions)
        out = np.full(self.task.n_robots, -1, dtype=np.int64)
        for i in range(self.task.n_robots):
            row = self.table.row(i, code)
            if row >= 0:
                out[i] = self.table["pi"][i, row]
        return out


class HystereticQLearner(_IndependentLearner):
    """Hysteretic Q-learning (Matignon et al. 2007); see the module docstring."""

    NAME = "hysteretic-ql"
    RULE = HYSTERETIC

    def _beta(self, cfg) -> float:
        beta = cfg.alpha / 10 if cfg.hysteretic_beta is None else cfg.hysteretic_beta
        if not 0.0 <= beta <= cfg.alpha:
            raise ConfigError(
                "hysteretic_beta", f"{beta} is not allowed; must lie in [0, alpha = {cfg.alpha}]"
            )
        return beta

    def _build(self) -> SparseTable:
        n = self.task.n_robots
        self._dummy_pi = np.full((n, 1), -1, dtype=np.int8)
        return SparseTable(
            n, {"q": ((N_ACTIONS,), "float64", 0.0)}, rows=self._initial_rows(n * 8 * N_ACTIONS)
        )


def chain_edges(n_robots: int) -> tuple[tuple[int, int], ...]:
    """The coordination graph of hose neighbours: edges (i, i + 1), 0-based."""
    return tuple((i, i + 1) for i in range(n_robots - 1))


class CoordinatedRLearner(JointLearner):
    """Coordinated RL (Guestrin, Lagoudakis & Parr 2002); see the module docstring.

    ``edges``: the coordination graph as factor scopes over 0-based robots (pairs, or any tuples
    of distinct robots); default ``cfg.coordination_edges`` when the config has that field, else
    the chain :func:`chain_edges`. A robot in no factor gets a unary factor. ``order``: the
    elimination order (default min-degree).
    """

    NAME = "coordinated-rl"

    def __init__(
        self,
        task,
        cfg,
        edges: Sequence[Sequence[int]] | None = None,
        order: Sequence[int] | None = None,
    ) -> None:
        n = task.n_robots
        if edges is None:
            edges = cfg.coordination_edges
        edges = chain_edges(n) if edges is None else edges
        scopes: list[tuple[int, ...]] = []
        for e, scope in enumerate(edges):
            s = tuple(sorted(int(v) for v in scope))
            if not s or len(set(s)) != len(s) or not all(0 <= v < n for v in s):
                raise ConfigError(
                    "coordination_edges",
                    f"edge {e} = {tuple(scope)} is not allowed; need distinct robots in 0 … {n - 1}",
                )
            if s in scopes:
                raise ConfigError("coordination_edges", f"edge {s} is given twice")
            scopes.append(s)
        covered = {v for s in scopes for v in s}
        scopes += [(v,) for v in range(n) if v not in covered]
        try:
            self.plan = VEPlan(n, scopes, order)
        except ValueError as err:
            raise ConfigError("coordination_order", str(err)) from None
        super().__init__(task, cfg)

    @property
    def scopes(self) -> tuple[tuple[int, ...], ...]:
        """The factor scopes (edges, plus unary factors of uncovered robots)."""
        return self.plan.scopes

    def _build(self) -> SparseTable:
        return SparseTable(
            1,
            {"q": ((self.plan.n_init,), "float64", 0.0)},
            rows=self._initial_rows(8 * self.plan.n_init),
        )

    def _plan_arrays(self):
        pl = self.plan
        return pl.fscope, pl.steps, pl.smap, pl.final, pl.ws, pl.choice, pl.xd, pl.vals

    def _train_kernel(self, first, last, rng):
        task, t = self.task, self.table
        return train_coordinated(
            task.layout, task.disc_index, task.start_vertices, self.params, first, last, rng,
            t.keys, t.rowmap, t.size, t["q"], *self._plan_arrays(), self.tip_seen, self.counters,
        )  # fmt: skip

    def _evaluate_kernel(self, max_steps, rng):
        task, t = self.task, self.table
        return evaluate_coordinated(
            task.layout, task.disc_index, task.start_vertices, self.params, max_steps, rng,
            t.keys, t.rowmap, t["q"], *self._plan_arrays(),
        )  # fmt: skip

    def nbytes(self) -> int:
        return super().nbytes() + self.plan.nbytes()

    def factor_values(self, positions) -> np.ndarray:
        """The flat row of every factor's values at positions (zeros when unvisited)."""
        row = self.table.row(0, self.task.encode(positions))
        return self.table["q"][0, row].copy() if row >= 0 else np.zeros(self.plan.n_init)

    def _extra_arrays(self) -> dict[str, np.ndarray]:
        return {"graph.fscope": self.plan.fscope[: len(self.plan.scopes)]}

    def _check_extra(self, arrays) -> None:
        saved = np.asarray(arrays["graph.fscope"])
        if not np.array_equal(saved, self.plan.fscope[: len(self.plan.scopes)]):
            raise ValueError("graph.fscope: the saved coordination graph differs from this one")


LEARNER_CLASSES: dict[str, type[JointLearner]] = {
    cls.NAME: cls
    for cls in (TeamQLearner, DistributedQLearner, CoordinatedRLearner, HystereticQLearner)
}
for _name, _cls in LEARNER_CLASSES.items():
    if _name not in JOINT_LEARNERS:  # config.py lists them; keep the two in step
        raise RuntimeError(f"{_name} is missing from drrql.config.JOINT_LEARNERS")
    JOINT_LEARNER_CLASSES[_name] = _cls

__all__ = [
    "CoordinatedRLearner",
    "DistributedQLearner",
    "HystereticQLearner",
    "JointLearner",
    "TeamQLearner",
    "VEPlan",
    "chain_edges",
    "dql_update",
    "hysteretic_update",
    "min_degree_order",
]
