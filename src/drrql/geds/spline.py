"""Uniform (clamped) B-splines: knots, basis functions with derivatives, Gauss quadrature tables.

Everything here runs once when a hose is built (plain NumPy); the compiled kernels in
:mod:`drrql.geds.model` consume the tables it returns.

The centreline is q(u) = Σ_i b_i(u) q_i, u ∈ [0, 1], over ``n`` control points with the *open
uniform* (clamped) knot vector of degree p: p + 1 knots at 0 and at 1 and equally spaced interior
knots, so the n − p spans have equal length in u, the curve interpolates its first and last control
points (the source and the tip), and Σ_i ξ_i b_i(u) = u for the Greville abscissae ξ_i (linear
precision): control points at ℓ·ξ_i on a line give a curve parametrized exactly by arc length.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


def clamped_knots(n_ctrl: int, degree: int) -> np.ndarray:
    """The open uniform knot vector on [0, 1] for ``n_ctrl`` control points of degree ``degree``."""
    if degree < 1:
        raise ValueError(f"degree must be >= 1, got {degree}")
    if n_ctrl < degree + 1:
        raise ValueError(f"n_ctrl must be >= degree + 1 = {degree + 1}, got {n_ctrl}")
    n_spans = n_ctrl - degree
    inner = np.linspace(0.0, 1.0, n_spans + 1)
    return np.concatenate([np.zeros(degree), inner, np.ones(degree)])


def jointed_knots(pieces: int, spans_per_piece: int, degree: int) -> np.ndarray:
    """A clamped knot vector of ``pieces`` equal pieces joined by C0 *hinges*.

    Every piece has ``spans_per_piece`` equal spans; the joints u = k / pieces (k = 1 … pieces − 1)
    are knots of multiplicity ``degree``, so the curve interpolates the control point there and
    its tangent may turn abruptly (the pieces share only that point). ``pieces = 1`` is
    :func:`clamped_knots`. Control points: pieces · (spans_per_piece + degree − 1) + 1.
    """
    if pieces < 1 or spans_per_piece < 1:
        raise ValueError(
            f"pieces and spans_per_piece must be >= 1, got {pieces}, {spans_per_piece}"
        )
    inner = np.linspace(0.0, 1.0, pieces * spans_per_piece + 1)[1:-1]
    joints = np.arange(1, pieces) * spans_per_piece - 1  # positions of u = k / pieces in inner
    reps = np.ones(len(inner), dtype=np.int64)
    reps[joints] = degree
    inner = np.repeat(inner, reps)
    inner[np.repeat(reps > 1, reps)] = np.repeat(np.arange(1, pieces) / pieces, degree)
    return np.concatenate([np.zeros(degree + 1), inner, np.ones(degree + 1)])


def spans_for(n_ctrl: int, pieces: int, degree: int) -> int:
    """Spans per piece of a hinged curve of ``n_ctrl`` control points (ValueError if none fits)."""
    m, rest = divmod(n_ctrl - 1, pieces)
    m -= degree - 1
    if pieces == 1:
        return n_ctrl - degree
    if rest or m < 1:
        lo = pieces * degree + 1
        raise ValueError(
            f"n_ctrl: {n_ctrl} does not fit {pieces} hinged pieces of degree {degree}; "
            f"allowed: {lo}, {lo + pieces}, {lo + 2 * pieces}, … (pieces · (spans + {degree - 1}) + 1)"
        )
    return m


def greville(knots: np.ndarray, degree: int) -> np.ndarray:
    """Greville abscissae ξ_i = (t_{i+1} + … + t_{i+p}) / p, one per control point."""
    n = len(knots) - degree - 1
    return np.array([knots[i + 1 : i + degree + 1].mean() for i in range(n)])


def find_span(u: float, knots: np.ndarray, degree: int) -> int:
    """Index s with t_s <= u < t_{s+1} (the last span for u = 1)."""
    n = len(knots) - degree - 1
    if u >= knots[n]:
        return n - 1
    if u <= knots[degree]:
        return degree
    return int(np.searchsorted(knots, u, side="right") - 1)


def basis_ders(u: float, knots: np.ndarray, degree: int, n_ders: int = 2) -> tuple[int, np.ndarray]:
    """Non-zero basis functions at u and their derivatives (Piegl & Tiller, algorithm A2.3).

    Returns (first, D) where D[k, j] = d^k b_{first + j} / du^k (u), j = 0 … degree.
    """
    p = degree
    s = find_span(u, knots, p)
    ndu = np.zeros((p + 1, p + 1))
    left = np.zeros(p + 1)
    right = np.zeros(p + 1)
    ndu[0, 0] = 1.0
    for j in range(1, p + 1):
        left[j] = u - knots[s + 1 - j]
        right[j] = knots[s + j] - u
        saved = 0.0
        for r in range(j):
            ndu[j, r] = right[r + 1] + left[j - r]
            temp = ndu[r, j - 1] / ndu[j, r]
            ndu[r, j] = saved + right[r + 1] * temp
            saved = left[j - r] * temp
        ndu[j, j] = saved
    ders = np.zeros((n_ders + 1, p + 1))
    ders[0] = ndu[:, p]
    a = np.zeros((2, p + 1))
    for r in range(p + 1):
        s1, s2 = 0, 1
        a[0, 0] = 1.0
        for k in range(1, n_ders + 1):
            d = 0.0
            rk, pk = r - k, p - k
            if r >= k:
                a[s2, 0] = a[s1, 0] / ndu[pk + 1, rk]
                d = a[s2, 0] * ndu[rk, pk]
            j1 = 1 if rk >= -1 else -rk
            j2 = k - 1 if r - 1 <= pk else p - r
            for j in range(j1, j2 + 1):
                a[s2, j] = (a[s1, j] - a[s1, j - 1]) / ndu[pk + 1, rk + j]
                d += a[s2, j] * ndu[rk + j, pk]
            if r <= pk:
                a[s2, k] = -a[s1, k - 1] / ndu[pk + 1, r]
                d += a[s2, k] * ndu[r, pk]
            ders[k, r] = d
            s1, s2 = s2, s1
    fact = p
    for k in range(1, n_ders + 1):
        ders[k] *= fact
        fact *= p - k
    if k_max := min(n_ders, p):  # derivatives above the degree vanish
        ders[k_max + 1 :] = 0.0
    return s - p, ders


class Tables(NamedTuple):
    """Basis values at a set of parameters, each row over the p + 1 non-zero functions."""

    u: np.ndarray  # (m,) float64, the parameters
    first: np.ndarray  # (m,) int64, index of the first non-zero basis function
    b0: np.ndarray  # (m, p + 1) float64, b_{first + j}(u)
    b1: np.ndarray  # (m, p + 1) float64, b'_{first + j}(u)
    b2: np.ndarray  # (m, p + 1) float64, b''_{first + j}(u)
    w: np.ndarray  # (m,) float64, quadrature weight in u (zeros for plain sample tables)


def tables_at(us: np.ndarray, knots: np.ndarray, degree: int) -> Tables:
    """Basis tables at the parameters ``us`` (weights zero)."""
    us = np.asarray(us, dtype=np.float64)
    m = len(us)
    first = np.zeros(m, dtype=np.int64)
    b = np.zeros((3, m, degree + 1))
    for k, u in enumerate(us):
        f, d = basis_ders(float(u), knots, degree, 2)
        first[k] = f
        b[:, k, :] = d
    return Tables(us, first, b[0].copy(), b[1].copy(), b[2].copy(), np.zeros(m))


def gauss_tables(knots: np.ndarray, degree: int, n_gauss: int) -> Tables:
    """Gauss–Legendre quadrature with ``n_gauss`` points on every non-empty knot span."""
    if not 1 <= n_gauss <= 20:
        raise ValueError(f"n_gauss must be in 1 … 20, got {n_gauss}")
    x, wx = np.polynomial.legendre.leggauss(n_gauss)
    us, ws = [], []
    spans = np.unique(knots)
    for a, b in zip(spans[:-1], spans[1:], strict=True):
        us.append(0.5 * (b - a) * x + 0.5 * (a + b))
        ws.append(0.5 * (b - a) * wx)
    t = tables_at(np.concatenate(us), knots, degree)
    return t._replace(w=np.concatenate(ws))


def basis_matrix(us: np.ndarray, knots: np.ndarray, degree: int, der: int = 0) -> np.ndarray:
    """Dense (m, n) matrix of the ``der``-th derivative of every basis function at ``us``."""
    n = len(knots) - degree - 1
    t = tables_at(us, knots, degree)
    vals = (t.b0, t.b1, t.b2)[der]
    out = np.zeros((len(us), n))
    for k in range(len(us)):
        out[k, t.first[k] : t.first[k] + degree + 1] = vals[k]
    return out
