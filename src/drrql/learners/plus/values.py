"""drrql-plus's values and backups (docs/spec.md §6.3): the two heads Q^e and Q^x of a robot's
nodes, their backups from the learned model, and the sweeps between turns. See :mod:`.kernel`'s
docstring for the rules these functions implement.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ...constants import ACTION_DELTAS, N_ACTIONS, NONE
from ...explore import integer_refcounted
from .arrays import PLAN_DYNA, PLAN_PRIORITIZED, TERMINAL, UNKNOWN, heap_pop, heap_push


@njit(cache=True, inline="always")
def slip_estimate(a, i) -> float:
    """p̂: how often an executed action is a uniformly random one, from the robot's own moves."""
    moves = a.slips[i, 0]
    if moves == 0:
        return 0.0
    return min(1.0, 1.25 * a.slips[i, 1] / moves)


@njit(cache=True, inline="always")
def cell_xy(cell, lay):
    height = 2 * lay.half_height + 1
    return cell // height - lay.half_width, cell % height - lay.half_height


@njit(cache=True, inline="always")
def cell_index(x, y, lay) -> int:
    """The index of cell (x, y), the inverse of :func:`cell_xy`."""
    return (x + lay.half_width) * (2 * lay.half_height + 1) + y + lay.half_height


@njit(cache=True, inline="always")
def moved_cell(cell, b, lay) -> int:
    """The cell one action b from ``cell``; −1 off the grid (there an index would alias a cell
    of the next or previous column)."""
    x, y = cell_xy(cell, lay)
    x, y = x + ACTION_DELTAS[b, 0], y + ACTION_DELTAS[b, 1]
    if abs(x) > lay.half_width or abs(y) > lay.half_height:
        return -1
    return cell_index(x, y, lay)


@njit(cache=True, inline="always")
def tip_reaches_goal(a, i, tip, mover, b, lay) -> bool:
    """Whether ``mover`` executing b moves the tip from cell ``tip`` onto the goal cell robot i
    saw (only the tip robot moves the tip; ``none`` moves nothing)."""
    if a.goal_cell[i] < 0 or mover != lay.n_robots - 1 or b == NONE:
        return False
    return moved_cell(tip, b, lay) == a.goal_cell[i]


@njit(cache=True, inline="always")
def aimed_cell(a, i, row, b, lay) -> int:
    """The tip cell after the mover executes b at robot i's row: for the tip robot, moved by the
    displacement robot i's own moves showed most often for that command (−1 while robot i never
    commanded it, −2 off the grid); for any other mover, the tip's cell."""
    cell = a.tip[i, row]
    if a.turn[i, row] != lay.n_robots - 1:
        return cell
    most, d = 0, -1  # the executed action seen most often (the lowest among ties)
    for c in range(N_ACTIONS):
        if a.own_exec[i, b, c] > most:
            most, d = a.own_exec[i, b, c], c
    if d < 0:
        return -1
    moved = moved_cell(cell, d, lay)
    return -2 if moved < 0 else moved


@njit(cache=True, inline="always")
def goal_distance(cell, goal, lay) -> int:
    """Manhattan distance between two cells (indices)."""
    x, y = cell_xy(cell, lay)
    gx, gy = cell_xy(goal, lay)
    return abs(x - gx) + abs(y - gy)


@njit(cache=True, inline="always")
def untried_value(a, i, row, b, p, lay) -> float:
    """Q^x of executing b at robot i's row when no robot was ever seen doing it there."""
    goal = a.goal_cell[i]
    aim = aimed_cell(a, i, row, b, lay)
    if goal < 0:  # sweeping: a move aimed at a cell the tip never stood on is worth 1
        bonus = 1.0 if aim >= 0 and a.tip_count[i, aim] == 0 else p.optimism
        return bonus if a.proven[i, row] >> b & 1 else bonus * p.caution
    # an admissible bound: the tip, one cell per own turn, needs d more own moves, the next of
    # which comes (N − 1 − j') mod N + 1 local moves after this one (j' the next turn)
    n = lay.n_robots
    if aim >= 0:
        d = goal_distance(aim, goal, lay)
    else:  # where a tip move never commanded lands is unknown: it may be a cell closer
        d = goal_distance(a.tip[i, row], goal, lay) - (a.turn[i, row] == n - 1)
    if d <= 0:
        return lay.goal_reward
    h = (n - 1 - (a.turn[i, row] + 1) % n) % n + 1 + (d - 1) * n
    return lay.goal_reward * p.plan_gamma**h


@njit(cache=True, inline="always")
def task_value(a, i, row, b, lay) -> float:
    """Q^e of executing b at robot i's row as the greedy policy sees it: the backed-up value of
    an entry seen; of one never seen, 0 when the mover's veto modules prove the move safe (it
    breaks nothing and leads to a node of unknown value), else the violation reward (it may
    fail). The slip terms of :func:`node_values` use it as it is; its choice term counts an
    untried safe move at 0 either way."""
    if a.nxt[i, row, b] != UNKNOWN:
        return a.q[i, row, b]
    return 0.0 if a.proven[i, row] >> b & 1 else lay.violation_reward


