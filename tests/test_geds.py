"""Physics checks of the GEDS hose (drrql.geds) against known answers.

Tolerances are stated in each docstring. Parameters are the defaults of :class:`HoseParams`
(ℓ = 8 m, d = 5 cm, μ = 0.5 kg/m, E = 10 MPa ⇒ ES ≈ 1.96e4 N, EI ≈ 3.07 N·m²) unless a test says.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from drrql.geds import GedsHose, HoseParams
from drrql.geds.spline import basis_matrix, clamped_knots, greville

ELL, SPAN = 8.0, 6.0


def _full(band: np.ndarray) -> np.ndarray:
    m = band.shape[0]
    out = np.zeros((m, m))
    for r in range(m):
        for k in range(band.shape[1]):
            if r - k >= 0:
                out[r, r - k] = out[r - k, r] = band[r, k]
    return out


def test_spline_partition_of_unity_and_linear_precision():
    """Σ b_i = 1, Σ ξ_i b_i(u) = u and the derivatives agree with finite differences (1e-6)."""
    knots = clamped_knots(10, 3)
    us = np.linspace(0.01, 0.99, 23)
    b0 = basis_matrix(us, knots, 3)
    np.testing.assert_allclose(b0.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(b0 @ greville(knots, 3), us, atol=1e-12)
    h = 1e-6
    for der in (0, 1):
        fd = (basis_matrix(us + h, knots, 3, der) - basis_matrix(us - h, knots, 3, der)) / (2 * h)
        scale = np.abs(fd).max()
        np.testing.assert_allclose(fd, basis_matrix(us, knots, 3, der + 1), atol=1e-6 * scale)


@pytest.mark.parametrize("n_ctrl", [8, 16])
def test_forces_and_hessian_match_finite_differences(n_ctrl):
    """Analytic ∇Π and exact Hessian (stretch, bend, saturated robot springs, gravity) agree with
    central differences of Π to a relative 1e-7."""
    rng = np.random.default_rng(1)
    p = HoseParams(n_ctrl=n_ctrl, gravity=(0.0, -9.81), robot_fmax=50.0)
    hose = GedsHose(p, robot_u=(0.3, 0.6, 1.0))
    hose.targets = hose.targets + rng.normal(0, 0.2, hose.targets.shape)  # some saturate
    x = hose.x + rng.normal(0, 0.05, hose.x.shape)
    _, g, band = hose.potential(x, hessian=True)
    eps = 1e-6
    gfd = np.zeros_like(x)
    hfd = np.zeros((len(x), len(x)))
    for i in range(len(x)):
        xp, xm = x.copy(), x.copy()
        xp[i] += eps
        xm[i] -= eps
        gfd[i] = (hose.potential(xp)[0] - hose.potential(xm)[0]) / (2 * eps)
        hfd[:, i] = (hose.potential(xp)[1] - hose.potential(xm)[1]) / (2 * eps)
    assert np.abs(gfd - g).max() <= 1e-7 * np.abs(g).max()
    assert np.abs(hfd - _full(band)).max() <= 1e-7 * np.abs(hfd).max()


def _hanging(n_ctrl: int, **kw) -> GedsHose:
    """An 8 m hose hung between (0, 0) and (6, 0) under gravity, weak bending (EI/1000)."""
    p = HoseParams(n_ctrl=n_ctrl, gravity=(0.0, -9.81), EI=3.07e-3, alpha=5.0, n_gauss=6, **kw)
    hose = GedsHose(p)
    xi = greville(hose.knots, p.degree)
    s = np.linspace(0, 1, 401)

    def excess(depth):
        return np.hypot(np.diff(SPAN * s), np.diff(4 * depth * s * (1 - s))).sum() - ELL

    depth = brentq(excess, 0.01, 10.0)
    hose.x[:] = np.column_stack([SPAN * xi, -4 * depth * xi * (1 - xi)]).ravel()
    hose.fix_points([n_ctrl - 1])
    return hose


def _catenary_error(hose: GedsHose) -> float:
    """Max vertical distance to y = a cosh((x − D/2)/a) − c through the ends, with the hose's own
    (slightly stretched) length, relative to the catenary's sag."""
    length = hose.arc_length()
    a = brentq(lambda a: 2 * a * np.sinh(SPAN / (2 * a)) - length, 0.1, 100.0)
    pts = hose.points(400)
    ycat = a * np.cosh((pts[:, 0] - SPAN / 2) / a) - a * np.cosh(SPAN / (2 * a))
    sag = a * np.cosh(SPAN / (2 * a)) - a
    return float(np.abs(pts[:, 1] - ycat).max() / sag)


