"""The compiled GEDS world step (docs/spec.md §4.6): one move of the grid task on the spline hose.

Everything the step needs travels in one :class:`GedsArrays` (built by
:class:`drrql.geds.env.GedsHoseWorld`): the hose's control points and the robots' targets (both
updated in place), the model's quadrature and attachment tables, the read-out tables and the
scalars of the solve. The entry points mirror the grid kernel's (:mod:`drrql.rules`), so that any
learner kernel can run on GEDS by swapping its move:

* :func:`geds_local_move` ``(lay, disc_index, w, verts, robot, action, new) -> (outcome, bits,
  reward)`` — the round-robin move, like ``rules.valid_local_move_into`` followed by
  ``rules.reward_of`` (``verts`` is left alone, the new cells go to ``new``);
* :func:`geds_joint_move` — the joint move, like ``rules.joint_move_into``;
* :func:`geds_flags` — the obstacle flags the learner sees (the grid's, or read off the spline);
* :func:`geds_reset` — back to the start cells and the start equilibrium.

With ``w.physics == GRID_RULES`` the step is the grid's own rules and the hose is not touched
(the parity tests run the GEDS training loop that way against the grid kernel). Otherwise:

* ``out_of_bounds`` and ``collision`` are the grid kernel's bits of the commanded cells;
* the movers' targets go to their new cells; the control points of their pieces are first shifted
  by the move, weighted by a hat function of the Greville abscissae (exact for straight pieces:
  a predictor, so that the Newton solve starts near the answer), then the hose relaxes — the
  quasi-static solve (``STATIC``) or implicit Euler until it rests (``DYNAMIC``);
* ``overstretch``: the largest mean strain of a piece (its length over its rest length, minus one)
  exceeds ``max_strain``, or the new cells have no state code (a segment longer than L);
* ``hose_crossing`` (when the task checks it): a mover's straight path from its attachment point
  to its new cell crosses the *old* centreline away from its own two pieces or comes within the
  hose's radius of it (the grid's "touches a segment"), or the new sampled
  centreline crosses itself (each piece sampled on its own, so a hinge is a sample point) with
  every bulge side of the moved pieces (:func:`physics_bits`: the simplest stand-in for
  self-contact).

A ``none`` move changes nothing and skips the solve.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..constants import (
    ACTION_DELTAS,
    COLLISION_BIT,
    HOSE_CROSSING_BIT,
    NONE,
    OUT_OF_BOUNDS_BIT,
    OVERSTRETCH_BIT,
)
from ..kernel_struct import KernelStruct, KernelStructType, define_kernel_struct
from ..rules import (
    encode_state,
    joint_move_into,
    outcome_of,
    reward_of,
    valid_local_move_into,
    valid_obstacle_flags,
)
from .kernels import implicit_euler, static_solve

#: ``physics``: the grid's rules (hose untouched), the quasi-static solve, implicit Euler.
GRID_RULES, STATIC, DYNAMIC = 0, 1, 2
#: ``flag_source``: the grid kernel's flags of the commanded cells, or flags read off the spline.
GRID_FLAGS, SPLINE_FLAGS = 0, 1
#: The classes taken from the robots' cells.
GRID_BITS = OUT_OF_BOUNDS_BIT | COLLISION_BIT
#: Slots of ``GedsArrays.counters``; a solve is *unconverged* when it stops at the iteration cap
#: with a residual above 100 × its tolerance (a chord-0 loop turns freely about its point).
MOVES, SOLVES, NEWTON_ITERATIONS, UNCONVERGED = range(4)


class GedsArrays(KernelStruct):
    """The GEDS world as compiled code sees it (metres, seconds, newtons): a kernel struct
    (one pointer, see :mod:`drrql.kernel_struct`) of arrays and the solve's scalars; build it
    with ``GedsArrays.of(name=value, …)``."""

    FIELDS = (
        "x",  # (2n,) control points now (updated in place)
        "v",  # (2n,) velocities (dynamic mode)
        "targets",  # (N, 2) robots' commanded points now (updated in place)
        "start_x",  # (2n,) the start equilibrium
        "start_targets",  # (N, 2)
        "xi",  # (n,) Greville abscissae (the predictor's weights)
        "first",  # quadrature tables (drrql.geds.spline.gauss_tables)
        "b1",
        "b2",
        "ws",
        "a0",
        "k0",
        "f_ext",
        "fixed",
        "att_first",  # (N,) attachment tables
        "att_b0",
        "robot_k",
        "robot_c",
        "robot_fmax",
        "q_piece",  # (nq,) int64: the piece of each quadrature point
        "piece_rest",  # (N,) rest length of each piece
        "s_first",  # (S,) sample tables: N pieces × spp segments, S = N·spp + 1
        "s_b0",
        "pts",  # (S, 2) scratch: the sampled centreline
        "x_before",  # (2n,) scratch: the shape before the move (crossing retries)
        "targets_before",  # (N, 2) scratch
        "mband",  # banded mass matrix (dynamic mode)
        "elastica",  # (R, piece_ctrl + 1, 2) hinged predictor rows (drrql.geds.elastica)
        "counters",  # (4,) int64: moves, solves, Newton iterations, unconverged solves
        "outcomes",  # (6,) int64: moves by outcome code
        "clock",  # (1,) float64: simulated seconds
        "ES",  # float
        "EI",  # float
        "alpha",  # float
        "beta",  # float
        "n_pieces",  # int
        "piece_ctrl",  # int: hinged, control-point intervals per piece (spans + degree − 1); 0 smooth
        "spp",  # int: sample segments per piece
        "tol",  # float: static solve: N on the largest free generalized force
        "max_iter",  # int
        "max_step",  # float, m: the solve's trust region
        "max_strain",  # float
        "cell",  # float: m per grid cell
        "reach",  # float, m: a path this close to the centreline touches it (the hose's radius)
        "settle_time",  # float, s: counted per static solve
        "dt",  # float: dynamic mode: step, speed tolerance, longest settle
        "v_tol",  # float
        "max_time",  # float
        "physics",  # int
        "flag_source",  # int
    )


class GedsArraysType(KernelStructType):
    """numba's type of :class:`GedsArrays`."""


