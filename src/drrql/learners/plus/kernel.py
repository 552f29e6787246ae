"""The compiled loop of drrql-plus (docs/spec.md §6): D-RR-QL's robots, each with a learned model.

**What a robot knows** is what D-RR-QL's robots know: the shared state after every local move,
its own commanded action, and the broadcast rewards with their UTS signals. From the shared
states before and after a move it reads which of the five actions the mover *executed* (the
mover's cell changed by that action's displacement), so each robot i builds, on its own, a model
of the whole round-robin game: a node is (state, turn j), and executing b there leads to

    next(node, b) = (s', j + 1)  with reward r   — or ends the episode (goal or UTS) with r.

Given the executed action the rules are deterministic, so one observation fixes an entry. The
only noise is the actuator's: robot i estimates from its own moves how often an executed action
is a uniformly random one, p̂ = 5/4 · (own moves executed other than commanded) / (own moves),
and assumes its teammates' actuators alike [ours]. It also models each teammate's MSAV vetoes,
by feeding the teammate's observed failures to a copy of the same modules (the robots run the
same algorithm). Robot i keeps its own table, model, counts and vetoes: it never reads another
robot's table and sends no message while learning.

**Values** (:mod:`.values`). With γ_p the planning discount per local move and C(node) the mover's safe actions
(its own vetoes at robot i's own nodes, the modelled ones at a teammate's):

    Q(node, b)  = r + γ_p V(next)     (r alone at a terminal entry)
    V(node)     = (1 − p̂) max_{c∈C} Q(node, c) + p̂ · mean_b Q(node, b)

computed for two heads that differ only in what an action never seen executed is worth:

* Q^e (the task's value, the greedy policy's): 0 when the mover's modules prove the move safe,
  else the violation reward (:func:`.values.task_value`; 0 in V's choice term);
* Q^x (exploration): before any goal was seen, 1 when it is the tip robot's move and the cell
  its own displacement for that command predicts is one no robot has seen the tip on, else U
  (``optimism``, small): the robots sweep the tip over new cells on purpose. Once a goal reward
  was seen (its tip cell is then known to every robot, through the reward), an admissible bound
  of what the move could still earn: R_goal · γ_p^h, h the fewest local moves in which the tip,
  one cell per own turn, could reach that cell — optimism that only an improvement can pay, so
  exploration ends by itself at the best path the model allows. Terminal entries earn 0 before
  and r after. In the slip term an entry never seen counts as the best choice, except (with
  ``fear_slips``, after the goal) one the mover's modules do not prove safe: the violation
  reward, so that exploring seeks routes a slip does not break.

**Backups** (:mod:`.values`). Every observed move backs up the entry it revealed; a node whose value moved queues
its predecessors with priority γ_p |ΔV|; between its turns each robot sweeps the ``budget``
highest-priority nodes (prioritized sweeping, Moore & Atkeson 1993) or replays ``budget`` random
entries (Dyna-Q, Sutton 1990). When a tip cell is first seen, the nodes whose untried tip move
aimed at it lose their bonus and their predecessors are queued; when the goal is first seen,
every known entry's Q^x starts at its admissible bound (optimistic initial values) and the sweeps
lower it to what the model allows.

**Acting** (``DIRECTED``): at its own node, the argmax over A^e of Q^e + Q^x before a goal was
seen and of Q^x after, ties at random; with ``on_policy_noise``, of Q^e after once the robot
saw its own action slip (the slips explore, and the nodes visited are the greedy policy's own). The greedy policy (evaluations) is the argmax over A^e of
Q^e, ties to the lowest action. ``SOFTMAX`` and ``EPSILON`` (the paper's schedules on Q^e) are
kept for the ablations.

**Inferred entries** (``infer_safe``): each MSAV module's key decides its classes, so an
action whose every veto pair the mover's modules have seen succeed breaks nothing, and its
entry is filled without executing it: the mover's cell moves by the action's displacement, to a
node the robot has a row for (or onto the goal cell it saw). With ``imagine``, once the robot
has seen the goal and its own action slip, such a move from a node a real move reached creates
the row of the node it leads to (imagined), and so on for ``imagine_depth`` proven moves, so
that the sweeps value the routes a few moves off the real ones, where slips push the hose.

**Vetoes**: MSAV's modules fed by the robot's own moves, a failure blamed on the action it saw
itself execute (``veto_executed``; else on the command, with the confidence rule of
:mod:`drrql.vetoes`: the first failure vetoes until the robot has seen its action slip, a Wilson
bound decides afterwards). The collision module's key, the obstacle flags, is known only where
the robot sensed them (``sensed_flags``: :func:`known_flags`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ...constants import ACTION_DELTAS, GOAL, N_ACTIONS, OK
from ...explore import EPSILON_GREEDY, SOFTMAX, integer_refcounted, schedule, select_refcounted
from ...rules import (
    copy_vertices,
    decode_state_into,
    encode_state,
    reward_of,
    slip_refcounted,
    valid_local_move_into,
    valid_obstacle_flags,
)
from ...tables import find_or_insert, find_row
from ...vetoes import allowed_actions, module_keys, record
from ..base import FIRST_TRAIN_GOAL, LOCAL_MOVES, TRAIN_GOALS, mark_tip
from ..round_robin.kernel import REPLICATED, UTS_CODE
from .arrays import (
    ALL_ACTIONS,
    DIRECTED,
    EDGES_PER_MOVE,
    PLAN_DYNA,
    PLAN_NONE,
    PLAN_PRIORITIZED,
    TERMINAL,
    UNKNOWN,
    UNSENSED,
    PlusArrays,
    PlusParams,
    row_headroom,
)
from .values import (
    optimistic_start,
    plan,
    push_predecessors,
    refresh_row,
    slip_estimate,
    tip_reaches_goal,
    untried_value,
)

# --------------------------------------------------------------------------- observing


@njit(cache=True, inline="always")
def known_flags(verts, mover, i, sensed, p, lay, scratch) -> int:
    """The mover's obstacle flags in ``verts`` as robot i knows them: its own sensor's when the
    mover is i and ``sensed`` (a real state it is in); else :data:`UNSENSED` — or, without
    ``sensed_flags``, the rules' flag function of the state (an oracle, for comparison)."""
    if (sensed and mover == i) or not p.sensed_flags:
        return valid_obstacle_flags(verts, mover, lay, scratch)
    return UNSENSED


