"""Reading the grid's constraint classes off a GEDS spline, and pictures of the spline hose.

Building blocks for the GEDS environment (not yet written): ``overstretched`` (strain over a
threshold), ``self_intersects`` (the sampled centreline is not simple) and ``draw`` (matplotlib,
imported inside). Collision and bounds are on the robots' cells, exactly as on the grid.
"""

from __future__ import annotations

import numpy as np

from .model import GedsHose

#: One grid cell in metres (the GEDS hose of N segments of L cells is N·L·CELL long).
CELL = 0.5


def overstretched(hose: GedsHose, max_strain: float = 0.01) -> bool:
    """Whether the engineering strain |r'|/|r'_0| − 1 exceeds ``max_strain`` anywhere.

    On the grid a segment may be at most L cells long and its hose piece has rest length L cells,
    so any positive strain means "longer than L"; ``max_strain`` (default 1 %, a tension of
    0.01·ES ≈ 196 N with the defaults) leaves room for the small stretch a taut hose always has.
    """
    return bool(hose.stretch().max() > max_strain)


def _segments_cross(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Boolean (m, k) matrix: does segment p[i]→p[i+1] properly cross q[j]→q[j+1]?"""
    a, b = p[:-1, None, :], p[1:, None, :]
    c, d = q[None, :-1, :], q[None, 1:, :]

    def orient(u, v, w):
        return (v[..., 0] - u[..., 0]) * (w[..., 1] - u[..., 1]) - (v[..., 1] - u[..., 1]) * (
            w[..., 0] - u[..., 0]
        )

    o1, o2 = orient(a, b, c), orient(a, b, d)
    o3, o4 = orient(c, d, a), orient(c, d, b)
    return (o1 * o2 < 0) & (o3 * o4 < 0)


def self_intersects(hose: GedsHose, n_samples: int = 400) -> bool:
    """Whether the centreline sampled at ``n_samples`` parameters crosses itself."""
    pts = hose.points(n_samples)
    hit = _segments_cross(pts, pts)
    m = hit.shape[0]
    idx = np.arange(m)
    near = np.abs(idx[:, None] - idx[None, :]) <= 1  # neighbours share an end
    return bool(np.any(hit & ~near))


def path_crosses_hose(hose: GedsHose, a, b, exclude_u: float | None = None,
                      margin_u: float = 0.05, n_samples: int = 400) -> bool:  # fmt: skip
    """Whether the straight path a → b (a robot's move, m) crosses the centreline, ignoring the
    part of the curve within ``margin_u`` of the robot's own attachment parameter ``exclude_u``."""
    us = np.linspace(0.0, 1.0, n_samples)
    pts = hose.points(n_samples)
    path = np.array([a, b], dtype=np.float64)
    hit = _segments_cross(pts, path)[:, 0]
    if exclude_u is not None:
        mid = 0.5 * (us[:-1] + us[1:])
        hit &= np.abs(mid - exclude_u) > margin_u
    return bool(hit.any())


def draw(hose: GedsHose, ax=None, goal=None, half: int | None = None, cell: float = CELL):
    """Draw the spline hose, its control polygon and the robots (grid units); returns the axes."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(5, 5))
    pts = hose.points(300) / cell
    ax.plot(pts[:, 0], pts[:, 1], "-", color="tab:blue", lw=3, label="hose")
    ctrl = hose.ctrl / cell
    ax.plot(ctrl[:, 0], ctrl[:, 1], ":o", color="0.6", ms=3, lw=0.8, label="control points")
    ax.plot(*ctrl[0], "ks", ms=8, label="source")
    rp = hose.robot_points() / cell
    for k, (x, y) in enumerate(rp, start=1):
        ax.plot(x, y, "o", color="tab:red", ms=9)
        ax.annotate(str(k), (x, y), color="white", ha="center", va="center", fontsize=7)
    if len(hose.targets):
        tg = hose.targets / cell
        ax.plot(tg[:, 0], tg[:, 1], "x", color="tab:red", ms=6, label="commanded")
    if goal is not None:
        ax.plot(*goal, "*", color="gold", ms=14, mec="k", label="goal")
    if half is not None:
        ax.set_xlim(-half - 0.5, half + 0.5)
        ax.set_ylim(-half - 0.5, half + 0.5)
        ax.set_xticks(range(-half, half + 1), minor=True)
        ax.set_yticks(range(-half, half + 1), minor=True)
        ax.grid(which="minor", color="0.92")
    ax.set_aspect("equal")
    ax.legend(loc="upper left", fontsize=7)
    return ax