_pack_geds_arrays = define_kernel_struct(GedsArraysType, GedsArrays)


@njit(cache=True)
def _new_geds_arrays(values):
    return _pack_geds_arrays(values)


GedsArrays.build = _new_geds_arrays


# --------------------------------------------------------------------------- the hose


@njit(cache=True)
def relax(w):
    """Move the hose to rest under the current targets (the world's ``physics``)."""
    w.counters[SOLVES] += 1
    if w.physics == DYNAMIC:
        used = 0.0
        while used < w.max_time:
            w.counters[NEWTON_ITERATIONS] += implicit_euler(
                w.x, w.v, 50, w.dt, w.mband, w.alpha, w.beta, w.first, w.b1, w.b2, w.ws, w.a0,
                w.k0, w.ES, w.EI, w.f_ext, w.fixed, w.att_first, w.att_b0, w.targets, w.robot_k,
                w.robot_c, w.robot_fmax, 1e-10 * w.piece_rest.sum(), 20,
            )  # fmt: skip
            used += 50 * w.dt
            if np.abs(w.v).max() < w.v_tol:
                break
        w.clock[0] += used
        return
    it, residual = static_solve(
        w.x, w.first, w.b1, w.b2, w.ws, w.a0, w.k0, w.ES, w.EI, w.f_ext, w.fixed, w.att_first,
        w.att_b0, w.targets, w.robot_k, w.robot_fmax, w.tol, w.max_iter, w.max_step,
    )  # fmt: skip
    w.counters[NEWTON_ITERATIONS] += it
    if it >= w.max_iter and residual > 100.0 * w.tol:
        w.counters[UNCONVERGED] += 1
    w.clock[0] += w.settle_time


@njit(cache=True)
def attachment_point(w, robot):
    """Where robot (0-based) holds the hose now: q(u_robot), in metres."""
    px = py = 0.0
    f = w.att_first[robot]
    for j in range(w.att_b0.shape[1]):
        px += w.att_b0[robot, j] * w.x[2 * (f + j)]
        py += w.att_b0[robot, j] * w.x[2 * (f + j) + 1]
    return px, py


@njit(cache=True)
def shift_toward(w, robot, dx, dy):
    """Smooth hose's predictor: move robot's pieces' control points by (dx, dy) m, weighted by
    the hat of the Greville abscissae around u_robot (1 there, 0 at the neighbours)."""
    n = w.n_pieces
    u = (robot + 1) / n
    for i in range(w.xi.shape[0]):
        if w.fixed[2 * i]:
            continue
        h = 1.0 - abs(w.xi[i] - u) * n
        if h > 0.0:
            w.x[2 * i] += h * dx
            w.x[2 * i + 1] += h * dy
            w.v[2 * i] = 0.0
            w.v[2 * i + 1] = 0.0