@njit(cache=True)
def node_row(a, i, verts, code, turn, p, lay, disc_index, scratch, real):
    """Robot i's row of the node (state, turn), marked ``real`` when a real move reached it; a
    new row gets the mover's flags as robot i knows them (:func:`known_flags`; its own are
    sensed when a real move first brings it to its node), the tip cell and (through
    :func:`see_safe`) the mover's safe set."""
    n = lay.n_robots
    row, inserted = find_or_insert(a.keys, a.rowmap, a.size, i, code * n + turn)
    if real:
        a.real[i, row] = 1
        if not inserted and a.flags[i, row] == UNSENSED and turn == i:
            a.flags[i, row] = known_flags(verts, turn, i, True, p, lay, scratch)
    if inserted:
        a.code[i, row] = code
        a.turn[i, row] = turn
        a.flags[i, row] = known_flags(verts, turn, i, real, p, lay, scratch)
        tip = verts.shape[0] - 1
        cell = (verts[tip, 0] + lay.half_width) * (2 * lay.half_height + 1) + (
            verts[tip, 1] + lay.half_height
        )
        a.tip[i, row] = cell
        a.tip_next[i, row] = a.tip_head[i, cell]
        a.tip_head[i, cell] = row
        a.safe[i, row] = ALL_ACTIONS  # until robot i sees the node (see_safe)
    return row


