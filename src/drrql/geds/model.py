"""A 2-D Geometrically Exact Dynamic Spline (GEDS) hose (Theetten, Grisoni, Andriot, Barsky 2008).

The centreline is a clamped uniform B-spline q(u) = Σ_i b_i(u) q_i, u ∈ [0, 1]
(:mod:`drrql.geds.spline`; degree and number of control points configurable). Its rest state is a
straight line of length ℓ parametrized by arc length (control points at the Greville abscissae),
so |r'_0(u)| = ℓ and κ0 = 0 (another rest shape may be given). In 2-D there is no twist; the
energies are (docs/spec.md §4.2)

* kinetic ½ ∫ μ |q̇|² ds = ½ q̇ᵀ M q̇ with the constant banded mass matrix M_ij = μ ∫ b_i b_j ds;
* stretching ½ ES ∫ ε² ds, ε = 1 − |r'| / |r'_0| (so −ε is the engineering strain);
* bending ½ EI ∫ (κ − κ0)² ds, κ = (x'y'' − y'x'') / |r'|³;
* gravity −∫ μ g·q ds and constant point loads −F·q(u_F);
* robots: attachment points p_r = q(u_r) pulled toward commanded positions by spring-dampers
  F = −k (p − target) − c ṗ whose norm is capped at F_max;

all integrals over the rest arc length s by Gauss–Legendre quadrature (``n_gauss`` points per knot
span). The generalized forces are the analytic negative gradients (:mod:`drrql.geds.kernels`). The
source end is held: the first control point (``n_clamped = 1``, a pin) or the first two (``2``, a
clamp that also fixes the tangent) are removed from the unknowns. Damping is Rayleigh,
C = α M + β K (K the stiffness at the start of the step).

Integrators: backward (implicit) Euler with a Newton solve on a banded Cholesky factorization
(stable at dt = 1 ms and far beyond; dissipative), and velocity Verlet (symplectic, conditionally
stable, for energy-conservation checks). A quasi-static solve minimizes the potential directly.

Units: SI throughout (m, kg, s, N). On the grid one cell is ``cell`` = 0.5 m (see
:mod:`drrql.geds.env`), so the paper's hose of N = 4 segments of L = 4 cells is ℓ = 8 m.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from . import energy, kernels, spline


@dataclass(frozen=True)
class HoseParams:
    """Physical and numerical parameters of a GEDS hose (SI units)."""

    length: float = 8.0
    """Rest length ℓ in m (default: 4 segments of 4 cells of 0.5 m)."""
    diameter: float = 0.05
    """Outer diameter d in m; the cross-section is taken as a solid disc (a filled hose)."""
    mu: float = 0.5
    """Mass per unit length μ in kg/m (water-filled garden hose: about 0.5)."""
    youngs: float = 1.0e7
    """Young's modulus E in Pa (rubber-like, 10 MPa)."""
    ES: float | None = None
    """Axial stiffness in N; None: E·π d²/4 (≈ 1.96e4 N with the defaults)."""
    EI: float | None = None
    """Bending stiffness in N·m²; None: E·π d⁴/64 (≈ 3.07 N·m² with the defaults)."""
    gravity: tuple[float, float] = (0.0, 0.0)
    """Gravity in m/s² in the plane of the model; (0, 0) for a hose lying on the floor, (0, −9.81)
    for a vertical plane."""
    alpha: float = 1.0
    """Mass-proportional (viscous) Rayleigh damping α in 1/s."""
    beta: float = 0.0
    """Stiffness-proportional Rayleigh damping β in s."""
    n_ctrl: int = 16
    """Number of control points (8 … 32 are sensible)."""
    degree: int = 3
    """B-spline degree (3: cubic)."""
    n_gauss: int = 5
    """Gauss–Legendre points per knot span (5 … 10)."""
    n_clamped: int = 1
    """Control points held at the source: 1 pins the end, 2 also clamps its tangent."""
    pieces: int = 1
    """Equal pieces joined by C0 hinges at u = k / pieces (:func:`spline.jointed_knots`): the
    tangent may turn there, as where a robot's swivel clamp holds the hose. 1: one smooth (C²)
    curve. With pieces > 1, ``n_ctrl`` must be pieces · (spans per piece + degree − 1) + 1."""
    robot_k: float = 2.0e4
    """Robot spring stiffness k in N/m."""
    robot_c: float = 2.0e3
    """Robot damper c in N·s/m."""
    robot_fmax: float = 1.0e3
    """Bound on each robot's force |F| ≤ F_max in N."""

    def __post_init__(self) -> None:
        for name in ("length", "diameter", "mu", "youngs", "robot_k", "robot_fmax"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("alpha", "beta", "robot_c"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if self.degree < 2:
            raise ValueError("degree must be >= 2 (bending needs r'')")
        if self.n_ctrl < self.degree + 1:
            raise ValueError(f"n_ctrl must be >= degree + 1, got {self.n_ctrl}")
        if self.n_clamped not in (0, 1, 2):
            raise ValueError(f"n_clamped must be 0, 1 or 2, got {self.n_clamped}")
        if self.pieces < 1:
            raise ValueError(f"pieces must be >= 1, got {self.pieces}")
        spline.spans_for(self.n_ctrl, self.pieces, self.degree)  # raises if n_ctrl does not fit

    @property
    def knots(self) -> np.ndarray:
        """The knot vector: clamped uniform, with C0 hinges between ``pieces`` equal pieces."""
        if self.pieces == 1:
            return spline.clamped_knots(self.n_ctrl, self.degree)
        m = spline.spans_for(self.n_ctrl, self.pieces, self.degree)
        return spline.jointed_knots(self.pieces, m, self.degree)

    @property
    def span_length(self) -> float:
        """Rest length of one knot span (m)."""
        return self.length / (len(np.unique(self.knots)) - 1)

    @property
    def axial_stiffness(self) -> float:
        """ES in N."""
        return self.ES if self.ES is not None else self.youngs * math.pi * self.diameter**2 / 4

    @property
    def bending_stiffness(self) -> float:
        """EI in N·m²."""
        return self.EI if self.EI is not None else self.youngs * math.pi * self.diameter**4 / 64

    def replace(self, **changes) -> HoseParams:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


class GedsHose:
    """A GEDS hose: state (control points and velocities), robots, integrators, static solve.

    Parameters
    ----------
    params:
        :class:`HoseParams`.
    source:
        Position of the held end (m); the rest line runs from there along ``direction``.
    direction:
        Unit direction of the straight rest state (default +x).
    robot_u:
        Arc parameters u_r ∈ [0, 1] of the robots' attachment points (the tip is u = 1).
    rest:
        Optional rest control points (n_ctrl, 2); default the straight arc-length line.
    """

    def __init__(
        self,
        params: HoseParams | None = None,
        source: tuple[float, float] = (0.0, 0.0),
        direction: tuple[float, float] = (1.0, 0.0),
        robot_u: tuple[float, ...] = (),
        rest: np.ndarray | None = None,
    ) -> None:
        self.params = p = params or HoseParams()
        self.knots = p.knots
        self._sampling_basis: dict[tuple[int, int], np.ndarray] = {}  # see points()
        self.quad = spline.gauss_tables(self.knots, p.degree, p.n_gauss)
        d = np.asarray(direction, dtype=np.float64)
        d = d / np.linalg.norm(d)
        xi = spline.greville(self.knots, p.degree)
        if rest is None:
            rest = np.asarray(source, dtype=np.float64) + p.length * xi[:, None] * d[None, :]
        self.rest = np.array(rest, dtype=np.float64).reshape(p.n_ctrl, 2)
        q = self.quad
        v = self._interp(self.rest.ravel(), q.b1)
        w = self._interp(self.rest.ravel(), q.b2)
        self.a0 = np.hypot(v[:, 0], v[:, 1])
        self.k0 = (v[:, 0] * w[:, 1] - v[:, 1] * w[:, 0]) / self.a0**3
        self.ws = q.w * self.a0  # rest arc-length weights
        self.ES = p.axial_stiffness
        self.EI = p.bending_stiffness
        # mass matrix (scalar band over control points, expanded to the interleaved coordinates)
        n, pp = p.n_ctrl, p.degree
        m_s = np.zeros((n, n))
        lump = np.zeros(n)
        for k in range(len(q.u)):
            idx = q.first[k] + np.arange(pp + 1)
            m_s[np.ix_(idx, idx)] += p.mu * self.ws[k] * np.outer(q.b0[k], q.b0[k])
            lump[idx] += p.mu * self.ws[k] * q.b0[k]
        self.mass_matrix_cp = m_s
        kd = 2 * pp + 1
        self.mband = np.zeros((2 * n, kd + 1))
        for i in range(n):
            for j in range(max(0, i - pp), i + 1):
                for dd in range(2):
                    self.mband[2 * i + dd, 2 * (i - j)] = m_s[i, j]
        self.f_gravity = (lump[:, None] * np.asarray(p.gravity, dtype=np.float64)[None, :]).ravel()
        self.f_load = np.zeros(2 * n)
        self.fixed = np.zeros(2 * n, dtype=np.bool_)
        self.fixed[: 2 * p.n_clamped] = True
        # robots
        self.set_robots(robot_u)
        self.x = self.rest.ravel().copy()
        self.v = np.zeros(2 * n)
        self.time = 0.0
        self.newton_iterations = 0

    # ----------------------------------------------------------------- set-up
    def _interp(self, x: np.ndarray, b: np.ndarray, first: np.ndarray | None = None) -> np.ndarray:
        first = self.quad.first if first is None else first
        pts = x.reshape(-1, 2)
        out = np.zeros((len(first), 2))
        for j in range(b.shape[1]):
            out += b[:, j : j + 1] * pts[first + j]
        return out

    def set_robots(self, robot_u) -> None:
        """Attach robots at arc parameters ``robot_u``; their targets start where they hold."""
        u = np.asarray(robot_u, dtype=np.float64).reshape(-1)
        if np.any((u < 0) | (u > 1)):
            raise ValueError(f"robot parameters must lie in [0, 1], got {u}")
        t = spline.tables_at(u, self.knots, self.params.degree)
        self.robot_u = u
        self.att_first, self.att_b0 = t.first, t.b0
        nr = len(u)
        p = self.params
        self.robot_k = np.full(nr, p.robot_k)
        self.robot_c = np.full(nr, p.robot_c)
        self.robot_fmax = np.full(nr, p.robot_fmax)
        x = self.x if hasattr(self, "x") else self.rest.ravel()
        self.targets = self._interp(x, self.att_b0, self.att_first) if nr else np.zeros((0, 2))

    def point_load(self, u: float, force: tuple[float, float]) -> None:
        """Add a constant force (N) applied at arc parameter u (generalized f_i = b_i(u) F)."""
        t = spline.tables_at(np.array([u]), self.knots, self.params.degree)
        for j in range(self.params.degree + 1):
            i = t.first[0] + j
            self.f_load[2 * i : 2 * i + 2] += t.b0[0, j] * np.asarray(force, dtype=np.float64)

    def fix_points(self, indices, positions=None) -> None:
        """Hold control points ``indices`` (optionally moving them to ``positions`` first)."""
        for k, i in enumerate(np.atleast_1d(indices)):
            if positions is not None:
                self.x[2 * i : 2 * i + 2] = np.asarray(positions, dtype=np.float64).reshape(-1, 2)[
                    k
                ]
            self.fixed[2 * i : 2 * i + 2] = True
            self.v[2 * i : 2 * i + 2] = 0.0

    @property
    def f_ext(self) -> np.ndarray:
        """Constant generalized external force: gravity plus point loads (2 n,)."""
        return self.f_gravity + self.f_load

    @property
    def ctrl(self) -> np.ndarray:
        """Control points (n_ctrl, 2), a view of the state."""
        return self.x.reshape(-1, 2)

    # --------------------------------------------------------------- physics
    def _pot_args(self, k=None, centres=None):
        q = self.quad
        return (q.first, q.b1, q.b2, self.ws, self.a0, self.k0, self.ES, self.EI)

    def potential(self, x: np.ndarray | None = None, hessian: bool = False, psd: bool = False):
        """(Π, ∇Π[, banded Hessian]) at x (default the current state); robots as springs."""
        x = self.x if x is None else np.asarray(x, dtype=np.float64)
        m = len(x)
        grad = np.zeros(m)
        band = np.zeros((m, 2 * self.params.degree + 2))
        e = energy.potential(
            x, *self._pot_args(), self.f_ext, self.att_first, self.att_b0, self.targets,
            self.robot_k, self.robot_fmax, grad, band, hessian, psd,
        )  # fmt: skip
        return (e, grad, band) if hessian else (e, grad)

    def energies(self) -> dict[str, float]:
        """Kinetic, stretching, bending, external (gravity and loads) and spring energies (J)."""
        m = len(self.x)
        g, b = np.zeros(m), np.zeros((1, 1))
        q = self.quad
        stretch = energy.internal_energy(
            self.x, q.first, q.b1, q.b2, self.ws, self.a0, self.k0, self.ES, 0.0, g, b, False, False
        )
        bend = energy.internal_energy(
            self.x, q.first, q.b1, q.b2, self.ws, self.a0, self.k0, 0.0, self.EI, g, b, False, False
        )
        spring = energy.spring_energy(
            self.x, self.att_first, self.att_b0, self.targets, self.robot_k, self.robot_fmax, g, b,
            False,
        )  # fmt: skip
        mv = np.zeros(m)
        kernels.band_matvec(self.mband, self.v, mv)
        kin = 0.5 * float(self.v @ mv)
        ext = -float(self.f_ext @ self.x)
        return {
            "kinetic": kin,
            "stretching": stretch,
            "bending": bend,
            "external": ext,
            "springs": spring,
            "total": kin + stretch + bend + ext + spring,
        }

    def step(self, dt: float = 1e-3, n_steps: int = 1, tol: float = 1e-10, max_iter: int = 20):
        """Advance ``n_steps`` implicit-Euler steps of ``dt`` seconds; returns Newton iterations."""
        p = self.params
        q = self.quad
        it = kernels.implicit_euler(
            self.x, self.v, int(n_steps), float(dt), self.mband, p.alpha, p.beta, q.first, q.b1,
            q.b2, self.ws, self.a0, self.k0, self.ES, self.EI, self.f_ext, self.fixed,
            self.att_first, self.att_b0, self.targets, self.robot_k, self.robot_c,
            self.robot_fmax, tol * p.length, max_iter,
        )  # fmt: skip
        self.time += n_steps * dt
        self.newton_iterations += it
        return it

    def mass_cholesky(self) -> np.ndarray:
        """Banded Cholesky factor of M with the fixed coordinates removed."""
        mb = self.mband.copy()
        kernels.apply_fixed(mb, np.zeros(len(self.x)), self.fixed)
        if not kernels.band_cholesky(mb):
            raise RuntimeError("mass matrix not positive definite")
        return mb

    def step_verlet(self, dt: float, n_steps: int = 1, mchol: np.ndarray | None = None) -> None:
        """Advance by velocity Verlet (undamped, symplectic; needs dt below the stability limit)."""
        mchol = self.mass_cholesky() if mchol is None else mchol
        q = self.quad
        kernels.verlet(
            self.x, self.v, int(n_steps), float(dt), mchol, q.first, q.b1, q.b2, self.ws, self.a0,
            self.k0, self.ES, self.EI, self.f_ext, self.fixed, self.att_first, self.att_b0,
            self.targets, self.robot_k, self.robot_fmax,
        )  # fmt: skip
        self.time += n_steps * dt

    def settle(self, dt: float = 1e-3, max_time: float = 10.0, v_tol: float = 1e-4,
               chunk: int = 50) -> float:  # fmt: skip
        """Step until the largest control-point speed is below ``v_tol`` m/s; returns time used."""
        t0 = self.time
        while self.time - t0 < max_time:
            self.step(dt, chunk)
            if np.abs(self.v).max() < v_tol:
                break
        return self.time - t0

    def solve_static(
        self, tol: float = 1e-7, max_iter: int = 500, max_step: float | None = None
    ) -> tuple[int, float]:
        """Quasi-static mode: move to the minimum of the potential (velocities set to zero).

        Robots act as (saturated) springs toward their targets. ``tol`` (N) is on the largest free
        generalized-force entry; ``max_step`` (m, default a quarter of a knot span's rest length)
        caps each Newton update. Returns (iterations, residual in N).
        """
        q = self.quad
        if max_step is None:
            max_step = 0.25 * self.params.span_length
        it, g = kernels.static_solve(
            self.x, q.first, q.b1, q.b2, self.ws, self.a0, self.k0, self.ES, self.EI, self.f_ext,
            self.fixed, self.att_first, self.att_b0, self.targets, self.robot_k, self.robot_fmax,
            float(tol), int(max_iter), float(max_step),
        )  # fmt: skip
        self.v[:] = 0.0
        return int(it), float(g)

    # ------------------------------------------------------------- read-outs
    def points(self, n: int = 200, der: int = 0) -> np.ndarray:
        """Centreline (or its derivative) sampled at ``n`` equally spaced parameters, (n, 2).

        The sampling basis depends only on (n, der) and the knots, so it is built once and kept
        (the read-outs sample the hose after every move)."""
        basis = self._sampling_basis.get((n, der))
        if basis is None:
            us = np.linspace(0.0, 1.0, n)
            basis = spline.basis_matrix(us, self.knots, self.params.degree, der)
            self._sampling_basis[(n, der)] = basis
        return basis @ self.ctrl

    def point_at(self, u) -> np.ndarray:
        """q(u) for an array of parameters, (len(u), 2)."""
        us = np.atleast_1d(np.asarray(u, dtype=np.float64))
        return spline.basis_matrix(us, self.knots, self.params.degree) @ self.ctrl

    def robot_points(self) -> np.ndarray:
        """Where the robots hold the hose now, (n_robots, 2)."""
        if len(self.robot_u) == 0:
            return np.zeros((0, 2))
        return self._interp(self.x, self.att_b0, self.att_first)

    def stretch(self) -> np.ndarray:
        """Engineering strain |r'|/|r'_0| − 1 at the quadrature points (positive when stretched)."""
        v = self._interp(self.x, self.quad.b1)
        return np.hypot(v[:, 0], v[:, 1]) / self.a0 - 1.0

    def arc_length(self) -> float:
        """Current length of the centreline (m), by the quadrature."""
        v = self._interp(self.x, self.quad.b1)
        return float(np.sum(self.quad.w * np.hypot(v[:, 0], v[:, 1])))