@njit(cache=True)
def _piece_side(w, k, ex, ey):
    """+1 when piece k now bulges to the left of the direction (ex, ey), −1 to the right (the
    mean of its inner control points against its first end); +1 for a straight piece."""
    i0 = k * w.piece_ctrl
    mx = my = 0.0
    for j in range(1, w.piece_ctrl):
        mx += w.x[2 * (i0 + j)] - w.x[2 * i0]
        my += w.x[2 * (i0 + j) + 1] - w.x[2 * i0 + 1]
    return -1.0 if ex * my - ey * mx < 0.0 else 1.0


@njit(cache=True)
def place_on_elastica(w, k, ax, ay, bx, by, side, hx, hy):
    """Hinged hose's predictor: piece k's control points on the pinned elastica of its rest length
    from (ax, ay) to (bx, by), bulging to ``side``; (hx, hy) is the direction used for a chord of
    length 0. Fixed control points stay."""
    rest = w.piece_rest[k]
    cx, cy = bx - ax, by - ay
    c = np.sqrt(cx * cx + cy * cy)
    if c > 1e-12:
        ex, ey = cx / c, cy / c
    else:
        h = np.sqrt(hx * hx + hy * hy)
        ex, ey = (hx / h, hy / h) if h > 0.0 else (1.0, 0.0)
    nx, ny = -side * ey, side * ex
    rows = w.elastica.shape[0] - 1
    t = min(c / rest, 1.0) * rows
    i = min(int(t), rows - 1)
    f = t - i
    i0 = k * w.piece_ctrl
    for j in range(w.piece_ctrl + 1):
        if w.fixed[2 * (i0 + j)]:
            continue
        px = (1.0 - f) * w.elastica[i, j, 0] + f * w.elastica[i + 1, j, 0]
        py = (1.0 - f) * w.elastica[i, j, 1] + f * w.elastica[i + 1, j, 1]
        w.x[2 * (i0 + j)] = ax + rest * (px * ex + py * nx)
        w.x[2 * (i0 + j) + 1] = ay + rest * (px * ey + py * ny)
        w.v[2 * (i0 + j)] = 0.0
        w.v[2 * (i0 + j) + 1] = 0.0


@njit(cache=True)
def _loop_heading(verts, k, side):
    """For piece k of chord 0 (vertices k and k + 1 on one cell): the chord direction whose
    elastica loop (to ``side``) points away from the neighbouring pieces."""
    ax = ay = 0.0
    for j in (k - 1, k + 2):
        if 0 <= j < verts.shape[0]:
            dx, dy = float(verts[j, 0] - verts[k, 0]), float(verts[j, 1] - verts[k, 1])
            d = np.sqrt(dx * dx + dy * dy)
            if d > 0.0:
                ax -= dx / d
                ay -= dy / d
    d = np.sqrt(ax * ax + ay * ay)
    if d == 0.0:
        ax, ay, d = 0.0, 1.0, 1.0
    return side * ay / d, -side * ax / d


@njit(cache=True)
def predict(w, old, new, flips):
    """Targets of the robots whose cell changed to their new cells, and a guess of the hose
    there: hinged, each piece at a mover on its pinned elastica (the side it bulged to kept, or
    the other one for the pieces whose bit is set in ``flips``); smooth, the movers' pieces
    shifted by the hat predictor."""
    n = w.n_pieces
    if w.piece_ctrl == 0:
        for r in range(n):
            dx, dy = new[r + 1, 0] - old[r + 1, 0], new[r + 1, 1] - old[r + 1, 1]
            if dx != 0 or dy != 0:
                w.targets[r, 0] = new[r + 1, 0] * w.cell
                w.targets[r, 1] = new[r + 1, 1] * w.cell
                shift_toward(w, r, dx * w.cell, dy * w.cell)
        return
    moved = np.zeros(n + 1, dtype=np.bool_)
    for v in range(1, n + 1):
        moved[v] = new[v, 0] != old[v, 0] or new[v, 1] != old[v, 1]
    sides = np.ones(n)
    for k in range(n):  # piece k joins vertices k and k + 1
        if moved[k] or moved[k + 1] or flips >> k & 1:
            ex, ey = float(new[k + 1, 0] - new[k, 0]), float(new[k + 1, 1] - new[k, 1])
            if ex == 0.0 and ey == 0.0:
                ex, ey = float(old[k + 1, 0] - old[k, 0]), float(old[k + 1, 1] - old[k, 1])
            sides[k] = _piece_side(w, k, ex, ey) * (-1.0 if flips >> k & 1 else 1.0)
    for k in range(n):
        if moved[k] or moved[k + 1] or flips >> k & 1:
            hx, hy = _loop_heading(new, k, sides[k])
            place_on_elastica(
                w, k, new[k, 0] * w.cell, new[k, 1] * w.cell, new[k + 1, 0] * w.cell,
                new[k + 1, 1] * w.cell, sides[k], hx, hy,
            )  # fmt: skip
    for r in range(n):
        if moved[r + 1]:
            w.targets[r, 0] = new[r + 1, 0] * w.cell
            w.targets[r, 1] = new[r + 1, 1] * w.cell


