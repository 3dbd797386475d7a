"""The V1-V6 reference solutions, each checked by means other than the FE code.

Checks: brute-force eigenfunction series written out here, the governing PDEs and
boundary conditions by finite differences, Duhamel integrals by quadrature, numerical
Laplace inversion of transforms with known inverses, an independent radial method-of-lines
solution for the unconfined disc, limits (instantaneous / equilibrium), and grid
convergence of the large-strain solver.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq
from scipy.special import erfc, j0, j1

from msfe.verification import analytic as A

H, HA, K = 1.0, 0.6, 2e-3  # mm, MPa, mm^4/(N s): t_c = h^2/(H_A k) = 833 s
TC = H**2 / (HA * K)


def _eigen_U(T, n=4000):
    M = (np.arange(n)[:, None] + 0.5) * np.pi
    return 1 - np.sum(2 / M**2 * np.exp(-(M**2) * T[None, :]), axis=0)


def _eigen_P(xi, T, n=4000):
    M = (np.arange(n)[:, None, None] + 0.5) * np.pi
    terms = 2 * (-1.0) ** np.arange(n)[:, None, None] / M * np.cos(M * xi[None, None, :])
    return np.sum(terms * np.exp(-(M**2) * T[None, :, None]), axis=0)


# ---------------------------------------------------------------------------- Terzaghi
def test_degree_of_consolidation_matches_brute_force_series_and_short_time_limit():
    T = np.geomspace(1e-4, 3.0, 80)
    U = A.consolidation_degree(T)
    assert np.max(np.abs(U - _eigen_U(T))) < 1e-10
    small = T < 1e-3
    assert np.allclose(U[small], 2 * np.sqrt(T[small] / np.pi), rtol=1e-12)


def test_terzaghi_pressure_brute_force_initial_and_boundary_values():
    z = np.linspace(0, H, 11)
    t = np.geomspace(1e-3, 3.0, 30) * TC
    p = A.terzaghi_pressure(z, t, H, HA, K, sigma0=0.01)
    assert np.max(np.abs(p - 0.01 * _eigen_P(z / H, t / TC))) < 1e-12
    p0 = A.terzaghi_pressure(z, [1e-9 * TC], H, HA, K, 0.01)[0]
    assert np.allclose(p0[:-1], 0.01) and p0[-1] == 0.0  # p(z, 0+) = sigma0, drained top
    assert np.all(A.terzaghi_pressure(z, [-1.0, 0.0], H, HA, K, 0.01) == 0.0)


def test_terzaghi_pressure_satisfies_diffusion_equation_and_mass_balance():
    """p_t = H_A k p_zz, dp/dz(0) = 0, and the settlement rate equals the top outflow."""
    s0, dz = 0.02, 5e-4
    z = np.array([0.0, dz, 0.85 - dz, 0.85, 0.85 + dz, H - 2 * dz, H - dz, H])
    for t in (0.005 * TC, 0.1 * TC, 0.24 * TC, 0.3 * TC, 1.0 * TC):
        dt = 1e-3 * t
        p = A.terzaghi_pressure(z, [t - dt, t, t + dt], H, HA, K, s0)
        pt = (p[2, 3] - p[0, 3]) / (2 * dt)
        pzz = (p[1, 4] - 2 * p[1, 3] + p[1, 2]) / dz**2
        assert pt == pytest.approx(HA * K * pzz, rel=2e-4, abs=1e-9 * s0 / TC)
        assert abs(p[1, 1] - p[1, 0]) / dz < 1e-3 * s0 / H  # impermeable base
        dpdz_top = (3 * p[1, 7] - 4 * p[1, 6] + p[1, 5]) / (2 * dz)
        u = A.terzaghi_displacement([t - dt, t + dt], H, HA, K, s0)
        assert (u[1] - u[0]) / (2 * dt) == pytest.approx(K * dpdz_top, rel=2e-3)


def test_terzaghi_displacement_equals_integrated_effective_stress():
    z = np.linspace(0, H, 2001)
    t = np.array([0.01, 0.2, 0.26, 1.0]) * TC
    p = A.terzaghi_pressure(z, t, H, HA, K, 0.01)
    strain = -(0.01 - p) / HA  # solid stress H_A du/dz = -sigma0 + p
    u_int = np.trapezoid(strain, z, axis=1)
    assert np.allclose(A.terzaghi_displacement(t, H, HA, K, 0.01), u_int, rtol=1e-6)


def test_ramp_creep_equals_numerical_duhamel_integral():
    s0, t0 = 0.01, 0.1 * TC
    t = np.array([0.01, 0.05, 0.1, 0.12, 0.3, 0.6, 2.0]) * TC
    u = A.confined_creep_ramp_displacement(t, H, HA, K, s0, t0)
    z = np.array([0.0, 0.5, 0.9])
    p = A.confined_creep_ramp_pressure(z, t, H, HA, K, s0, t0)
    x, w = np.polynomial.legendre.leggauss(200)
    for i, ti in enumerate(t):
        a, b = 0.0, min(ti, t0)  # load rate s0/t0 on (0, min(t, t0))
        # substitution t - tau = q^2 removes the sqrt(t - tau) edge singularity
        s = np.sqrt(ti - a) - np.sqrt(ti - b)
        qq = 0.5 * s * (x + 1) + np.sqrt(ti - b)
        wq = 0.5 * s * w * 2 * qq
        step_u = A.terzaghi_displacement(qq**2, H, HA, K, 1.0)
        step_p = A.terzaghi_pressure(z, qq**2, H, HA, K, 1.0)
        assert u[i] == pytest.approx(s0 / t0 * np.sum(wq * step_u), rel=1e-9)
        assert np.allclose(p[i], s0 / t0 * (wq @ step_p), rtol=1e-7, atol=1e-12)
    assert A.confined_creep_ramp_displacement([50 * TC], H, HA, K, s0, t0)[0] == pytest.approx(
        -s0 * H / HA, rel=1e-12
    )


# ---------------------------------------------------------------------------- Mow 1980
def _relax_R(T, n=400000):
    """T + 2 sum (1 - exp(-n^2 pi^2 T))/(n^2 pi^2), the ramp response, summed directly."""
    L = (np.arange(1, n + 1)[:, None] * np.pi) ** 2
    T = np.clip(T, 0, None)[None, :]
    return T[0] + 2 * np.sum((1 - np.exp(-L * T)) / L, axis=0)


def test_ramp_relaxation_stress_matches_brute_force_series():
    u0, t0 = 1e-3, 100.0
    t = np.linspace(0, 4 * TC, 60)[1:]
    T, T0 = t / TC, t0 / TC
    ref = HA * u0 / (H * T0) * (_relax_R(T) - _relax_R(T - T0))
    s = A.confined_relaxation_ramp_stress(t, H, HA, K, u0, t0)
    # the brute-force tail beyond n terms is <= 2 / (pi^2 n) relative to T0
    assert np.max(np.abs(s - ref)) / s.max() < 1e-5
    assert s[-1] == pytest.approx(HA * u0 / H, rel=1e-6)
    res = A.confined_relaxation_ramp(t, H, HA, K, u0, t0)
    assert np.allclose(res["stress"], s, rtol=1e-13)


def test_ramp_relaxation_stress_by_talbot_inversion_of_its_transform():
    """Laplace: sigma(s) ∝ coth(sqrt s)/s^(3/2) for the unbounded ramp (u = g sinh/sinh)."""

    def F(s):
        r = np.sqrt(s)
        e = np.exp(-2 * r)
        return (1 + e) / (1 - e) / s**1.5

    T = np.geomspace(1e-4, 2.0, 25)
    t0 = 1e6 * TC  # ramp not ended: sigma = H_A u0/(h T0) R(T)
    s = A.confined_relaxation_ramp_stress(T * TC, H, HA, K, 1.0, t0)
    T0 = t0 / TC
    assert np.allclose(s, HA / (H * T0) * A.talbot_invert(F, T), rtol=1e-9)


def test_ramp_relaxation_profiles_satisfy_pde_and_boundary_conditions():
    u0, t0 = 1e-3, 100.0
    dz = 5e-4
    z = np.array([0.0, dz, 0.5 - dz, 0.5, 0.5 + dz, H - dz, H])
    for t in (0.02 * TC, 0.1 * TC, 0.2 * TC, 0.5 * TC):
        dt = 1e-3 * t
        r = A.confined_relaxation_ramp([t - dt, t, t + dt], H, HA, K, u0, t0, z=z)
        u, p = r["u"], r["p"]
        ut = (u[2, 3] - u[0, 3]) / (2 * dt)
        uzz = (u[1, 4] - 2 * u[1, 3] + u[1, 2]) / dz**2
        assert ut == pytest.approx(HA * K * uzz, rel=1e-4)
        assert u[1, 0] == 0.0
        assert u[1, -1] == pytest.approx(-u0 * min(t / t0, 1.0), rel=1e-12)
        assert abs(p[1, -1]) < 1e-12 * HA * u0 / H  # drained top
        assert abs(p[1, 1] - p[1, 0]) / dz < 1e-3 * r["stress"][1] / H  # impermeable base
        # uniform total stress: H_A du/dz - p = -sigma everywhere
        eps = (u[1, 4] - u[1, 2]) / (2 * dz)
        assert HA * eps - p[1, 3] == pytest.approx(-r["stress"][1], rel=1e-5)


# ---------------------------------------------------------------------------- Talbot
@pytest.mark.parametrize(
    "F, f",
    [
        (lambda s: 1 / (s + 1), lambda t: np.exp(-t)),
        (lambda s: 1 / s**2, lambda t: t),
        (lambda s: 1 / np.sqrt(s), lambda t: 1 / np.sqrt(np.pi * t)),
        (lambda s: np.exp(-np.sqrt(s)) / s, lambda t: erfc(1 / (2 * np.sqrt(t)))),
        (lambda s: 1 / ((s + 1) * (s + 3)), lambda t: (np.exp(-t) - np.exp(-3 * t)) / 2),
    ],
)
def test_talbot_inverts_known_transforms(F, f):
    t = np.geomspace(1e-3, 20, 40)
    ref = f(t)
    assert np.max(np.abs(A.talbot_invert(F, t) - ref)) < 1e-9 * np.max(np.abs(ref))


def test_talbot_inverts_terzaghi_transform_to_the_series():
    def F(s):  # U(s) = tanh(sqrt s)/s^(3/2)
        r = np.sqrt(s)
        e = np.exp(-2 * r)
        return (1 - e) / (1 + e) / s**1.5

    T = np.geomspace(1e-4, 3.0, 40)
    assert np.max(np.abs(A.talbot_invert(F, T) - A.consolidation_degree(T))) < 1e-11


# ---------------------------------------------------------------------------- Armstrong 1984
E5, NU5, A5 = 0.5, 0.1, 1.5


def test_unconfined_instantaneous_and_equilibrium_limits():
    lmbda, mu = A.lame_from_E_nu(E5, NU5)
    tau = A5**2 / ((lmbda + 2 * mu) * K)
    eps = 1e-3
    F, u = A.unconfined_step_relaxation(np.array([1e-10, 1e-8, 50.0]) * tau, A5, E5, NU5, K, eps)
    area = np.pi * A5**2
    assert F[0] == pytest.approx(3 * mu * eps * area, rel=1e-4)  # incompressible elastic
    assert F[1] == pytest.approx(3 * mu * eps * area, rel=1e-3)
    assert u[0] == pytest.approx(0.5 * eps * A5, rel=1e-4)
    assert F[2] == pytest.approx(E5 * eps * area, rel=1e-10)
    assert u[2] == pytest.approx(NU5 * eps * A5, rel=1e-10)
    # the transfer function itself at s -> infinity and s -> 0
    gu, gF = A.unconfined_transfer(np.array([1e12 + 0j, 1e-10 + 0j]), NU5)
    assert gu.real == pytest.approx([0.5, NU5], rel=1e-5)
    assert 2 * mu * gF.real == pytest.approx([3 * mu, E5], rel=1e-5)


def test_unconfined_step_decays_with_first_root_of_characteristic_equation():
    alpha = A.unconfined_char_roots(NU5, n=3)
    c = (1 - NU5) / (1 - 2 * NU5)
    assert np.allclose(j1(alpha), c * alpha * j0(alpha), atol=1e-13)
    assert np.all(np.diff(alpha) > 0) and alpha[0] > 0
    # the transfer denominator 1 - 2 kappa R vanishes at s* = -alpha^2
    kappa = (1 - 2 * NU5) / (2 * (1 - NU5))
    R = A._bessel_ratio(np.array([1j * alpha[0]]))[0]  # I1(ix)/(ix I0(ix)) = J1/(x J0)
    assert R.real == pytest.approx(j1(alpha[0]) / (alpha[0] * j0(alpha[0])), rel=1e-12)
    assert abs(1 - 2 * kappa * R) < 1e-12
    lmbda, mu = A.lame_from_E_nu(E5, NU5)
    tau = A5**2 / ((lmbda + 2 * mu) * K)  # the characteristic time a^2/(H_A k)
    ts = np.array([1.0, 1.5, 2.0])
    F, u = A.unconfined_step_relaxation(ts * tau, A5, E5, NU5, K, 1.0)
    dF = F - E5 * np.pi * A5**2
    rate = -np.diff(np.log(dF)) / np.diff(ts)
    assert rate == pytest.approx([alpha[0] ** 2] * 2, rel=1e-4)
    du = u - NU5 * A5
    assert -np.diff(np.log(du)) / np.diff(ts) == pytest.approx([alpha[0] ** 2] * 2, rel=1e-4)


def _radial_mol(t, a, E, nu, k, eps0, t0, n=200):
    """Independent time-domain solution: dilatation e obeys e_t = H_A k lap(e) (Biot/Mow
    axisymmetric reduction); e(a) follows from sigma_rr^s(a) = 0 and p(a) = 0. Vertex-
    centred finite volumes in r, BDF in time; force from F = 2 pi mu a^2 (eps + u(a)/a)."""
    lmbda, mu = A.lame_from_E_nu(E, nu)
    HAu = lmbda + 2 * mu
    c = HAu * k
    r = np.linspace(0, a, n + 1)
    dr = a / n
    vol = np.r_[dr**2 / 8, r[1:-1] * dr]  # int r dr over the control volumes 0..n-1
    rf = 0.5 * (r[:-1] + r[1:])  # faces
    wtr = np.r_[0.0, r[1:-1] * dr, 0.5 * a * dr]  # trapezoid weights of int e r dr
    beta = 2 * mu / HAu

    def e_edge(e_in, eps):
        # e_a = beta [ (1/a^2) int e r dr - eps/2 ], solved for e_a (it enters the integral)
        return beta * (wtr[:-1] @ e_in / a**2 - eps / 2) / (1 - beta * wtr[-1] / a**2)

    def eps_of(tt):
        return eps0 * min(tt / t0, 1.0)

    def rhs(tt, e):
        ea = np.r_[e, e_edge(e, eps_of(tt))]
        flux = c * rf * np.diff(ea) / dr
        div = flux.copy()
        div[1:] -= flux[:-1]
        return div / vol

    out = []
    y = np.zeros(n)
    for a_, b_ in ((0.0, t0), (t0, t[-1])):
        sel = (t > a_) & (t <= b_)
        te = np.unique(np.r_[t[sel], b_])
        sol = solve_ivp(rhs, (a_, b_), y, method="BDF", t_eval=te, rtol=1e-9, atol=1e-14)
        y = sol.y[:, -1]
        for j in np.searchsorted(te, t[sel]):
            out.append((te[j], sol.y[:, j]))
    F, u = [], []
    for tt, e in out:
        eps = eps_of(tt)
        ea = np.r_[e, e_edge(e, eps)]
        ua = (wtr @ ea + eps * a**2 / 2) / a
        u.append(ua)
        F.append(2 * np.pi * mu * a**2 * (eps + ua / a))
    return np.array(F), np.array(u)


def test_unconfined_ramp_matches_independent_radial_method_of_lines():
    eps0, t0 = 1e-3, 200.0
    t = np.array([20.0, 100.0, 200.0, 400.0, 1000.0, 3000.0, 10000.0])
    F, u = A.unconfined_ramp_relaxation(t, A5, E5, NU5, K, eps0, t0)
    Fm, um = _radial_mol(t, A5, E5, NU5, K, eps0, t0)
    # the MOL converges at second order onto the Talbot values (2e-5 at n = 100, 5e-6 at 400)
    assert np.max(np.abs(F - Fm)) / F.max() < 1e-4
    assert np.max(np.abs(u - um)) / u.max() < 1e-4
    assert F[-1] == pytest.approx(E5 * eps0 * np.pi * A5**2, rel=1e-4)
    assert u[-1] == pytest.approx(NU5 * eps0 * A5, rel=1e-4)
    assert np.argmax(F) == 2  # the peak force is at the end of the ramp


def test_unconfined_early_ramp_is_incompressible_elastic():
    lmbda, mu = A.lame_from_E_nu(E5, NU5)
    tau = A5**2 / ((lmbda + 2 * mu) * K)
    t0 = tau
    t = np.array([1e-8, 1e-7]) * tau
    F, u = A.unconfined_ramp_relaxation(t, A5, E5, NU5, K, 1e-3, t0)
    eps = 1e-3 * t / t0
    assert F == pytest.approx(3 * mu * np.pi * A5**2 * eps, rel=2e-3)
    assert u == pytest.approx(0.5 * A5 * eps, rel=2e-3)


# ---------------------------------------------------------------------------- V6 MOL
MU6, LM6, K6 = 0.2, 0.2, 2e-3  # E = 0.5, nu = 0.25
TT = np.linspace(0, 4000, 81)


def test_large_strain_small_strain_limit_reproduces_linear_series():
    HA6 = LM6 + 2 * MU6
    s0, t0 = 1e-5, 100.0
    c = A.large_strain_confined_creep(TT, H, MU6, LM6, K6, 4.0, s0, t0, n_cells=200)
    lin = A.confined_creep_ramp_displacement(TT, H, HA6, K6, s0, t0)
    assert np.max(np.abs(c.u_top - lin)) / np.max(np.abs(lin)) < 2e-3
    assert np.max(np.abs(c.u_top[1:] - lin[1:]) / np.abs(lin[1:])) < 2e-3
    d0 = 1e-5
    r = A.large_strain_confined_relaxation(TT, H, MU6, LM6, K6, 4.0, d0, t0, n_cells=200)
    lin = A.confined_relaxation_ramp_stress(TT, H, HA6, K6, d0, t0)
    assert np.max(np.abs(r.stress - lin)) / np.max(lin) < 2e-3
    late = TT >= 0.2 * t0
    assert np.max(np.abs(r.stress[late] - lin[late]) / lin[late]) < 2e-3


def test_large_strain_reaches_homogeneous_equilibrium():
    s0, t0 = 0.1, 200.0
    t = np.array([0.0, 100.0, 200.0, 20 * TC])
    c = A.large_strain_confined_creep(t, H, MU6, LM6, K6, 4.0, s0, t0, n_cells=100)
    lam_eq = brentq(lambda x: MU6 * (x * x - 1) / x + LM6 * np.log(x) / x + s0, 0.05, 1.0,
                    xtol=1e-15)
    assert A.confined_stretch_for_stress(s0, MU6, LM6) == pytest.approx(lam_eq, rel=1e-13)
    assert c.u_top[-1] == pytest.approx(H * (lam_eq - 1), rel=1e-6)
    assert np.allclose(c.stretch[-1], lam_eq, rtol=1e-6)
    assert np.max(np.abs(c.pressure[-1])) < 1e-6 * s0
    d0 = 0.2
    r = A.large_strain_confined_relaxation(t, H, MU6, LM6, K6, 4.0, d0, t0, n_cells=100)
    lam = 1 - d0 / H
    s_eq = -(MU6 * (lam * lam - 1) / lam + LM6 * np.log(lam) / lam)
    assert r.stress[-1] == pytest.approx(s_eq, rel=1e-6)
    # fluid outflow = compression: the scheme conserves the fluid exactly, but BDF keeps a
    # linear invariant only to its Newton tolerance with a finite-difference Jacobian, so
    # to the integrator's rtol 1e-8 (scipy 1.17: 3.2e-9 at t0)
    assert r.u_top[2:] == pytest.approx(-d0, rel=1e-8)
    assert r.u_top[1] == pytest.approx(-d0 * 100 / t0, rel=1e-8)


def test_large_strain_grid_convergence():
    """Halving the cell size of the default grid (200 cells) changes the result < 0.1 %,
    and the change drops by ~4 per halving (second order)."""
    s0, d0, t0 = 0.1, 0.2, 200.0
    t = np.array([20.0, 100.0, 200.0, 400.0, 1000.0, 3000.0])
    c = [A.large_strain_confined_creep(t, H, MU6, LM6, K6, 4.0, s0, t0, n_cells=n).u_top
         for n in (100, 200, 400)]
    r = [A.large_strain_confined_relaxation(t, H, MU6, LM6, K6, 4.0, d0, t0, n_cells=n).stress
         for n in (100, 200, 400)]
    for a, b, f in (c, r):
        fine = np.max(np.abs(f - b) / np.abs(f))
        coarse = np.max(np.abs(b - a) / np.abs(b))
        assert fine < 1e-3
        assert 3.0 < coarse / fine < 5.0


def test_strain_dependent_permeability_slows_consolidation():
    """Compression lowers k = k0 J^M: creep is slower and the relaxation peak higher."""
    s0, d0, t0 = 0.1, 0.2, 200.0
    t = np.array([100.0, 200.0, 500.0, 1000.0])
    c0 = A.large_strain_confined_creep(t, H, MU6, LM6, K6, 0.0, s0, t0, n_cells=100)
    c4 = A.large_strain_confined_creep(t, H, MU6, LM6, K6, 4.0, s0, t0, n_cells=100)
    assert np.all(np.abs(c4.u_top) < np.abs(c0.u_top))
    r0 = A.large_strain_confined_relaxation(t, H, MU6, LM6, K6, 0.0, d0, t0, n_cells=100)
    r4 = A.large_strain_confined_relaxation(t, H, MU6, LM6, K6, 4.0, d0, t0, n_cells=100)
    assert np.all(r4.stress > r0.stress)


# ---------------------------------------------------------------------------- V2 closed forms
def _cauchy(F, mu, lmbda):
    J = np.linalg.det(F)
    return mu / J * (F @ F.T - np.eye(3)) + lmbda * np.log(J) / J * np.eye(3)


def test_neo_hookean_uniaxial_against_direct_evaluation():
    mu, lmbda = 0.3, 1.2
    lam = np.array([0.5, 0.8, 1.0, 1.3, 2.0])
    l_lat, sig = A.neo_hookean_uniaxial(lam, mu, lmbda)
    for i, x in enumerate(lam):
        S = _cauchy(np.diag([x, l_lat[i], l_lat[i]]), mu, lmbda)
        assert abs(S[1, 1]) < 1e-13 and abs(S[2, 2]) < 1e-13
        assert sig[i] == pytest.approx(S[0, 0], rel=1e-12, abs=1e-15)
        ll = brentq(lambda y, x=x: mu * (y * y - 1) + lmbda * np.log(x * y * y), 0.1, 3.0,
                    xtol=1e-15)
        assert l_lat[i] == pytest.approx(ll, rel=1e-12)
    # small strain: slope E = mu (3 lmbda + 2 mu)/(lmbda + mu)
    l_, s_ = A.neo_hookean_uniaxial(1 + 1e-7, mu, lmbda)
    assert s_ / 1e-7 == pytest.approx(mu * (3 * lmbda + 2 * mu) / (lmbda + mu), rel=1e-5)
    assert np.allclose(A.neo_hookean_cauchy(np.diag([2.0, l_lat[-1], l_lat[-1]]), mu, lmbda),
                       _cauchy(np.diag([2.0, l_lat[-1], l_lat[-1]]), mu, lmbda), rtol=1e-14)


def test_neo_hookean_simple_shear_against_direct_evaluation():
    mu, lmbda = 0.3, 1.2
    g = np.array([0.0, 0.1, 0.5, 1.0])
    s = A.neo_hookean_simple_shear(g, mu, lmbda)
    for i, gi in enumerate(g):
        F = np.eye(3)
        F[0, 1] = gi
        S = _cauchy(F, mu, lmbda)
        for key, (a, b) in {"s11": (0, 0), "s22": (1, 1), "s33": (2, 2), "s12": (0, 1),
                            "s13": (0, 2), "s23": (1, 2)}.items():
            assert s[key][i] == pytest.approx(S[a, b], rel=1e-13, abs=1e-15)


def test_bad_input_is_rejected_with_the_parameter_named():
    with pytest.raises(ValueError, match="H_A"):
        A.terzaghi_pressure([0.5], [1.0], 1.0, -1.0, K, 0.1)
    with pytest.raises(ValueError, match="z must lie"):
        A.terzaghi_pressure([1.5], [1.0], 1.0, HA, K, 0.1)
    with pytest.raises(ValueError, match="nu"):
        A.lame_from_E_nu(1.0, 0.5)
    with pytest.raises(ValueError, match="d0"):
        A.large_strain_confined_relaxation([1.0], 1.0, MU6, LM6, K6, 0.0, 1.2, 1.0)


def test_series_tolerance_argument_bounds_the_truncation():
    z = np.linspace(0, H, 9)
    t = np.geomspace(1e-3, 2.0, 30) * TC
    exact = A.terzaghi_pressure(z, t, H, HA, K, 1.0, tol=1e-15)
    for tol in (1e-4, 1e-8):
        p = A.terzaghi_pressure(z, t, H, HA, K, 1.0, tol=tol)
        assert np.max(np.abs(p - exact)) < tol
    with pytest.raises(ValueError, match="tol"):
        A.terzaghi_pressure(z, t, H, HA, K, 1.0, tol=0.5)
