"""drrql-plus's joint planner for the composed policy under noise (docs/spec.md §6.4).

A joint step commits all N commands before any slip is seen; the round-robin values Q^e price
each robot's own slip but let the robots after it answer that slip, which a joint step does
not. So once a robot has seen its own action slip and the goal, it plans for joint execution on
its own model, by real-time dynamic programming (RTDP; Barto, Bradtke & Singh 1995) over the
states at the start of a joint step:

    Q_J(s, c) = Σ_b Π_k P(b_k | c_k) W(s, b),   P(b | c) = (1 − p̂)[b = c] + p̂/5,
    W(s, b)   = γ_J^k r   when the chain b_1 … b_N of local moves ends the episode at move k + 1
                          with reward r,
                γ_J^N V_J(s′)   when it runs through to the state s′,
    V_J(s)    = max_c Q_J(s, c)   once s was backed up; before, V^e of robot i's row of
                (s, turn 0), or 0 where it has none.

γ_J (``joint_gamma``, 0.999 per local move) is near 1: at γ_p = 0.99 a plan would take a 3.5 %
risk of breaking the hose to save one joint step.

A chain runs through robot i's model of the round-robin game (:func:`model_step`): an entry it
saw leads where it saw it lead; another move its modules prove safe displaces the mover (onto
the goal cell it saw: R_goal); a move they do not prove safe counts as a violation. As the
robots of a joint step leave their cells at once, a move its collision module does not prove
safe in the step's start state counts as a violation too. So the planner needs no row for a
state: it plans through the states the modules generalize to, where slips push the hose. Its
proofs read every mover's obstacle flags from the state, so it acts only where every node's flags
are known (``sensed_flags = false``; :func:`.greedy.compose_robot_plus` calls it then only).

Before each of its composed choices, robot i runs ``joint_trials`` trials from the step's state:
at each node the joint command of highest Q_J at the node's last backup (a node is backed up
when first expanded; ties to the lowest joint command), the executed actions drawn from its
slip model with its own generator, until the chain ends the episode or after
:data:`TRIAL_STEPS` joint steps; then every node of the trial is backed up, the last first. It
then takes its digit of the best command whose first i digits are its predecessors' commands.
A node's expanded chains (5^N successors and returns) and every V_J are kept until the model
changes (:meth:`.shell.PlusLearner.models_changed`); once the store is full no node is
expanded any more (its V_J stays where it started).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ...constants import N_ACTIONS, NONE
from ...kernel_struct import KernelStruct, KernelStructType, define_kernel_struct
from ...rules import decode_state_into, valid_obstacle_flags
from ...tables import EMPTY, find_or_insert, find_row
from ...vetoes import COLLISION_MODULE
from .arrays import TERMINAL, UNKNOWN
from .kernel import displaced_code, proof_counts, proven_moves
from .values import cell_index, node_values, tip_reaches_goal

#: The most joint steps of one trial (the paper's task needs 11 without slips).
TRIAL_STEPS = 60
#: Bytes of expanded chains each robot may keep (5^N int32 successors and float32 returns per
#: node: 13,421 nodes at N = 4).
EXPANSION_BYTES = 64 * 2**20
#: Nodes each robot's hash holds per node of the store (measured: 9–11 new nodes per expansion
#: on the paper's task under slip 0.1).
NODES_PER_EXPANSION = 24
#: The most robots the planner plans for: a backup costs 5^N (15,625 joint commands at 6).
MAX_PLAN_ROBOTS = 6


class JointPlan(KernelStruct):
    """Each robot's joint planner (axis 0 the robot): the hash of its nodes (state codes at a
    joint step's start), their V_J, the store of expanded chains, a trial's path and the
    robot's generator. A kernel struct (see :mod:`drrql.kernel_struct`); build it with
    :func:`joint_plan`."""

    FIELDS = (
        "keys",  # (N, slots) int64 hash of state codes
        "rowmap",  # (N, slots) int64 the node of each slot
        "size",  # (N,) int64 nodes used
        "code",  # (N, nodes) int64 the node's state code
        "value",  # (N, nodes) float64 V_J
        "command",  # (N, nodes) int64 the joint command of highest Q_J at its last backup
        "place",  # (N, nodes) int32 the node's place in the store (−1: not expanded)
        "places_used",  # (N,) int64
        "successor",  # (N, places, 5^N) int32 the node a chain runs to (−1: it ends the episode)
        "chain_return",  # (N, places, 5^N) float32 … and the chain's discounted return
        "path",  # (TRIAL_STEPS,) int64 a trial's nodes
        "chain_code",  # (N,) int64 the state before each move of a chain
        "chain_digit",  # (N,) int64 the executed action of each move
        "start_proven",  # (N,) int64 each mover's collision-proven actions at the start
        "rng",  # (N,) uint64 each robot's xorshift64* state
        "scores",  # (5^N,) float64 W, then Q_J, of the node last backed up
        "start",  # (N + 1, 2) int64 the vertices of the node being expanded
        "verts",  # (N + 1, 2) int64
        "scratch",  # (N + 1, 2) int64
    )


class JointPlanType(KernelStructType):
    """numba's type of :class:`JointPlan`."""