@njit(cache=True)
def sample_curve(w):
    """The centreline at the sample parameters, into ``w.pts`` (S, 2)."""
    for s in range(w.s_first.shape[0]):
        f = w.s_first[s]
        px = py = 0.0
        for j in range(w.s_b0.shape[1]):
            px += w.s_b0[s, j] * w.x[2 * (f + j)]
            py += w.s_b0[s, j] * w.x[2 * (f + j) + 1]
        w.pts[s, 0] = px
        w.pts[s, 1] = py
    return w.pts


@njit(cache=True)
def piece_strains(w, out):
    """Mean engineering strain of each piece, into ``out`` (N,): ∫ (|r'|/|r'_0| − 1) ds / rest."""
    out[:] = 0.0
    for q in range(w.first.shape[0]):
        f = w.first[q]
        vx = vy = 0.0
        for j in range(w.b1.shape[1]):
            vx += w.b1[q, j] * w.x[2 * (f + j)]
            vy += w.b1[q, j] * w.x[2 * (f + j) + 1]
        out[w.q_piece[q]] += w.ws[q] * (np.sqrt(vx * vx + vy * vy) / w.a0[q] - 1.0)
    for k in range(out.shape[0]):
        out[k] /= w.piece_rest[k]
    return out


@njit(cache=True)
def max_piece_strain(w):
    """The largest mean strain of a piece now."""
    return piece_strains(w, np.empty(w.n_pieces)).max()


@njit(cache=True, inline="always")
def _orient(ax, ay, bx, by, cx, cy):
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@njit(cache=True, inline="always")
def _properly_cross(ax, ay, bx, by, cx, cy, dx, dy):
    """Whether segments a–b and c–d cross at one interior point of both."""
    if (
        max(ax, bx) < min(cx, dx)
        or max(cx, dx) < min(ax, bx)
        or max(ay, by) < min(cy, dy)
        or max(cy, dy) < min(ay, by)
    ):
        return False
    o1 = _orient(ax, ay, bx, by, cx, cy)
    o2 = _orient(ax, ay, bx, by, dx, dy)
    if o1 * o2 >= 0.0:
        return False
    o3 = _orient(cx, cy, dx, dy, ax, ay)
    o4 = _orient(cx, cy, dx, dy, bx, by)
    return o3 * o4 < 0.0


@njit(cache=True)
def curve_self_intersects(pts):
    """Whether the sampled polyline ``pts`` (S, 2) crosses itself (neighbouring segments, which
    share an end, are not compared)."""
    nseg = pts.shape[0] - 1
    for i in range(nseg):
        ax, ay, bx, by = pts[i, 0], pts[i, 1], pts[i + 1, 0], pts[i + 1, 1]
        for j in range(i + 2, nseg):
            if _properly_cross(ax, ay, bx, by, pts[j, 0], pts[j, 1], pts[j + 1, 0], pts[j + 1, 1]):
                return True
    return False


@njit(cache=True, inline="always")
def _point_segment_d2(px, py, ax, ay, bx, by):
    """Squared distance from p to the segment a–b."""
    dx, dy = bx - ax, by - ay
    d2 = dx * dx + dy * dy
    t = 0.0 if d2 == 0.0 else max(0.0, min(1.0, ((px - ax) * dx + (py - ay) * dy) / d2))
    ex, ey = ax + t * dx - px, ay + t * dy - py
    return ex * ex + ey * ey