@njit(cache=True)
def see_safe(a, i, row, verts, p, lay, disc_index):
    """:func:`set_safe`, then the entries the modules prove (:func:`infer_row`)."""
    set_safe(a, i, row, verts, p, lay, disc_index)
    infer_row(a, i, row, p, lay, disc_index)


@njit(cache=True)
def set_safe(a, i, row, verts, p, lay, disc_index):
    """Robot i's view of the mover's safe set at the node — its own vetoes at its own node, its
    model of the teammate's elsewhere — and of the actions those modules have seen succeed in
    every pair they would touch (``proven``)."""
    turn = np.int64(a.turn[i, row])  # int64 throughout: one specialization of the callees
    fails = a.veto_fails if turn == i else a.team_fails[i]
    tries = a.veto_tries if turn == i else a.team_tries[i]
    if not p.vetoes:
        a.safe[i, row] = ALL_ACTIONS
    else:
        a.safe[i, row] = allowed_actions(
            fails, tries, a.veto_base, turn, verts, np.int64(a.flags[i, row]), lay, disc_index,
            p.veto_threshold, p.veto_z, a.veto_noisy[i],
        )  # fmt: skip
    proof_fails, proof_tries = proof_counts(a, i, turn, p)
    a.proven[i, row] = proven_moves(
        proof_fails, proof_tries, a.veto_base, turn, verts, np.int64(a.flags[i, row]), lay,
        disc_index,
    )  # fmt: skip


@njit(cache=True, inline="always")
def proof_counts(a, i, mover, p):
    """The veto counts that robot i's proofs of the mover's safety read: counts charged to the
    executed action, the only ones that prove anything under slip — its own vetoes' when they
    blame the executed action (``veto_executed``), else the copy it keeps for the proofs in
    its model of the teammates' counts (its own slot, ``team_*[i, i]``); for a teammate, that
    model."""
    if mover == i and p.veto_executed:
        return a.veto_fails, a.veto_tries
    return a.team_fails[i], a.team_tries[i]


@njit(cache=True, inline="always")
def proven_moves(fails, tries, base, mover, verts, flags, lay, disc_index) -> int:
    """The actions whose every veto pair the mover's modules (``fails``, ``tries``) have seen
    succeed in ``verts``; ``none`` always. A module whose key is unknown (flags not sensed)
    proves nothing."""
    keys = module_keys(verts, mover, flags, lay, disc_index, base)
    proven = 1 << (N_ACTIONS - 1)
    for b in range(N_ACTIONS - 1):
        ok = True
        for m in range(len(keys)):
            if keys[m] < 0 or tries[mover, keys[m], b] <= fails[mover, keys[m], b]:
                ok = False
        if ok:
            proven |= 1 << b
    return proven


@njit(cache=True, inline="always")
def executed_of(verts, new, mover) -> int:
    """The action whose displacement took the mover from ``verts`` to ``new``."""
    v = mover + 1
    dx, dy = new[v, 0] - verts[v, 0], new[v, 1] - verts[v, 1]
    for b in range(N_ACTIONS):
        if ACTION_DELTAS[b, 0] == dx and ACTION_DELTAS[b, 1] == dy:
            return b
    return N_ACTIONS - 1


@njit(cache=True, inline="always")
def set_entry(a, i, row, b, nxt_row, reward):
    """Fix robot i's entry (row, b): it leads to ``nxt_row`` (or TERMINAL) with ``reward``."""
    a.nxt[i, row, b] = nxt_row
    a.rew[i, row, b] = reward
    if nxt_row >= 0:  # a new way into nxt_row: remember the predecessor for the sweeps
        edge = a.edge_count[i]
        a.edge_count[i] = edge + 1
        a.edge_row[i, edge] = row
        a.edge_next[i, edge] = a.pred_head[i, nxt_row]
        a.pred_head[i, nxt_row] = edge


