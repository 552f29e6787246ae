"""The pinned elastica: the rest shape of a slack hinged hose piece, as a predictor table.

Between two hinged attachments (:func:`drrql.geds.spline.jointed_knots`) a piece of rest length ℓ
with no load but its ends carries only an axial force, so its equilibrium is Euler's pinned–pinned
elastica: with end slope α and k = sin(α/2), sin(θ(s)/2) = k sn(u | k²), u = K(k)(1 − 2s/ℓ), the
chord is c/ℓ = 2E(k)/K(k) − 1 and the bulge y(s) = ℓ (k / K) cn(u) (first mode; chord 0 at
α ≈ 130.7°). :func:`piece_table` fits one piece's B-spline control points to that shape for a
range of chord ratios; the compiled step (:mod:`drrql.geds.step`) puts a moved piece on the
interpolated row before the Newton solve, which then converges in a few iterations. The table is
only a starting guess: the solve decides the shape.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import cumulative_trapezoid
from scipy.optimize import brentq
from scipy.special import ellipe, ellipj, ellipk

from . import spline


def _chord_ratio(k: float) -> float:
    m = k * k
    return float(2.0 * ellipe(m) / ellipk(m) - 1.0)


#: k of the elastica whose ends meet (chord 0).
K_TOUCH = float(brentq(_chord_ratio, 0.5, 0.99999))


def elastica_points(ratio: float, s: np.ndarray) -> np.ndarray:
    """Points (len(s), 2) of the unit-length pinned elastica of chord ``ratio`` ∈ [0, 1] at arc
    lengths ``s`` ∈ [0, 1] (increasing): chord from (0, 0) to (ratio, 0), bulge toward +y."""
    s = np.asarray(s, dtype=np.float64)
    if ratio >= 1.0:
        return np.column_stack([s, np.zeros_like(s)])
    k = (
        K_TOUCH
        if ratio <= 0.0
        else float(brentq(lambda k: _chord_ratio(k) - ratio, 1e-12, K_TOUCH))
    )
    m = k * k
    big_k = float(ellipk(m))
    sn, cn, _, _ = ellipj(big_k * (1.0 - 2.0 * s), m)
    x = cumulative_trapezoid(1.0 - 2.0 * m * sn**2, s, initial=0.0) + s[0]
    return np.column_stack([x, (k / big_k) * cn])


def piece_table(spans: int, degree: int, n_ratios: int = 257) -> np.ndarray:
    """(n_ratios, spans + degree, 2): control points of one clamped piece of ``spans`` uniform
    spans fitted (least squares, ends exact) to the unit elastica of chord ratio
    r = i / (n_ratios − 1), parametrized by arc length."""
    n = spans + degree
    knots = spline.clamped_knots(n, degree)
    s = np.linspace(0.0, 1.0, 40 * spans + 1)
    basis = spline.basis_matrix(s, knots, degree)
    inner = basis[:, 1:-1]
    out = np.empty((n_ratios, n, 2))
    for i, r in enumerate(np.linspace(0.0, 1.0, n_ratios)):
        pts = elastica_points(float(r), s)
        pts[-1] = (r, 0.0)
        ends = np.outer(basis[:, 0], pts[0]) + np.outer(basis[:, -1], pts[-1])
        out[i, 1:-1] = np.linalg.lstsq(inner, pts - ends, rcond=None)[0]
        out[i, 0], out[i, -1] = pts[0], pts[-1]
    return out
