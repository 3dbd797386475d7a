"""Finite-difference checks of the element tangent for every material / kinematics / u-p mode."""

import numpy as np
import pytest

from msfe.fe import element
from msfe.fe import materials as mats
from msfe.fe.assembly import make_dofmap
from msfe.fe.materials import permeability as perms


def _element_setup(with_p, rng):
    X = np.array(
        [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]],
        dtype=float,
    )
    X = X * [1.2, 0.9, 1.1] + rng.uniform(-0.1, 0.1, X.shape)
    conn = np.arange(8)[None, :]
    dm = make_dofmap(8, [conn] if with_p else [])
    edof = dm.edof(conn, with_p)
    return X, conn, edof, dm.n_dof


CASES = [
    ("linear_elastic", None),
    ("linear_elastic", {"law": "constant", "k0": 3e-3}),
    ("neo_hookean", None),
    ("neo_hookean", {"law": "constant", "k0": 3e-3}),
    ("neo_hookean", {"law": "strain_dependent", "k0": 3e-3, "M": 4.0}),
]


@pytest.mark.parametrize("material,perm", CASES)
def test_element_tangent_matches_finite_differences(material, perm):
    rng = np.random.default_rng(1)
    with_p = perm is not None
    X, conn, edof, ndof = _element_setup(with_p, rng)
    mat = mats.get(material)
    pv = mat.check({"E": 5.0, "nu": 0.3}, "test")
    if with_p:
        pp = dict(perm)
        law = perms.get(pp.pop("law"))
        ppv, lawf = law.check(pp, "test"), law.law
    else:
        ppv, lawf = np.zeros(1), perms.constant_law
    amp = 1e-3 if mat.small_strain else 0.15
    x = np.zeros(ndof)
    x[:24] = amp * rng.standard_normal(24)
    if with_p:
        x[24:] = 0.3 * rng.standard_normal(8)
    xn = x.copy()
    xn[:24] -= 0.3 * amp * rng.standard_normal(24)
    aux = np.zeros((1, 8, mats.NAUX))
    h = np.zeros((1, 8, 1))
    dt = 0.7
    args = (X, conn, edof, x, xn, dt, mat.small_strain, with_p, mat.point, pv, aux, h, h.copy(),
            lawf, ppv, np.array([0]))
    R, K, fail = element.element_matrices(*args)
    assert fail == 0
    K = K[0]
    Kfd = np.zeros_like(K)
    hstep = 1e-7
    for j in range(ndof):
        xp = x.copy()
        xm = x.copy()
        xp[j] += hstep
        xm[j] -= hstep
        Rp = element.element_matrices(X, conn, edof, xp, *args[4:])[0][0]
        Rm = element.element_matrices(X, conn, edof, xm, *args[4:])[0][0]
        Kfd[:, j] = (Rp - Rm) / (2 * hstep)
    err = np.abs(K - Kfd).max() / np.abs(K).max()
    assert err < 1e-6, f"tangent differs from finite differences by {err:.2e}"


def test_small_strain_up_tangent_is_symmetric():
    rng = np.random.default_rng(2)
    X, conn, edof, ndof = _element_setup(True, rng)
    mat = mats.get("linear_elastic")
    pv = mat.check({"E": 5.0, "nu": 0.3}, "t")
    x = 1e-3 * rng.standard_normal(ndof)
    aux = np.zeros((1, 8, mats.NAUX))
    h = np.zeros((1, 8, 1))
    _, K, _ = element.element_matrices(X, conn, edof, x, x, 0.5, True, True, mat.point, pv, aux,
                                       h, h.copy(), perms.constant_law, np.array([1e-3]),
                                       np.array([0]))
    assert np.abs(K[0] - K[0].T).max() < 1e-12 * np.abs(K[0]).max()


@pytest.mark.parametrize("flags", [(0, 0, 0, 0, 0, 0, 0, 0), (0, 0, 1, 0, 1, 0, 0, 0),
                                   (1, 1, 1, 1, 1, 1, 1, 1)])
def test_solid_block_equals_the_full_sum_with_symmetric_and_unsymmetric_tangents(flags):
    """The element sums the solid block for b >= a only while every point's c is symmetric
    and mirrors the rest; a point with an unsymmetric c switches it to the full sum. Either
    way K = sum_q B_q^T c_q B_q dV, here built in numpy from the shape-function gradients
    (small strain, Voigt xx yy zz xy yz xz with engineering shears), with the unsymmetric
    term at no point, at the 3rd and 5th (after symmetric ones), or at all."""
    from _skew_point import point

    rng = np.random.default_rng(4)
    X, conn, edof, ndof = _element_setup(False, rng)
    lam, mu, skew = 2.0, 1.5, 0.7
    pv = np.array([lam, mu, skew])
    aux = np.zeros((1, 8, mats.NAUX))
    h = np.array(flags, float).reshape(1, 8, 1)
    x = 1e-3 * rng.standard_normal(ndof)
    _, K, fail = element.element_matrices(X, conn, edof, x, x, 0.1, True, False, point, pv,
                                          aux, h, h.copy(), perms.constant_law, np.zeros(1),
                                          np.array([0]))
    assert fail == 0
    ref = np.zeros((24, 24))
    for q in range(8):
        J0 = X.T @ element.DN_GP[q]  # dX/dxi
        g = element.DN_GP[q] @ np.linalg.inv(J0)  # dN/dX (8, 3)
        B = np.zeros((6, 24))
        for a in range(8):
            B[0, 3 * a], B[1, 3 * a + 1], B[2, 3 * a + 2] = g[a]
            B[3, 3 * a], B[3, 3 * a + 1] = g[a, 1], g[a, 0]
            B[4, 3 * a + 1], B[4, 3 * a + 2] = g[a, 2], g[a, 1]
            B[5, 3 * a], B[5, 3 * a + 2] = g[a, 2], g[a, 0]
        c = lam * np.outer([1, 1, 1, 0, 0, 0], [1, 1, 1, 0, 0, 0]) + mu * np.diag([2, 2, 2, 1, 1, 1.0])
        c[0, 4] += skew * flags[q]
        ref += B.T @ c @ B * np.linalg.det(J0) * element.W_GP[q]
    assert np.abs(K[0] - ref).max() < 1e-13 * np.abs(ref).max()
    asym = np.abs(K[0] - K[0].T).max()
    # symmetric: the mirrored blocks exactly, the diagonal blocks (summed whole) to round-off
    bound = 1e-15 * np.abs(ref).max() * 24
    assert (asym < bound) if not any(flags) else asym > 1e-3 * np.abs(ref).max()