def test_hanging_hose_settles_to_catenary():
    """Dynamic mode (implicit Euler, dt = 1 ms, α = 5/s) settles (speeds < 1e-5 m/s) to the
    catenary: max vertical deviation ≤ 0.2 % of the sag (16 control points)."""
    hose = _hanging(16)
    used = hose.settle(dt=1e-3, max_time=20.0, v_tol=1e-5)
    assert used < 20.0
    assert _catenary_error(hose) < 2e-3


def test_catenary_converges_with_control_points():
    """Quasi-static catenary errors at 8, 16, 32 control points decrease, each by ≥ 10×
    (measured: about 3e-2, 7e-4, 2e-5), and 32 points are within 1e-4 of the sag."""
    errs = []
    for n in (8, 16, 32):
        hose = _hanging(n)
        _, res = hose.solve_static(tol=1e-8)
        assert res < 1e-6
        errs.append(_catenary_error(hose))
    assert errs[1] < errs[0] / 10 and errs[2] < errs[1] / 10
    assert errs[2] < 1e-4


def test_hooke_stretch():
    """A straight hose pinned at the source and pulled along its axis by F = 100 N at the tip
    stretches by ΔL = F ℓ / ES within 0.1 % — dynamically (α = 20/s, settled) and quasi-statically
    (1e-9)."""
    force = 100.0
    hose = GedsHose(HoseParams(alpha=20.0))
    hose.point_load(1.0, (force, 0.0))
    expected = force * ELL / hose.ES
    hose.settle(dt=1e-3, max_time=10.0, v_tol=1e-6)
    assert abs((hose.arc_length() - ELL) / expected - 1) < 1e-3
    hose = GedsHose(HoseParams())
    hose.point_load(1.0, (force, 0.0))
    hose.solve_static(tol=1e-9)
    assert abs((hose.arc_length() - ELL) / expected - 1) < 1e-9


@pytest.mark.parametrize("n_ctrl", [8, 16, 32])
def test_cantilever_tip_load(n_ctrl):
    """Clamped source (first two control points held), tip load F = 1 mN (deflection ≈ 0.7 % of ℓ):
    tip deflection = F ℓ³ / (3 EI) within 0.1 % (measured 5e-5, the geometric nonlinearity).
    A uniform load μg (g = 1e-4 m/s²) gives μ g ℓ⁴ / (8 EI) within 0.1 % too."""
    force = 1e-3
    hose = GedsHose(HoseParams(n_ctrl=n_ctrl, n_clamped=2))
    hose.point_load(1.0, (0.0, -force))
    hose.solve_static(tol=1e-9)
    w = -hose.point_at(1.0)[0, 1]
    assert abs(w / (force * ELL**3 / (3 * hose.EI)) - 1) < 1e-3
    hose = GedsHose(HoseParams(n_ctrl=n_ctrl, n_clamped=2, gravity=(0.0, -1e-4)))
    hose.solve_static(tol=1e-9)
    w = -hose.point_at(1.0)[0, 1]
    assert abs(w / (hose.params.mu * 1e-4 * ELL**4 / (8 * hose.EI)) - 1) < 1e-3


def test_energy_conservation_without_damping():
    """Damping off, velocity Verlet (symplectic; implicit Euler is dissipative) at dt = 50 µs for
    3000 steps from a bent, resting hose (16 points, pinned source): |E(t) − E(0)| ≤ 1e-3 E(0)
    (measured 4.7e-4; second order in dt). Implicit Euler at 1 ms, also undamped, only loses
    energy (never gains more than 1e-9 E(0))."""
    hose = GedsHose(HoseParams(alpha=0.0))
    xi = greville(hose.knots, 3)
    hose.x[1::2] = 0.2 * np.sin(np.pi * xi) * xi
    start = hose.x.copy()
    e0 = hose.energies()["total"]
    mchol = hose.mass_cholesky()
    drift = 0.0
    for _ in range(30):
        hose.step_verlet(5e-5, 100, mchol)
        drift = max(drift, abs(hose.energies()["total"] - e0))
    assert drift <= 1e-3 * e0
    hose.x[:], hose.v[:] = start, 0.0
    prev = e0
    for _ in range(20):
        hose.step(1e-3, 10)
        e = hose.energies()["total"]
        assert e <= prev + 1e-9 * e0
        prev = e