@njit(cache=True)
def node_values(a, i, row, p, p_slip, lay):
    """(V^e, V^x) of robot i's row (see the module docstring). In the slip term, an executed
    action counts its :func:`task_value` for Q^e and, never seen at the node, as much as the
    best choice for Q^x (exploring does not fear what it has not seen yet) — except, with
    ``fear_slips`` once a goal was seen, a move the vetoes do not prove safe: it counts the
    violation reward, so the optimism seeks routes a slip does not break."""
    mask = a.safe[i, row]
    fear = p.fear_slips and a.goal_cell[i] >= 0
    best_e, best_x = -np.inf, -np.inf
    sum_e, sum_x, unseen = 0.0, 0.0, 0
    for b in range(N_ACTIONS):
        known = a.nxt[i, row, b] != UNKNOWN
        slip_e = task_value(a, i, row, b, lay)
        # the choice counts an untried safe move as 0 (its node's value unknown): valuing the
        # unproven ones at the violation reward here was measured to slow the first goal
        e = 0.0 if not known and mask >> b & 1 else slip_e
        x = a.qx[i, row, b] if known else untried_value(a, i, row, b, p, lay)
        sum_e += slip_e
        if known:
            sum_x += x
        elif fear and not (a.proven[i, row] >> b & 1):
            sum_x += lay.violation_reward
        else:
            unseen += 1
        if mask >> b & 1:
            best_e = max(best_e, e)
            best_x = max(best_x, x)
    mean = p_slip / N_ACTIONS
    sum_x += unseen * best_x
    return (1.0 - p_slip) * best_e + mean * sum_e, (1.0 - p_slip) * best_x + mean * sum_x


@njit(cache=True, inline="always")
def backup(a, i, row, b, p, p_slip, lay):
    """Q^e and Q^x of executing b at robot i's row, from the entry and its successor's values."""
    nxt = np.int64(a.nxt[i, row, b])  # int64: one specialization of node_values
    if nxt == UNKNOWN:
        return
    r = a.rew[i, row, b]
    r_x = r if a.goal_cell[i] >= 0 else 0.0
    if nxt == TERMINAL:
        a.q[i, row, b] = r
        a.qx[i, row, b] = r_x
        return
    ve, vx = node_values(a, i, nxt, p, p_slip, lay)
    a.q[i, row, b] = r + p.plan_gamma * ve
    a.qx[i, row, b] = r_x + p.plan_gamma * vx


@njit(cache=True, inline="always")
def row_value(a, i, row, p, p_slip, lay) -> float:
    """What a row's predecessors read of it: V^e + V^x."""
    ve, vx = node_values(a, i, row, p, p_slip, lay)
    return ve + vx


@njit(cache=True)
def push_predecessors(a, i, row, change, p):
    """Queue every predecessor of ``row`` with priority γ_p · |change|."""
    priority = p.plan_gamma * abs(change)
    if priority <= p.threshold:
        return
    edge = a.pred_head[i, row]
    while edge >= 0:
        heap_push(a, i, a.edge_row[i, edge], priority)
        edge = a.edge_next[i, edge]


@njit(cache=True)
def refresh_row(a, i, row, p, p_slip, lay):
    """Back up every known entry of a row; queue its predecessors if its value moved."""
    before = row_value(a, i, row, p, p_slip, lay)
    for b in range(N_ACTIONS):
        backup(a, i, row, b, p, p_slip, lay)
    push_predecessors(a, i, row, row_value(a, i, row, p, p_slip, lay) - before, p)


@njit(cache=True)
def plan(a, i, p, rng, lay):
    """Spend robot i's budget of backups between its turns."""
    p_slip = slip_estimate(a, i)
    if p.plan == PLAN_PRIORITIZED:
        for _ in range(p.budget):
            row = heap_pop(a, i)
            if row < 0:
                return
            refresh_row(a, i, row, p, p_slip, lay)
    elif p.plan == PLAN_DYNA:
        rows = a.size[i]
        for _ in range(p.budget if rows > 0 else 0):
            row, b = integer_refcounted(rng, rows), integer_refcounted(rng, np.int64(N_ACTIONS))
            backup(a, i, row, b, p, p_slip, lay)


@njit(cache=True)
def optimistic_start(a, i, p, lay):
    """When robot i first sees the goal, every known entry's Q^x becomes its admissible bound —
    r, plus R_goal · γ_p^h of the node it leads to (h as for an untried move from there) — and
    the predecessors of the rows whose entries reach the goal are queued: the sweeps then lower
    the bounds to what the model allows, where it matters first (optimistic initial values)."""
    n = lay.n_robots
    goal = a.goal_cell[i]
    for row in range(a.size[i]):
        for b in range(N_ACTIONS):
            nxt = a.nxt[i, row, b]
            if nxt == UNKNOWN:
                continue
            r = a.rew[i, row, b]
            if nxt == TERMINAL:
                a.qx[i, row, b] = r
                if r > 0.0:
                    push_predecessors(a, i, row, lay.goal_reward, p)
                continue
            d = goal_distance(a.tip[i, nxt], goal, lay)
            turn = a.turn[i, nxt]
            h = (n - 1 - turn) % n + 1 + (d - 1) * n
            a.qx[i, row, b] = r + lay.goal_reward * p.plan_gamma**h