@njit(cache=True)
def path_crosses_curve(pts, spp, px, py, qx, qy, skip_first, skip_last, reach=0.0):
    """Whether the straight path p → q crosses the sampled centreline ``pts`` or comes within
    ``reach`` (m) of it, ignoring the segments of pieces ``skip_first`` … ``skip_last`` (a
    robot's own two pieces)."""
    r2 = reach * reach
    for s in range(pts.shape[0] - 1):
        piece = s // spp
        if skip_first <= piece <= skip_last:
            continue
        ax, ay, bx, by = pts[s, 0], pts[s, 1], pts[s + 1, 0], pts[s + 1, 1]
        if _properly_cross(px, py, qx, qy, ax, ay, bx, by):
            return True
        if (
            r2 > 0.0
            and (
                min(px, qx) - reach <= max(ax, bx)
                and min(ax, bx) <= max(px, qx) + reach
                and min(py, qy) - reach <= max(ay, by)
                and min(ay, by) <= max(py, qy) + reach
            )
            and (
                _point_segment_d2(px, py, ax, ay, bx, by) < r2
                or _point_segment_d2(qx, qy, ax, ay, bx, by) < r2
                or _point_segment_d2(ax, ay, px, py, qx, qy) < r2
                or _point_segment_d2(bx, by, px, py, qx, qy) < r2
            )
        ):
            return True
    return False


@njit(cache=True)
def geds_reset(w):
    """Back to the start equilibrium and the start targets."""
    w.x[:] = w.start_x
    w.v[:] = 0.0
    w.targets[:, :] = w.start_targets


@njit(cache=True)
def hose_bits(lay, w, old, new):
    """Targets to the ``new`` positions (N + 1, 2; cells, integer or not) of the robots that
    moved, relax, and read ``overstretch`` (strain) and ``hose_crossing`` off the spline.

    Self-contact, in its simplest form: the model has no contact forces, so a slack piece's loop
    carried along by a move can end up lying over another piece. When the new centreline crosses
    itself (and no mover's path crossed the hose), other bulge sides are tried (hinged hose; the
    moved pieces' first, then, for N ≤ 8, every piece's): the first simple shape is kept, as
    contact would push a loop over to its other side; ``hose_crossing`` only when none is
    simple."""
    n = lay.n_robots
    crossing = False
    if lay.check_crossing:
        w.x_before[:] = w.x
        w.targets_before[:, :] = w.targets
        pts = sample_curve(w)
        for r in range(n):
            v = r + 1
            if new[v, 0] == old[v, 0] and new[v, 1] == old[v, 1]:
                continue
            px, py = attachment_point(w, r)
            if path_crosses_curve(
                pts, w.spp, px, py, new[v, 0] * w.cell, new[v, 1] * w.cell, r, r + 1, w.reach
            ):
                crossing = True
                break
    predict(w, old, new, np.int64(0))  # not the literal 0: one specialization
    relax(w)
    if lay.check_crossing and not crossing and curve_self_intersects(sample_curve(w)):
        crossing = True
        moved = 0  # bit k: piece k is at a mover
        if w.piece_ctrl > 0:
            for k in range(n):
                if (new[k, 0] != old[k, 0] or new[k, 1] != old[k, 1]) or (
                    new[k + 1, 0] != old[k + 1, 0] or new[k + 1, 1] != old[k + 1, 1]
                ):
                    moved |= 1 << k
        # every non-empty subset of the moved pieces, then (N ≤ 8) of all pieces
        every = (1 << n) - 1 if n <= 8 else moved
        for pool in (moved, every):
            flips = pool
            while crossing and flips > 0:
                if pool == moved or flips & ~moved:
                    w.x[:] = w.x_before
                    w.targets[:, :] = w.targets_before
                    predict(w, old, new, flips)
                    relax(w)
                    crossing = curve_self_intersects(sample_curve(w))
                flips = (flips - 1) & pool
    bits = 0
    if max_piece_strain(w) > w.max_strain:
        bits |= OVERSTRETCH_BIT
    if crossing:
        bits |= HOSE_CROSSING_BIT
    return bits


