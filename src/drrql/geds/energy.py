"""Compiled energies of the GEDS hose: values, gradients and banded Hessians (docs/spec.md §4.2–§4.3).

Conventions (all arrays plain NumPy, float64 unless noted):

* generalized coordinates are flat, ``x[2 i + d]`` = coordinate d (0: x, 1: y) of control point i;
* a symmetric banded matrix A of order m and half-bandwidth kd is stored as ``band[r, k] =
  A[r, r − k]``, k = 0 … kd (lower band);  with degree p, control point i couples with i ± p only,
  so kd = 2 p + 1 in the interleaved coordinates;
* ``fixed`` (m,) bool marks constrained coordinates: they are removed from every solve (their rows
  and columns are replaced by the identity and their residuals by 0), i.e. held where they are.

Quadrature tables (from :func:`drrql.geds.spline.gauss_tables`): at quadrature point q the non-zero
basis functions are ``first[q] + j``, j = 0 … p, with values/derivatives ``b1[q, j]``, ``b2[q, j]``;
``ws[q]`` is the rest arc-length weight (Gauss weight in u times |r'_0(u_q)|), ``a0[q] = |r'_0|``
and ``k0[q]`` the rest curvature.

Energy density per quadrature point, with v = r'(u), w = r''(u), n = |v|:

* stretching ½ ES ws ε², ε = 1 − n / a0  ⇒  ∂/∂v = (ES ws / a0²) (n − a0) v/n;
* bending ½ EI ws (κ − κ0)², κ = c / n³, c = v_x w_y − v_y w_x  ⇒  ∂/∂(v, w) = EI ws (κ − κ0) ∇κ,
  ∇κ = n⁻³ ∇c − 3 c n⁻⁵ (v, 0), ∇c = (w_y, −w_x, −v_y, v_x).

Their Hessians are exact, or (``psd=True``) with the terms that can be indefinite dropped: the
transverse stretching term is clamped at compression and the bending Hessian is the Gauss–Newton
EI ws ∇κ ∇κᵀ.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def internal_energy(x, first, b1, b2, ws, a0, k0, ES, EI, grad, band, want_hess, psd):
    """Stretching + bending energy at x; adds its gradient into grad, its Hessian into band."""
    nq, pp1 = b1.shape
    energy = 0.0
    g4 = np.zeros(4)
    h4 = np.zeros((4, 4))
    bl = np.zeros((2, pp1))
    for q in range(nq):
        f = first[q]
        vx = vy = wx = wy = 0.0
        for j in range(pp1):
            i = f + j
            vx += b1[q, j] * x[2 * i]
            vy += b1[q, j] * x[2 * i + 1]
            wx += b2[q, j] * x[2 * i]
            wy += b2[q, j] * x[2 * i + 1]
            bl[0, j] = b1[q, j]
            bl[1, j] = b2[q, j]
        n2 = vx * vx + vy * vy
        n = np.sqrt(n2)
        a = a0[q]
        # stretching
        eps = 1.0 - n / a
        energy += 0.5 * ES * ws[q] * eps * eps
        cs = ES * ws[q] / (a * a)
        ux, uy = vx / n, vy / n
        g4[0] = cs * (n - a) * ux
        g4[1] = cs * (n - a) * uy
        g4[2] = 0.0
        g4[3] = 0.0
        # bending
        c = vx * wy - vy * wx
        n3 = n2 * n
        n5 = n3 * n2
        kap = c / n3
        dk = kap - k0[q]
        energy += 0.5 * EI * ws[q] * dk * dk
        gk0 = wy / n3 - 3.0 * c * vx / n5
        gk1 = -wx / n3 - 3.0 * c * vy / n5
        gk2 = -vy / n3
        gk3 = vx / n3
        cb = EI * ws[q]
        g4[0] += cb * dk * gk0
        g4[1] += cb * dk * gk1
        g4[2] += cb * dk * gk2
        g4[3] += cb * dk * gk3
        for j in range(pp1):
            i = f + j
            grad[2 * i] += b1[q, j] * g4[0] + b2[q, j] * g4[2]
            grad[2 * i + 1] += b1[q, j] * g4[1] + b2[q, j] * g4[3]
        if not want_hess:
            continue
        # stretching Hessian (v block)
        t = (n - a) / n
        if psd and t < 0.0:
            t = 0.0
        h4[:, :] = 0.0
        h4[0, 0] = cs * (ux * ux + t * (1.0 - ux * ux))
        h4[0, 1] = cs * (ux * uy - t * ux * uy)
        h4[1, 0] = h4[0, 1]
        h4[1, 1] = cs * (uy * uy + t * (1.0 - uy * uy))
        gk = (gk0, gk1, gk2, gk3)
        for r in range(4):
            for s in range(4):
                h4[r, s] += cb * gk[r] * gk[s]
        if not psd:
            # cb * dk * Hess(kappa)
            n7 = n5 * n2
            dc = (wy, -wx, -vy, vx)
            dm = (-3.0 * vx / n5, -3.0 * vy / n5, 0.0, 0.0)  # grad of n^-3
            e = cb * dk
            for r in range(4):
                for s in range(4):
                    h4[r, s] += e * (dc[r] * dm[s] + dm[r] * dc[s])
            h4[0, 3] += e / n3
            h4[3, 0] += e / n3
            h4[1, 2] -= e / n3
            h4[2, 1] -= e / n3
            h4[0, 0] += e * c * (-3.0 / n5 + 15.0 * vx * vx / n7)
            h4[1, 1] += e * c * (-3.0 / n5 + 15.0 * vy * vy / n7)
            h4[0, 1] += e * c * 15.0 * vx * vy / n7
            h4[1, 0] += e * c * 15.0 * vx * vy / n7
        # assemble: H[(a,d),(b,e)] = sum_{s,t} bl[s,a] bl[t,b] h4[2s+d, 2t+e]
        for ja in range(pp1):
            for d in range(2):
                r = 2 * (f + ja) + d
                for jb in range(ja + 1):
                    for e2 in range(2):
                        col = 2 * (f + jb) + e2
                        if col > r:
                            continue
                        val = 0.0
                        for s in range(2):
                            for t2 in range(2):
                                val += bl[s, ja] * bl[t2, jb] * h4[2 * s + d, 2 * t2 + e2]
                        band[r, r - col] += val
    return energy


@njit(cache=True)
def spring_energy(x, att_first, att_b0, centres, k, fmax, grad, band, want_hess):
    """Saturated springs (Huber potential) pulling attachment points toward ``centres``.

    Point p_r = Σ_j att_b0[r, j] x_{att_first[r] + j}; with d = |p_r − centre_r| and d0 = fmax/k the
    energy is ½ k d² for d ≤ d0 and fmax (d − d0/2) beyond: the force is −k (p − centre), its norm
    capped at fmax. ``k`` and ``fmax`` are per attachment.
    """
    nr, pp1 = att_b0.shape
    energy = 0.0
    for r in range(nr):
        f = att_first[r]
        px = py = 0.0
        for j in range(pp1):
            px += att_b0[r, j] * x[2 * (f + j)]
            py += att_b0[r, j] * x[2 * (f + j) + 1]
        dx = px - centres[r, 0]
        dy = py - centres[r, 1]
        d = np.sqrt(dx * dx + dy * dy)
        d0 = fmax[r] / k[r]
        if d <= d0:
            energy += 0.5 * k[r] * d * d
            gx, gy = k[r] * dx, k[r] * dy
            hxx, hxy, hyy = k[r], 0.0, k[r]
        else:
            energy += fmax[r] * (d - 0.5 * d0)
            ux, uy = dx / d, dy / d
            gx, gy = fmax[r] * ux, fmax[r] * uy
            s = fmax[r] / d
            hxx, hxy, hyy = s * (1.0 - ux * ux), -s * ux * uy, s * (1.0 - uy * uy)
        for j in range(pp1):
            i = f + j
            grad[2 * i] += att_b0[r, j] * gx
            grad[2 * i + 1] += att_b0[r, j] * gy
        if not want_hess:
            continue
        for ja in range(pp1):
            for jb in range(ja + 1):
                bb = att_b0[r, ja] * att_b0[r, jb]
                ra, rb = 2 * (f + ja), 2 * (f + jb)
                band[ra, ra - rb] += bb * hxx
                band[ra + 1, ra + 1 - rb - 1] += bb * hyy
                band[ra + 1, ra + 1 - rb] += bb * hxy
                if ja != jb:
                    band[ra, ra - rb - 1] += bb * hxy
    return energy


@njit(cache=True)
def potential(
    x,
    first,
    b1,
    b2,
    ws,
    a0,
    k0,
    ES,
    EI,
    f_ext,
    att_first,
    att_b0,
    centres,
    k,
    fmax,
    grad,
    band,
    want_hess,
    psd,
):
    """Total potential Π = internal + springs − f_ext·x; gradient into grad, Hessian into band."""
    grad[:] = 0.0
    if want_hess:
        band[:, :] = 0.0
    e = internal_energy(x, first, b1, b2, ws, a0, k0, ES, EI, grad, band, want_hess, psd)
    e += spring_energy(x, att_first, att_b0, centres, k, fmax, grad, band, want_hess)
    for r in range(x.shape[0]):
        e -= f_ext[r] * x[r]
        grad[r] -= f_ext[r]
    return e