_pack_joint_plan = define_kernel_struct(JointPlanType, JointPlan)


@njit(cache=True)
def _new_joint_plan(values):
    return _pack_joint_plan(values)


JointPlan.build = _new_joint_plan


def joint_plan(n_robots: int, expansion_bytes: int) -> JointPlan:
    """An empty planner for each of ``n_robots`` robots with ``expansion_bytes`` of chain store
    each (at least one node's; reserved, its pages committed as nodes are expanded). The node
    hash is written in full: room for NODES_PER_EXPANSION new nodes per expansion, or 5^N where
    that is fewer (an expansion reaches at most 5^N nodes; 25 MiB per robot at N = 4)."""
    width = N_ACTIONS**n_robots
    places = max(1, expansion_bytes // (8 * width))
    nodes = places * min(NODES_PER_EXPANSION, width) + width
    slots = 1 << int(np.ceil(np.log2(2 * nodes)))
    return JointPlan.of(
        keys=np.full((n_robots, slots), EMPTY, dtype=np.int64),
        rowmap=np.zeros((n_robots, slots), dtype=np.int64),
        size=np.zeros(n_robots, dtype=np.int64),
        code=np.zeros((n_robots, nodes), dtype=np.int64),
        value=np.zeros((n_robots, nodes)),
        command=np.zeros((n_robots, nodes), dtype=np.int64),
        place=np.full((n_robots, nodes), -1, dtype=np.int32),
        places_used=np.zeros(n_robots, dtype=np.int64),
        successor=np.empty((n_robots, places, width), dtype=np.int32),
        chain_return=np.empty((n_robots, places, width), dtype=np.float32),
        path=np.empty(TRIAL_STEPS, dtype=np.int64),
        chain_code=np.empty(n_robots, dtype=np.int64),
        chain_digit=np.empty(n_robots, dtype=np.int64),
        start_proven=np.empty(n_robots, dtype=np.int64),
        rng=np.arange(1, n_robots + 1, dtype=np.uint64) * np.uint64(0x9E3779B97F4A7C15),
        scores=np.empty(width),
        start=np.empty((n_robots + 1, 2), dtype=np.int64),
        verts=np.empty((n_robots + 1, 2), dtype=np.int64),
        scratch=np.empty((n_robots + 1, 2), dtype=np.int64),
    )


# --------------------------------------------------------------------------- the model


@njit(cache=True, inline="always")
def _uniform(plan, i) -> float:
    """A draw in [0, 1) from robot i's xorshift64* generator (Vigna 2016)."""
    x = plan.rng[i]
    x ^= x >> np.uint64(12)
    x ^= x << np.uint64(25)
    x ^= x >> np.uint64(27)
    plan.rng[i] = x
    return ((x * np.uint64(0x2545F4914F6CDD1D)) >> np.uint64(11)) * (1.0 / 2.0**53)


@njit(cache=True)
def model_step(a, i, code, mover, b, p, lay, verts, scratch):
    """(next state code, reward, ends): robot i's model of ``mover`` executing b in ``code`` —
    the entry robot i saw; else, when the mover's modules prove b safe, its displacement (R_goal
    onto the goal cell robot i saw); else a violation."""
    n = lay.n_robots
    row = find_row(a.keys, a.rowmap, i, code * n + mover)
    if row >= 0:
        nxt = a.nxt[i, row, b]
        if nxt == TERMINAL:
            return np.int64(-1), np.float64(a.rew[i, row, b]), True
        if nxt != UNKNOWN:
            return np.int64(a.code[i, nxt]), 0.0, False
        proven = np.int64(a.proven[i, row])
        tip = np.int64(a.tip[i, row])
    else:
        decode_state_into(code, lay, a.disc, verts)
        fails, tries = proof_counts(a, i, mover, p)
        flags = valid_obstacle_flags(verts, mover, lay, scratch)
        proven = proven_moves(fails, tries, a.veto_base, mover, verts, flags, lay, a.disc_index)
        tip = cell_index(verts[n, 0], verts[n, 1], lay)
    moved = displaced_code(a, code, mover, b) if proven >> b & 1 else np.int64(-1)
    if moved < 0:
        return np.int64(-1), np.float64(lay.violation_reward), True
    if tip_reaches_goal(a, i, tip, mover, b, lay):
        return np.int64(-1), np.float64(lay.goal_reward), True
    return moved, 0.0, False


# --------------------------------------------------------------------------- values


@njit(cache=True)
def slip_mix(values, n, p_slip):
    """W(b) → Q_J(c) in place: the slip model's expectation applied along each robot's digit,
    Q(c) = (1 − p̂) W(c) + p̂/5 Σ_b W(c with that digit b)."""
    keep, share = 1.0 - p_slip, p_slip / N_ACTIONS
    stride = 1
    for _ in range(n):
        block = stride * N_ACTIONS
        for high in range(0, values.shape[0], block):
            for base in range(high, high + stride):
                total = 0.0
                for b in range(N_ACTIONS):
                    total += values[base + b * stride]
                total *= share
                for b in range(N_ACTIONS):
                    values[base + b * stride] = keep * values[base + b * stride] + total
        stride = block


@njit(cache=True)
def node_of(a, plan, i, code, p, p_slip, lay) -> int:
    """Robot i's planner node of ``code``; a new one starts at V^e of its row (else 0)."""
    node, inserted = find_or_insert(plan.keys, plan.rowmap, plan.size, i, code)
    if inserted:
        row = find_row(a.keys, a.rowmap, i, code * lay.n_robots)
        plan.code[i, node] = code
        plan.value[i, node] = node_values(a, i, row, p, p_slip, lay)[0] if row >= 0 else 0.0
        plan.place[i, node] = -1
    return node


@njit(cache=True)
def _collision_proven(a, plan, i, p, lay):
    """Each mover's actions that its collision module proves safe in ``plan.start``."""
    for k in range(lay.n_robots):
        fails, tries = proof_counts(a, i, k, p)
        key = a.veto_base[COLLISION_MODULE] + valid_obstacle_flags(plan.start, k, lay, plan.scratch)
        proven = 1 << NONE
        for b in range(N_ACTIONS - 1):
            if tries[k, key, b] > fails[k, key, b]:
                proven |= 1 << b
        plan.start_proven[k] = proven


@njit(cache=True)
def expand(a, plan, i, node, p, p_slip, lay) -> bool:
    """Fill the node's chains — for each executed joint action b, the node it runs to (or −1)
    and its return — depth first over the N moves; a chain that ends at move k fills every b
    with its first k digits. False when the store or the hash has no room."""
    n = lay.n_robots
    width = plan.scores.shape[0]
    place = plan.places_used[i]
    if place >= plan.successor.shape[1] or plan.size[i] + width > plan.value.shape[1]:
        return False
    plan.places_used[i] = place + 1
    plan.place[i, node] = place
    decode_state_into(plan.code[i, node], lay, a.disc, plan.start)
    _collision_proven(a, plan, i, p, lay)
    codes, digits = plan.chain_code, plan.chain_digit
    codes[0], digits[0] = plan.code[i, node], 0
    # base: the joint index of the digits before ``level``; int64, not literals: numba would
    # first compile model_step for a literal mover 0
    level, base, scale = np.int64(0), np.int64(0), np.int64(1)
    while level >= 0:
        b = digits[level]
        if b == N_ACTIONS:  # every action of this move done: back to the previous one
            level -= 1
            if level >= 0:
                scale //= N_ACTIONS
                base -= digits[level] * scale
                digits[level] += 1
            continue
        index = base + b * scale
        if plan.start_proven[level] >> b & 1:
            nxt, reward, ends = model_step(
                a, i, codes[level], level, b, p, lay, plan.verts, plan.scratch
            )
        else:
            nxt, reward, ends = np.int64(-1), np.float64(lay.violation_reward), True
        if ends or level == n - 1:
            target = -1 if ends else node_of(a, plan, i, nxt, p, p_slip, lay)
            ret = reward * p.joint_gamma**level
            for j in range(index, width, scale * N_ACTIONS):  # every b with these digits
                plan.successor[i, place, j] = target
                plan.chain_return[i, place, j] = ret
            digits[level] += 1
        else:
            base = index
            scale *= N_ACTIONS
            level += 1
            codes[level], digits[level] = nxt, 0
    return True


@njit(cache=True)
def backup(a, plan, i, node, p, p_slip, lay) -> bool:
    """V_J(node) = max_c Q_J(node, c), expanding the node first; ``plan.scores`` then holds
    Q_J. False when it cannot be expanded (its V_J stays where it started)."""
    if plan.place[i, node] < 0 and not expand(a, plan, i, node, p, p_slip, lay):
        return False
    place = plan.place[i, node]
    scores = plan.scores
    gamma_n = p.joint_gamma**lay.n_robots
    for j in range(scores.shape[0]):
        target = plan.successor[i, place, j]
        scores[j] = plan.chain_return[i, place, j]
        if target >= 0:
            scores[j] += gamma_n * plan.value[i, target]
    slip_mix(scores, lay.n_robots, p_slip)
    best = np.argmax(scores)
    plan.command[i, node] = best
    plan.value[i, node] = scores[best]
    return True


# --------------------------------------------------------------------------- acting


@njit(cache=True)
def trial(a, plan, i, root, p, p_slip, lay):
    """One RTDP trial from ``root``: at each node the command of highest Q_J at its last
    backup (a node is backed up when first expanded), each robot's digit executed as a uniform
    action with probability p̂ (robot i's generator), until the chain ends the episode, a node
    cannot be expanded or :data:`TRIAL_STEPS`; then the path is backed up, last node first."""
    n = lay.n_robots
    node, steps = root, 0
    while steps < TRIAL_STEPS:
        if plan.place[i, node] < 0 and not backup(a, plan, i, node, p, p_slip, lay):
            break
        plan.path[steps] = node
        steps += 1
        command = plan.command[i, node]
        executed, scale = 0, 1
        for _ in range(n):
            b = command // scale % N_ACTIONS
            if _uniform(plan, i) < p_slip:
                b = min(int(_uniform(plan, i) * N_ACTIONS), N_ACTIONS - 1)
            executed += b * scale
            scale *= N_ACTIONS
        node = plan.successor[i, plan.place[i, node], executed]
        if node < 0:
            break
    for k in range(steps - 1, -1, -1):
        backup(a, plan, i, plan.path[k], p, p_slip, lay)


@njit(cache=True)
def planned_action(a, plan, i, code, prefix, allowed, p, p_slip, lay) -> int:
    """Robot i's command at the joint step's state ``code``, after ``p.joint_trials`` trials
    from it: its digit of the command of highest Q_J among those that start with its
    predecessors' commands (``prefix[:i]``) and give it an ``allowed`` action (ties to the
    lowest joint index); −1 when the state cannot be expanded (or is new to a full hash)."""
    if plan.size[i] == plan.value.shape[1] and find_row(plan.keys, plan.rowmap, i, code) < 0:
        return -1
    root = node_of(a, plan, i, code, p, p_slip, lay)
    for _ in range(p.joint_trials):
        trial(a, plan, i, root, p, p_slip, lay)
    if not backup(a, plan, i, root, p, p_slip, lay):
        return -1
    scores = plan.scores
    low, scale = 0, 1
    for k in range(i):
        low += prefix[k] * scale
        scale *= N_ACTIONS
    best, most = -1, -np.inf
    for c in range(low, scores.shape[0], scale):  # every command with that prefix
        if allowed >> ((c // scale) % N_ACTIONS) & 1 and scores[c] > most:
            best, most = c, scores[c]
    return -1 if best < 0 else (best // scale) % N_ACTIONS