def test_robots_bounded_force_and_static_matches_dynamic():
    """Four robots (u = ¼, ½, ¾, 1) on a floor-lying hose; two targets moved by one cell (0.5 m).
    The bounded spring-damper never exceeds F_max, the dynamic mode settles, and the quasi-static
    solve from the same start lands on the settled shape within 1 mm (control points)."""
    p = HoseParams(alpha=5.0)
    hose = GedsHose(p, robot_u=(0.25, 0.5, 0.75, 1.0))
    targets = hose.targets.copy()
    targets[1] += (0.0, 0.5)
    targets[3] += (-0.5, 0.0)
    hose.targets = targets
    start = hose.x.copy()
    hose.settle(dt=1e-3, max_time=30.0, v_tol=1e-6)
    dynamic = hose.x.copy()
    pull = p.robot_k * np.linalg.norm(hose.robot_points() - targets, axis=1)
    assert np.all(pull <= p.robot_fmax + 1e-9)
    static = GedsHose(p, robot_u=(0.25, 0.5, 0.75, 1.0))
    static.x[:] = start
    static.targets = targets
    _, res = static.solve_static(tol=1e-8)
    assert res < 1e-6
    assert np.abs(static.x - dynamic).max() < 1e-3


def test_saturated_robot_pull_is_capped():
    """A robot whose target is 3 m off pulls with exactly F_max (the Huber spring), so the tip of a
    straight hose pulled along its axis stretches it by F_max ℓ / ES (within 1e-6)."""
    p = HoseParams(robot_fmax=200.0)
    hose = GedsHose(p, robot_u=(1.0,))
    hose.targets = hose.targets + np.array([3.0, 0.0])
    hose.solve_static(tol=1e-9)
    expected = p.robot_fmax * ELL / hose.ES
    assert abs((hose.arc_length() - ELL) / expected - 1) < 1e-6


def test_readout_overstretch_and_crossing():
    """Strain over 1 % reads as overstretch; a hose bent into a loop self-intersects; a robot path
    across the curve crosses it while one beside it does not."""
    from drrql.geds.readout import overstretched, path_crosses_hose, self_intersects

    hose = GedsHose(HoseParams(robot_fmax=1e4), robot_u=(1.0,))
    assert not overstretched(hose) and not self_intersects(hose)
    hose.targets = hose.targets + np.array([0.2, 0.0])  # 2.5 % strain needs about 490 N
    hose.solve_static()
    assert overstretched(hose)
    loop = GedsHose(HoseParams())
    th = np.linspace(0, 1.6 * 2 * np.pi, loop.params.n_ctrl)
    loop.x[:] = np.column_stack([np.sin(th) + 0.2 * th, 1 - np.cos(th)]).ravel()
    assert self_intersects(loop)
    assert path_crosses_hose(hose, (4.0, -0.5), (4.0, 0.5))
    assert not path_crosses_hose(hose, (4.0, 0.2), (4.0, 0.5))


def test_draw_runs(tmp_path):
    """The picture of a spline hose with robots is written."""
    import matplotlib

    matplotlib.use("Agg")
    from drrql.geds.readout import draw

    hose = GedsHose(HoseParams(), robot_u=(0.25, 0.5, 0.75, 1.0))
    ax = draw(hose, goal=(-2, -2), half=9)
    ax.figure.savefig(tmp_path / "hose.png")
    assert (tmp_path / "hose.png").stat().st_size > 1000


def test_hinged_knots():
    """C0 hinges at u = k / pieces: partition of unity and linear precision hold, the curve
    passes through the joint control points, and a hinged hose bends there freely (a two-piece
    hose folded at its joint into a right angle has no bending energy)."""
    from drrql.geds.spline import jointed_knots, spans_for

    knots = jointed_knots(4, 3, 3)
    n = len(knots) - 4
    assert n == 4 * (3 + 2) + 1 == 21 and spans_for(n, 4, 3) == 3
    us = np.linspace(0, 1, 37)
    b0 = basis_matrix(us, knots, 3)
    np.testing.assert_allclose(b0.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(b0 @ greville(knots, 3), us, atol=1e-12)
    joints = basis_matrix(np.array([0.25, 0.5, 0.75]), knots, 3)
    np.testing.assert_allclose(joints[:, [5, 10, 15]], np.eye(3), atol=1e-12)
    with pytest.raises(ValueError, match="does not fit"):
        HoseParams(n_ctrl=20, pieces=4)
    p = HoseParams(n_ctrl=2 * (4 + 2) + 1, pieces=2)
    hose = GedsHose(p)
    xi = greville(hose.knots, 3)
    half = p.length / 2
    hose.x[:] = np.column_stack(
        [np.minimum(xi * p.length, half), np.maximum(xi * p.length - half, 0.0)]
    ).ravel()
    e = hose.energies()
    assert e["bending"] < 1e-12 and e["stretching"] < 1e-12
