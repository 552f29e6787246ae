"""Compiled solvers of the GEDS hose (docs/spec.md §4.4): banded linear algebra, implicit Euler
with Newton, velocity Verlet and the quasi-static Newton solve, over the energies of
:mod:`.energy` (whose module docstring gives the conventions: flat coordinates, lower-banded
symmetric matrices ``band[r, k] = A[r, r − k]``, ``fixed`` coordinates held in place).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .energy import potential

#: True and False as numba's non-literal booleans: the literals would compile the energy
#: functions once more for each combination of the flags they are passed (docs/spec.md §5.3).
TRUE, FALSE = np.bool_(True), np.bool_(False)


@njit(cache=True)
def band_matvec(band, x, out):
    """out = A x for the symmetric banded A."""
    m, kdp1 = band.shape
    out[:] = 0.0
    for r in range(m):
        out[r] += band[r, 0] * x[r]
        for k in range(1, kdp1):
            c = r - k
            if c < 0:
                break
            out[r] += band[r, k] * x[c]
            out[c] += band[r, k] * x[r]


@njit(cache=True)
def apply_fixed(band, rhs, fixed):
    """Replace the rows and columns of fixed coordinates by the identity and their rhs by 0."""
    m, kdp1 = band.shape
    for r in range(m):
        if not fixed[r]:
            continue
        rhs[r] = 0.0
        band[r, :] = 0.0
        band[r, 0] = 1.0
        for k in range(1, kdp1):
            if r + k < m:
                band[r + k, k] = 0.0


@njit(cache=True)
def band_cholesky(band):
    """In-place banded Cholesky A = L Lᵀ (L in the same storage); False if A is not SPD."""
    m, kdp1 = band.shape
    kd = kdp1 - 1
    for j in range(m):
        s = band[j, 0]
        for k in range(max(0, j - kd), j):
            s -= band[j, j - k] ** 2
        if s <= 0.0:
            return False
        ljj = np.sqrt(s)
        band[j, 0] = ljj
        for i in range(j + 1, min(m, j + kd + 1)):
            s = band[i, i - j]
            for k in range(max(0, i - kd), j):
                s -= band[i, i - k] * band[j, j - k]
            band[i, i - j] = s / ljj
    return True


@njit(cache=True)
def band_solve(chol, b):
    """Solve L Lᵀ x = b in place (b becomes x), L from :func:`band_cholesky`."""
    m, kdp1 = chol.shape
    kd = kdp1 - 1
    for i in range(m):
        s = b[i]
        for k in range(max(0, i - kd), i):
            s -= chol[i, i - k] * b[k]
        b[i] = s / chol[i, 0]
    for i in range(m - 1, -1, -1):
        s = b[i]
        for r in range(i + 1, min(m, i + kd + 1)):
            s -= chol[r, r - i] * b[r]
        b[i] = s / chol[i, 0]


@njit(cache=True)
def implicit_euler(
    x,
    v,
    n_steps,
    dt,
    mband,
    alpha,
    beta,
    first,
    b1,
    b2,
    ws,
    a0,
    k0,
    ES,
    EI,
    f_ext,
    fixed,
    att_first,
    att_b0,
    targets,
    k,
    c,
    fmax,
    tol,
    max_iter,
):
    """``n_steps`` backward-Euler steps in place; returns the total number of Newton iterations.

        Each step solves, for x⁺ (v⁺ = (x⁺ − x)/dt),
        M (x⁺ − x − dt v)/dt² + C (x⁺ − x)/dt + ∇Π(x⁺) = 0, C = α M + β K(x),
        by Newton iterations with the exact Hessian (the PSD one where the Newton matrix is not
    positive definite) and backtracking on the incremental potential
    Φ(x⁺) = ½ |x⁺ − x − dt v|²_M / dt² + ½ (x⁺ − x)ᵀ C (x⁺ − x) / dt + Π(x⁺), until the
        largest update is below ``tol`` (metres) or ``max_iter``. Robot r's bounded spring-damper force
        F = sat(−k (p − target) − c ṗ, fmax), with ṗ = (p⁺ − p)/dt, is exactly a saturated spring of
        stiffness k + c/dt toward (k target + (c/dt) p)/(k + c/dt): the damper is implicit too.
    """
    m = x.shape[0]
    nr, pp1 = att_b0.shape
    kdp1 = mband.shape[1]
    grad = np.zeros(m)
    band = np.zeros((m, kdp1))
    kn = np.zeros((m, kdp1))
    a_const = np.zeros((m, kdp1))
    rhs = np.zeros(m)
    mv = np.zeros(m)
    tmp = np.zeros(m)
    xn = np.zeros(m)
    kk = np.zeros(nr)
    centres = np.zeros((nr, 2))
    scratch_g = np.zeros(m)
    xt = np.zeros(m)
    bt = np.zeros((1, 1))
    total_it = 0
    for _ in range(n_steps):
        xn[:] = x
        # damping matrix pieces
        if beta > 0.0:
            potential(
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
                targets,
                k,
                fmax,
                scratch_g,
                kn,
                TRUE,
                TRUE,
            )
        a_const[:, :] = (1.0 / (dt * dt) + alpha / dt) * mband + (beta / dt) * kn
        band_matvec(mband, v, mv)  # M v
        for r in range(nr):
            f = att_first[r]
            px = py = 0.0
            for j in range(pp1):
                px += att_b0[r, j] * x[2 * (f + j)]
                py += att_b0[r, j] * x[2 * (f + j) + 1]
            kk[r] = k[r] + c[r] / dt
            centres[r, 0] = (k[r] * targets[r, 0] + c[r] / dt * px) / kk[r]
            centres[r, 1] = (k[r] * targets[r, 1] + c[r] / dt * py) / kk[r]
        for r in range(m):
            if not fixed[r]:
                x[r] = xn[r] + dt * v[r]
        for _it in range(max_iter):
            total_it += 1
            for attempt in range(2):
                psd = attempt == 1
                e = potential(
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
                    kk,
                    fmax,
                    grad,
                    band,
                    TRUE,
                    psd,
                )
                for r in range(m):
                    tmp[r] = x[r] - xn[r]
                band_matvec(a_const, tmp, rhs)
                phi = e
                for r in range(m):
                    phi += 0.5 * tmp[r] * rhs[r] - tmp[r] * mv[r] / dt
                    rhs[r] = -(rhs[r] - mv[r] / dt + grad[r])
                band += a_const
                apply_fixed(band, rhs, fixed)
                if band_cholesky(band):
                    break
                if psd:
                    raise RuntimeError("implicit Euler: Newton matrix not positive definite")
            for r in range(m):
                grad[r] = -rhs[r]  # the residual, fixed coordinates zeroed
            band_solve(band, rhs)
            slope = 0.0
            for r in range(m):
                slope -= rhs[r] * grad[r]
            # backtracking on the incremental potential Φ (its gradient is the residual)
            t = 1.0
            for _ls in range(30):
                for r in range(m):
                    xt[r] = x[r] + t * rhs[r]
                    tmp[r] = xt[r] - xn[r]
                et = potential(
                    xt,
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
                    kk,
                    fmax,
                    scratch_g,
                    bt,
                    FALSE,
                    FALSE,
                )
                band_matvec(a_const, tmp, scratch_g)
                for r in range(m):
                    et += 0.5 * tmp[r] * scratch_g[r] - tmp[r] * mv[r] / dt
                if et <= phi + 1e-4 * t * slope or t < 1e-6:
                    break
                t *= 0.5
            step = 0.0
            for r in range(m):
                x[r] = xt[r]
                step = max(step, abs(t * rhs[r]))
            if step < tol:
                break
        for r in range(m):
            v[r] = 0.0 if fixed[r] else (x[r] - xn[r]) / dt
    return total_it


@njit(cache=True)
def verlet(
    x,
    v,
    n_steps,
    dt,
    mchol,
    first,
    b1,
    b2,
    ws,
    a0,
    k0,
    ES,
    EI,
    f_ext,
    fixed,
    att_first,
    att_b0,
    targets,
    k,
    fmax,
):
    """Velocity Verlet (symplectic for the constant mass matrix) without damping, in place.

    ``mchol`` is the Cholesky factor of M with the fixed coordinates removed. Robots act only
    through their (conservative) saturated springs; no damper.
    """
    m = x.shape[0]
    grad = np.zeros(m)
    band = np.zeros((1, 1))
    acc = np.zeros(m)
    potential(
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
        targets,
        k,
        fmax,
        grad,
        band,
        FALSE,
        FALSE,
    )
    for r in range(m):
        acc[r] = 0.0 if fixed[r] else -grad[r]
    band_solve(mchol, acc)
    for _ in range(n_steps):
        for r in range(m):
            v[r] += 0.5 * dt * acc[r]
            x[r] += dt * v[r]
        potential(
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
            targets,
            k,
            fmax,
            grad,
            band,
            FALSE,
            FALSE,
        )
        for r in range(m):
            acc[r] = 0.0 if fixed[r] else -grad[r]
        band_solve(mchol, acc)
        for r in range(m):
            v[r] += 0.5 * dt * acc[r]


@njit(cache=True)
def static_solve(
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
    fixed,
    att_first,
    att_b0,
    targets,
    k,
    fmax,
    tol,
    max_iter,
    max_step,
):
    """Minimize Π over the free coordinates by damped Newton, in place.

        Each iteration tries the exact Hessian, falls back to the PSD one (and then to a shifted one)
        when it is not positive definite, and backtracks until Π decreases (Armijo). Stops when the
        largest free gradient entry is below ``tol`` (newtons), or when no step decreases Π any more
    (the round-off floor, about 1e-9 of the largest force) or its steps fall below 1e-12 m. A Newton step moving any coordinate by
    more than ``max_step`` (m) is scaled down to it (a simple trust region: full steps from far-off
    guesses can land in spurious equilibria of a coarse spline). Returns (iterations, max |∇Π|).
    """
    m = x.shape[0]
    kdp1 = 2 * b1.shape[1]
    grad = np.zeros(m)
    band = np.zeros((m, kdp1))
    rhs = np.zeros(m)
    xt = np.zeros(m)
    gt = np.zeros(m)
    bt = np.zeros((1, 1))
    gnorm = 0.0
    it = 0
    for it in range(1, max_iter + 1):
        e = potential(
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
            targets,
            k,
            fmax,
            grad,
            band,
            TRUE,
            FALSE,
        )
        gnorm = 0.0
        for r in range(m):
            if not fixed[r]:
                gnorm = max(gnorm, abs(grad[r]))
        if gnorm < tol:
            return it - 1, gnorm
        ok = False
        for attempt in range(4):
            if attempt == 1:
                potential(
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
                    targets,
                    k,
                    fmax,
                    gt,
                    band,
                    TRUE,
                    TRUE,
                )
            if attempt >= 2:
                dmax = 0.0
                for r in range(m):
                    dmax = max(dmax, band[r, 0])
                shift = dmax * 10.0 ** (-10 + 3 * attempt)
                potential(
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
                    targets,
                    k,
                    fmax,
                    gt,
                    band,
                    TRUE,
                    TRUE,
                )
                for r in range(m):
                    band[r, 0] += shift
            for r in range(m):
                rhs[r] = -grad[r]
            apply_fixed(band, rhs, fixed)
            if band_cholesky(band):
                band_solve(band, rhs)
                slope = 0.0
                for r in range(m):
                    slope += rhs[r] * grad[r]
                if slope < 0.0:
                    ok = True
                    break
        if not ok:
            break
        big = 0.0
        xmax = 0.0
        for r in range(m):
            big = max(big, abs(rhs[r]))
            xmax = max(xmax, abs(x[r]))
        t = 1.0 if big <= max_step else max_step / big
        for _ls in range(40):
            for r in range(m):
                xt[r] = x[r] + t * rhs[r]
            et = potential(
                xt,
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
                targets,
                k,
                fmax,
                gt,
                bt,
                FALSE,
                FALSE,
            )
            if et <= e + 1e-4 * t * slope:
                break
            t *= 0.5
        if t < 1e-9 or t * big < 1e-12 * (1.0 + xmax):  # at the round-off floor
            x[:] = xt
            return it, gnorm
        x[:] = xt
    return it, gnorm
