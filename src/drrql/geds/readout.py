"""Read-outs of a :class:`~drrql.geds.model.GedsHose` on its own, and its picture.

``overstretched`` (peak strain over a threshold), ``self_intersects`` (the sampled centreline
is not simple) and ``path_crosses_hose`` (a straight path over the centreline) — the last two over
the compiled tests of :mod:`drrql.geds.step`, which the world uses per piece — and ``draw``
(matplotlib, imported inside).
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


def self_intersects(hose: GedsHose, n_samples: int = 400) -> bool:
    """Whether the centreline sampled at ``n_samples`` parameters crosses itself
    (:func:`drrql.geds.step.curve_self_intersects`)."""
    from .step import curve_self_intersects

    return bool(curve_self_intersects(hose.points(n_samples)))


def path_crosses_hose(hose: GedsHose, a, b, exclude_u: float | None = None,
                      margin_u: float = 0.05, n_samples: int = 400) -> bool:  # fmt: skip
    """Whether the straight path a → b (a robot's move, m) crosses the centreline, ignoring the
    part of the curve within ``margin_u`` of the robot's own attachment parameter ``exclude_u``
    (:func:`drrql.geds.step.path_crosses_curve` over one-sample pieces)."""
    from .step import path_crosses_curve

    pts = hose.points(n_samples)
    mid = 0.5 * (np.linspace(0.0, 1.0, n_samples)[:-1] + np.linspace(0.0, 1.0, n_samples)[1:])
    keep = np.ones(n_samples - 1, dtype=bool)
    if exclude_u is not None:
        keep = np.abs(mid - exclude_u) > margin_u
    for run in np.split(np.arange(n_samples - 1), np.flatnonzero(np.diff(keep.astype(int))) + 1):
        if keep[run[0]] and path_crosses_curve(
            pts[run[0] : run[-1] + 2], 1, a[0], a[1], b[0], b[1], -1, -1
        ):
            return True
    return False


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