@njit(cache=True, inline="always")
def displaced_code(a, code, mover, b) -> int:
    """The state code after ``mover`` executes b and breaks nothing: its offset from its
    predecessor moves by b's displacement, its successor's by the opposite (−1 when an offset
    leaves the disc)."""
    d = a.disc.shape[0]
    r = (a.disc_index.shape[0] - 1) // 2
    scale = np.int64(1)
    for _ in range(mover):
        scale *= d
    dx, dy = ACTION_DELTAS[b, 0], ACTION_DELTAS[b, 1]
    k = (code // scale) % d
    x, y = a.disc[k, 0] + dx, a.disc[k, 1] + dy
    if abs(x) > r or abs(y) > r or a.disc_index[x + r, y + r] < 0:
        return -1
    out = code + (a.disc_index[x + r, y + r] - k) * scale
    if mover + 1 < a.slips.shape[0]:
        k2 = (code // (scale * d)) % d
        x, y = a.disc[k2, 0] - dx, a.disc[k2, 1] - dy
        if abs(x) > r or abs(y) > r or a.disc_index[x + r, y + r] < 0:
            return -1
        out += (a.disc_index[x + r, y + r] - k2) * scale * d
    return out


#: What :func:`infer_entry` did: filled the entry, or could have but robot i has no row for the
#: node the move leads to.
FILLED, NO_ROW = 1, 2


#: :func:`proven_successor` of a proven move to a node robot i has no row for.
NO_ROW_NODE = -3


@njit(cache=True, inline="always")
def proven_successor(a, i, row, b, lay):
    """Where robot i's entry (row, b) leads when the mover's veto modules (robot i's own at its
    own node, its model of the teammate's elsewhere) have seen every pair the move touches
    succeed: each module's key decides its classes, so the move breaks nothing, and the mover's
    cell moves by b's displacement. (TERMINAL, R_goal) when the tip lands on the cell where robot
    i saw the goal reward, (the displaced node's row, 0) when robot i has one, (NO_ROW_NODE, 0)
    when it has not, (UNKNOWN, 0) when the move is not proven or its displacement leaves the
    disc."""
    if not (a.proven[i, row] >> b & 1):
        return UNKNOWN, 0.0
    n = lay.n_robots
    turn = a.turn[i, row]
    code = displaced_code(a, a.code[i, row], turn, b)
    if code < 0:
        return UNKNOWN, 0.0
    if tip_reaches_goal(a, i, np.int64(a.tip[i, row]), np.int64(turn), b, lay):
        return TERMINAL, lay.goal_reward
    nxt_row = find_row(a.keys, a.rowmap, i, code * n + (turn + 1) % n)
    return (nxt_row, 0.0) if nxt_row >= 0 else (NO_ROW_NODE, 0.0)


@njit(cache=True)
def infer_entry(a, i, row, b, lay, disc_index) -> int:
    """Fill robot i's unknown entry (row, b) with its :func:`proven_successor`. Returns
    :data:`FILLED`, :data:`NO_ROW` (no row for the displaced node) or 0."""
    if a.nxt[i, row, b] != UNKNOWN:
        return 0
    target, reward = proven_successor(a, i, row, b, lay)
    if target == UNKNOWN:
        return 0
    if target == NO_ROW_NODE:
        return NO_ROW
    set_entry(a, i, row, b, target, reward)
    return FILLED


@njit(cache=True, inline="always")
def imagining(a, i) -> bool:
    """Whether robot i imagines rows: once it has seen the goal and its own action slip. Slips
    push the hose off the routes real moves took, and the greedy policy needs values there;
    without noise it stays on them, and before the goal imagined rows only dilute the sweep."""
    return a.goal_cell[i] >= 0 and a.veto_noisy[i]


@njit(cache=True)
def imagine_leaf(a, i, code, turn, p, lay, disc_index):
    """Create robot i's row of a node no real move reached (``imagine``): its safe set from the
    decoded state (its flags unknown: :func:`known_flags`), its entries the modules prove, backed
    up. It imagines no further."""
    verts, scratch = a.scratch[0], a.scratch[1]
    decode_state_into(code, lay, a.disc, verts)
    row = node_row(a, i, verts, code, turn, p, lay, disc_index, scratch, IMAGINED)
    set_safe(a, i, row, verts, p, lay, disc_index)
    for b in range(N_ACTIONS):
        infer_entry(a, i, row, b, lay, disc_index)
    refresh_row(a, i, row, p, slip_estimate(a, i), lay)
    return row


@njit(cache=True)
def imagine_row(a, i, code, turn, depth, p, lay, disc_index):
    """:func:`imagine_leaf`; with ``depth`` > 1, also, for each of its proven moves to a node
    without a row, that node's rows to ``depth`` − 1 (``imagine_depth`` proven moves in all)."""
    row = imagine_leaf(a, i, code, turn, p, lay, disc_index)
    if depth < 2:
        return
    filled = False
    for b in range(N_ACTIONS):
        if infer_entry(a, i, row, b, lay, disc_index) == NO_ROW:
            nxt = displaced_code(a, a.code[i, row], a.turn[i, row], b)
            imagine_row(
                a, i, nxt, (a.turn[i, row] + 1) % lay.n_robots, depth - 1, p, lay, disc_index
            )
            filled |= infer_entry(a, i, row, b, lay, disc_index) == FILLED
    if filled:
        refresh_row(a, i, row, p, slip_estimate(a, i), lay)


@njit(cache=True)
def infer_row(a, i, row, p, lay, disc_index):
    """:func:`infer_entry` for each action of a row; backs the row up when one was filled. With
    ``imagine`` (see :func:`imagining`), at a real node, a proven move to a node without a row
    creates that row (:func:`imagine_row`) and leads to it."""
    if not p.infer_safe:
        return
    filled = False
    for b in range(N_ACTIONS):
        result = infer_entry(a, i, row, b, lay, disc_index)
        if result == NO_ROW and p.imagine and imagining(a, i) and a.real[i, row]:
            turn = a.turn[i, row]
            code = displaced_code(a, a.code[i, row], turn, b)
            imagine_row(a, i, code, (turn + 1) % lay.n_robots, p.imagine_depth, p, lay, disc_index)
            result = infer_entry(a, i, row, b, lay, disc_index)
        filled |= result == FILLED
    if filled:
        refresh_row(a, i, row, p, slip_estimate(a, i), lay)


#: ``real`` of :func:`node_row`, as numpy bools: numba compiles a callee once per literal.
REAL, IMAGINED = np.bool_(True), np.bool_(False)

#: The opposite of each action (its displacement reversed).
OPPOSITE = np.array([2, 3, 0, 1, 4], dtype=np.int64)


@njit(cache=True)
def infer_into(a, i, row, p, lay, disc_index):
    """A row robot i just created: fill its predecessors' entries that lead into it (the node
    the previous mover left by each displacement, when robot i has a row for it)."""
    if not p.infer_safe:
        return
    n = lay.n_robots
    mover = (a.turn[i, row] + n - 1) % n
    for b in range(N_ACTIONS):
        code = displaced_code(a, a.code[i, row], mover, OPPOSITE[b])
        if code < 0:
            continue
        pred = find_row(a.keys, a.rowmap, i, code * n + mover)
        if pred >= 0 and infer_entry(a, i, pred, b, lay, disc_index) == FILLED:
            refresh_row(a, i, pred, p, slip_estimate(a, i), lay)


@njit(cache=True)
def observe_move(a, i, row, b, nxt_row, reward, p, lay):
    """Robot i saw executing b at ``row`` lead to ``nxt_row`` (or TERMINAL) with ``reward``."""
    if a.nxt[i, row, b] == UNKNOWN:
        set_entry(a, i, row, b, nxt_row, reward)
    refresh_row(a, i, row, p, slip_estimate(a, i), lay)


@njit(cache=True)
def see_tip(a, i, verts, lay, p):
    """Robot i counts the tip cell of a state it saw. A cell seen for the first time stops being
    a target: the nodes whose untried tip move aimed at it (tip on a neighbouring cell) have
    their predecessors queued."""
    tip = verts.shape[0] - 1
    x, y = verts[tip, 0], verts[tip, 1]
    height = 2 * lay.half_height + 1
    cell = (x + lay.half_width) * height + y + lay.half_height
    a.tip_count[i, cell] += 1
    if a.tip_count[i, cell] != 1 or a.goal_cell[i] >= 0:
        return
    for d in range(N_ACTIONS - 1):
        nx, ny = x - ACTION_DELTAS[d, 0], y - ACTION_DELTAS[d, 1]
        if abs(nx) <= lay.half_width and abs(ny) <= lay.half_height:
            row = a.tip_head[i, (nx + lay.half_width) * height + ny + lay.half_height]
            while row >= 0:
                if a.turn[i, row] == lay.n_robots - 1:
                    push_predecessors(a, i, np.int64(row), 1.0, p)
                row = a.tip_next[i, row]


# --------------------------------------------------------------------------- acting


@njit(cache=True, inline="always")
def _directed_value(a, i, row, b, p, lay) -> float:
    e = a.q[i, row, b] if a.nxt[i, row, b] != UNKNOWN else 0.0
    if a.goal_cell[i] >= 0 and (
        not p.optimism_after_goal or (p.on_policy_noise and a.veto_noisy[i])
    ):
        # exploiting: the greedy value; under noise the slips explore on their own, and the
        # nodes visited are the greedy policy's own (its recoveries from a slip included)
        return e
    x = a.qx[i, row, b] if a.nxt[i, row, b] != UNKNOWN else untried_value(a, i, row, b, p, lay)
    if a.goal_cell[i] >= 0:
        return x  # the optimistic task value
    return e + x


@njit(cache=True)
def directed_action(a, i, row, allowed, p, lay, rng) -> int:
    """The argmax over allowed actions of the behaviour value (module docstring), ties at random."""
    best, count = -np.inf, np.int64(0)  # int64: one specialization of integer_refcounted
    for b in range(N_ACTIONS):
        if allowed >> b & 1:
            v = _directed_value(a, i, row, b, p, lay)
            if v > best:
                best, count = v, np.int64(1)
            elif v == best:
                count += 1
    pick = integer_refcounted(rng, count)
    for b in range(N_ACTIONS):
        if allowed >> b & 1 and _directed_value(a, i, row, b, p, lay) == best:
            if pick == 0:
                return b
            pick -= 1
    return N_ACTIONS - 1


# --------------------------------------------------------------------------- training


# One robot's steps of a local move, in the order the loop below (and a robot process of
# drrql.distributed) performs them; each touches only robot i's part of ``a``. Compiled without
# reference counting, as the loop (see :func:`train_episodes`).


@njit(cache=True, _nrt=False)
def enter_node(a, i, verts, code, turn, p, lay, disc_index, scratch) -> int:
    """Robot i's row of the node a real move reached (a new row: the entries that lead into it)."""
    before = a.size[i]
    row = node_row(a, i, verts, code, turn, p, lay, disc_index, scratch, REAL)
    if a.size[i] > before:
        infer_into(a, i, row, p, lay, disc_index)
    return row


@njit(cache=True, _nrt=False, inline="always")
def see_node(a, i, verts, code, turn, p, lay, disc_index, scratch) -> int:
    """Robot i at the node of the coming move: its row, and its view of the mover's safe set."""
    row = enter_node(a, i, verts, code, turn, p, lay, disc_index, scratch)
    see_safe(a, i, row, verts, p, lay, disc_index)
    return row


@njit(cache=True, _nrt=False, inline="always")
def mover_acts(a, i, row, p, lay, temperature, rng, touched, t):
    """Robot i's turn at its row: its sweeps, its choice and the slip; returns (commanded,
    executed). ``touched[t]`` gets the row on its first visit this episode (DIRECTED)."""
    allowed = np.int64(a.safe[i, row])  # int64 throughout: one specialization of the callees
    plan(a, i, p, rng, lay)  # between its turns: just before acting
    refresh_row(a, i, row, p, slip_estimate(a, i), lay)
    if p.exploration == DIRECTED:
        # back at a node in the same episode: what it did here before brought it back, so it
        # does something else (while anything else is safe) — no loop outlives an episode
        fresh = allowed & ~a.taken[i, row]
        commanded = directed_action(a, i, row, fresh if fresh else allowed, p, lay, rng)
        if a.taken[i, row] == 0:
            touched[t] = row
        a.taken[i, row] |= 1 << commanded
    else:
        commanded = select_refcounted(
            a.q[i, row], allowed, p.exploration, temperature, rng, p.lowest_ties
        )
    return commanded, slip_refcounted(commanded, lay, rng)


@njit(cache=True, _nrt=False, inline="always")
def learn_move(a, i, mover, row, commanded, verts, new, bits, p, lay, disc_index) -> int:
    """Robot i reads the executed action off the move from ``verts`` to ``new`` and feeds its
    vetoes: its own and its slip counts when it moved (``commanded`` is then its command), else
    its model of the mover's. Returns the executed action."""
    executed = executed_of(verts, new, mover)
    if i == mover:
        a.own_exec[i, commanded, executed] += 1
        a.slips[i, 0] += 1
        if executed != commanded:
            a.slips[i, 1] += 1
            a.veto_noisy[i] = True
        if p.vetoes:
            blamed = executed if p.veto_executed else commanded
            record(
                a.veto_fails, a.veto_tries, a.veto_base, i, verts, a.flags[i, row], lay,
                disc_index, blamed, bits,
            )  # fmt: skip
            if not p.veto_executed:  # the proofs' copy, charged to the executed action
                record(
                    a.team_fails[i], a.team_tries[i], a.veto_base, i, verts, a.flags[i, row],
                    lay, disc_index, executed, bits,
                )  # fmt: skip
    elif p.vetoes:
        record(
            a.team_fails[i], a.team_tries[i], a.veto_base, mover, verts, a.flags[i, row], lay,
            disc_index, executed, bits,
        )  # fmt: skip
    return executed


@njit(cache=True, _nrt=False, inline="always")
def see_move(
    a, i, row, executed, new, next_code, mover, outcome, reward, p, lay, disc_index, scratch
):
    """Robot i's model learns the move: the entry it revealed, and the goal cell on the first
    goal reward (optimistic values start there)."""
    nxt_row = TERMINAL
    if outcome == OK:
        turn = (mover + 1) % lay.n_robots
        nxt_row = enter_node(a, i, new, next_code, turn, p, lay, disc_index, scratch)
    observe_move(a, i, row, executed, nxt_row, reward, p, lay)
    if outcome == GOAL and a.goal_cell[i] < 0:  # the goal, seen for the first time
        tip = new.shape[0] - 1
        a.goal_cell[i] = (new[tip, 0] + lay.half_width) * (2 * lay.half_height + 1) + (
            new[tip, 1] + lay.half_height
        )
        optimistic_start(a, i, p, lay)


@njit(cache=True, _nrt=False, inline="always")
def forget_visits(a, i, touched):
    """The episode is over: robot i forgets which actions it took where (``touched``)."""
    n = a.size.shape[0]
    for t in range(i, touched.shape[0], n):
        if touched[t] >= 0:
            a.taken[i, touched[t]] = 0
            touched[t] = -1


@njit(cache=True, _nrt=False, inline="always")
def train_episode(lay, disc_index, start, p, episode, rng, a, buffers):
    """One training episode of drrql-plus (see the module docstring): every robot's steps in
    turn, the environment's move and its record (tip cells, counters)."""
    verts, new, scratch, touched, rows = buffers
    n = lay.n_robots
    temperature = schedule(p.temp0, p.temp_min, episode, p.n_episodes)
    copy_vertices(start, verts)
    code = encode_state(verts, lay, disc_index)
    mark_tip(verts, lay, a.tip_seen, a.counters)
    for i in range(n):
        see_tip(a, i, verts, lay, p)
    for t in range(lay.max_cycles * n):
        mover = t % n
        for i in range(n):
            rows[i] = see_node(a, i, verts, code, mover, p, lay, disc_index, scratch)
        commanded, action = mover_acts(a, mover, rows[mover], p, lay, temperature, rng, touched, t)
        outcome, bits = valid_local_move_into(verts, mover, action, lay, new)
        reward = reward_of(outcome, bits, lay)
        a.counters[LOCAL_MOVES] += 1
        next_code = UTS_CODE if bits else encode_state(new, lay, disc_index)
        for i in range(n):  # every robot sees the move
            executed = learn_move(
                a, i, mover, rows[i], commanded, verts, new, bits, p, lay, disc_index
            )
            see_move(
                a,
                i,
                rows[i],
                executed,
                new,
                next_code,
                mover,
                outcome,
                reward,
                p,
                lay,
                disc_index,
                scratch,
            )
        if outcome != OK:
            if outcome == GOAL:
                a.counters[TRAIN_GOALS] += 1
                if a.counters[FIRST_TRAIN_GOAL] < 0:
                    a.counters[FIRST_TRAIN_GOAL] = episode
                mark_tip(new, lay, a.tip_seen, a.counters)
            break
        copy_vertices(new, verts)
        code = next_code
        mark_tip(verts, lay, a.tip_seen, a.counters)
        for i in range(n):
            see_tip(a, i, verts, lay, p)
    for i in range(n):
        forget_visits(a, i, touched)


def new_buffers(start: np.ndarray, max_cycles: int) -> tuple[np.ndarray, ...]:
    """Scratch arrays of :func:`train_episodes`: three vertex arrays shaped like ``start``, the
    rows an episode visited (−1 between episodes) and each robot's row of the current node."""
    n = start.shape[0] - 1
    touched = np.full(max_cycles * n, -1, dtype=np.int64)
    rows = np.empty(n, dtype=np.int64)
    return np.empty_like(start), np.empty_like(start), np.empty_like(start), touched, rows


@njit(cache=True, _nrt=False)
def train_episodes(lay, disc_index, start, p, first_episode, last_episode, rng, a, buffers):
    """Train episodes first_episode … last_episode − 1; returns the next episode to run (early
    when the tables may not hold another episode's rows or edges: grow and call again).
    ``buffers``: :func:`new_buffers`.

    Compiled without numba's reference counting (``_nrt=False``: it allocates nothing): each
    read of an array of ``a`` would otherwise cost two atomic operations — most of a move's time
    (measured on 300 episodes at slip 0.1, when ``a`` was a tuple: 324 → 44 µs per move).
    """
    headroom = row_headroom(lay.max_cycles, lay.n_robots, lay.slip, p.imagine, p.imagine_depth)
    edge_headroom = EDGES_PER_MOVE * headroom
    row_capacity = min(a.q.shape[1], a.keys.shape[1] // 2)
    edge_capacity = a.edge_row.shape[1]
    for episode in range(first_episode, last_episode):
        for i in range(a.size.shape[0]):
            if (
                a.size[i] + headroom > row_capacity
                or a.edge_count[i] + edge_headroom > edge_capacity
            ):
                return episode
        train_episode(lay, disc_index, start, p, episode, rng, a, buffers)
    return last_episode


__all__ = [
    "DIRECTED",
    "EPSILON_GREEDY",
    "PLAN_DYNA",
    "PLAN_NONE",
    "PLAN_PRIORITIZED",
    "REPLICATED",
    "SOFTMAX",
    "PlusArrays",
    "PlusParams",
    "new_buffers",
    "train_episodes",
]