@njit(cache=True)
def physics_bits(lay, disc_index, w, old, new):
    """:func:`hose_bits` of a move between cells, plus ``overstretch`` for new cells the state
    code cannot represent (a segment longer than L: the tables have no row for it)."""
    bits = hose_bits(lay, w, old, new)
    if encode_state(new, lay, disc_index) < 0:
        bits |= OVERSTRETCH_BIT
    return bits


@njit(cache=True)
def continuous_bits(lay, w, old, new, diameter):
    """The four classes of a move between continuous positions (N + 1, 2; cells): a robot
    beyond the grid's edge (|x| > half_width + ½), two robots' centres closer than ``diameter``
    (the source is no obstacle), and the hose's :func:`hose_bits` when anybody moved."""
    n = lay.n_robots
    bits = 0
    moved = False
    for v in range(1, n + 1):
        if abs(new[v, 0]) > lay.half_width + 0.5 or abs(new[v, 1]) > lay.half_height + 0.5:
            bits |= OUT_OF_BOUNDS_BIT
        moved = moved or new[v, 0] != old[v, 0] or new[v, 1] != old[v, 1]
        for u in range(v + 1, n + 1):
            dx, dy = new[v, 0] - new[u, 0], new[v, 1] - new[u, 1]
            if dx * dx + dy * dy < diameter * diameter:
                bits |= COLLISION_BIT
    if moved:
        bits |= hose_bits(lay, w, old, new)
    return bits


# --------------------------------------------------------------------------- the moves


@njit(cache=True)
def geds_local_move(lay, disc_index, w, verts, robot, action, new):
    """Round-robin move on GEDS from a state that violates nothing: 0-based ``robot`` does
    ``action``, everybody else ``none``. Returns (outcome, bits, reward); the new cells go to
    ``new``, the hose moves with them (the caller resets the world after a terminal move)."""
    w.counters[MOVES] += 1
    outcome, bits = valid_local_move_into(verts, robot, action, lay, new)
    if w.physics != GRID_RULES:
        bits &= GRID_BITS
        if action != NONE:
            bits |= physics_bits(lay, disc_index, w, verts, new)
        outcome = outcome_of(bits, new, lay)
    w.outcomes[outcome] += 1
    return outcome, bits, reward_of(outcome, bits, lay)


@njit(cache=True)
def geds_joint_move(lay, disc_index, w, verts, actions, new):
    """Joint move on GEDS (one action per robot, applied at once): (outcome, bits, reward)."""
    w.counters[MOVES] += 1
    outcome, bits = joint_move_into(verts, actions, lay, new)
    if w.physics != GRID_RULES:
        bits &= GRID_BITS
        moved = False
        for r in range(actions.shape[0]):
            moved = moved or actions[r] != NONE
        if moved:
            bits |= physics_bits(lay, disc_index, w, verts, new)
        outcome = outcome_of(bits, new, lay)
    w.outcomes[outcome] += 1
    return outcome, bits, reward_of(outcome, bits, lay)


@njit(cache=True)
def spline_flags(lay, w, verts, robot):
    """Obstacle flags read off the spline: bit d when robot's single move d would put it on
    another robot's cell, or (with the crossing check) its straight path from its attachment
    point to that cell would cross or touch the centreline away from its own two pieces (the
    ``hose_crossing`` path test of the move itself)."""
    v = robot + 1
    flags = 0
    pts = w.pts
    px = py = 0.0
    if lay.check_crossing:
        sample_curve(w)
        px, py = attachment_point(w, robot)
    for d in range(4):
        nx, ny = verts[v, 0] + ACTION_DELTAS[d, 0], verts[v, 1] + ACTION_DELTAS[d, 1]
        hit = False
        for o in range(1, verts.shape[0]):
            if o != v and verts[o, 0] == nx and verts[o, 1] == ny:
                hit = True
        if not hit and lay.check_crossing:
            hit = path_crosses_curve(
                pts, w.spp, px, py, nx * w.cell, ny * w.cell, robot, v, w.reach
            )
        if hit:
            flags |= 1 << d
    return flags


@njit(cache=True)
def geds_flags(lay, w, verts, robot, scratch):
    """The obstacle flags the learner sees: the grid kernel's of the cells (``GRID_FLAGS``, what
    grid-trained tables are keyed by) or :func:`spline_flags`."""
    if w.flag_source == SPLINE_FLAGS and w.physics != GRID_RULES:
        return spline_flags(lay, w, verts, robot)
    return valid_obstacle_flags(verts, robot, lay, scratch)
