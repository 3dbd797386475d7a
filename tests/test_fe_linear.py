"""The Pardiso wrapper: matrices whose pattern changes between Newton iterations (contact
couplings coming and going) are solved exactly, and the analysis is redone only when an
entry falls outside the union of the patterns seen."""

import numpy as np
import pytest
import scipy.sparse as sp

from msfe.fe.linear import LinearSolver, _scatter, _scatter_py, pardiso_available

pytestmark = pytest.mark.skipif(not pardiso_available(), reason="pypardiso not installed")


def _matrix(n, extra, rng, symmetric):
    """A diagonally dominant sparse matrix (a 1-D Laplacian-like band) plus `extra`
    random couplings (the contact entries)."""
    main = sp.diags([-np.ones(n - 1), 4.0 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1])
    r, c = extra
    E = sp.csr_matrix((0.3 * rng.random(len(r)), (r, c)), shape=(n, n))
    if symmetric:
        E = E + E.T
    else:
        E = E + sp.csr_matrix((0.2 * rng.random(len(r)), (c, r)), shape=(n, n))
    return sp.csr_matrix(main + E)


@pytest.mark.parametrize("symmetric", [False, True])
def test_changing_patterns_solve_exactly_with_few_analyses(symmetric):
    rng = np.random.default_rng(0)
    n = 4000
    pool = [(rng.integers(0, n, 300), rng.integers(0, n, 300)) for _ in range(3)]
    lin = LinearSolver("pardiso", symmetric=symmetric, threads=1)
    for k in range(12):
        K = _matrix(n, pool[k % 3], rng, symmetric)  # three patterns, new values each time
        b = rng.standard_normal(n)
        x = lin.solve(K, b)
        assert np.linalg.norm(K @ x - b) < 1e-10 * np.linalg.norm(b)
    # the union grows with the first three patterns, then every matrix fits in it
    assert lin._pardiso.analyses == 3
    lin.release()


def test_trim_drops_a_grown_union_at_an_increment_start():
    """Three coupling patterns grow the union; after trim_pattern the next matrix is
    analysed on its own pattern (a contact patch that moved on leaves no fill behind),
    solved exactly; a union within TRIM_GROWTH of the matrix is kept."""
    from msfe.fe.linear import TRIM_GROWTH

    rng = np.random.default_rng(1)
    n = 4000
    pool = [(rng.integers(0, n, 600), rng.integers(0, n, 600)) for _ in range(3)]
    lin = LinearSolver("pardiso", symmetric=False, threads=1)
    for k in range(3):
        lin.solve(_matrix(n, pool[k], rng, False), rng.standard_normal(n))
    grown = lin._pardiso._U.nnz
    K = _matrix(n, pool[0], rng, False)
    A = sp.csr_matrix(K)
    A.sum_duplicates()
    assert grown > (1 + TRIM_GROWTH) * A.nnz
    lin.trim_pattern()
    b = rng.standard_normal(n)
    x = lin.solve(K, b)
    assert np.linalg.norm(K @ x - b) < 1e-10 * np.linalg.norm(b)
    assert lin._pardiso._U.nnz == A.nnz and lin._pardiso.analyses == 4
    lin.trim_pattern()  # the union is now the matrix's own: kept, no new analysis
    lin.solve(_matrix(n, pool[0], rng, False), b)
    assert lin._pardiso.analyses == 4
    lin.release()


def test_scatter_into_a_larger_pattern():
    A = sp.csr_matrix(np.array([[1.0, 0, 2.0], [0, 3.0, 0], [4.0, 0, 0]]))
    U = sp.csr_matrix(np.array([[1.0, 1.0, 1.0], [0, 1.0, 1.0], [1.0, 0, 1.0]]))
    for f in (_scatter, _scatter_py):
        out = np.zeros(U.nnz)
        assert f(A.indptr, A.indices, A.data, U.indptr, U.indices, out) == 0
        assert np.array_equal(sp.csr_matrix((out, U.indices, U.indptr), shape=(3, 3)).toarray(),
                              A.toarray())
        # U has an entry outside A's pattern in each of its 3 rows: those are left out,
        # the others written
        out = np.zeros(A.nnz)
        V = sp.csr_matrix(np.array([[5.0, 6.0, 7.0], [0, 8.0, 9.0], [10.0, 0, 11.0]]))
        assert f(V.indptr, V.indices, V.data, A.indptr, A.indices, out) == 3
        assert np.array_equal(sp.csr_matrix((out, A.indices, A.indptr), shape=(3, 3)).toarray(),
                              [[5.0, 0, 7.0], [0, 8.0, 0], [10.0, 0, 0]])


@pytest.mark.parametrize("mixed", [False, True])
def test_a_few_couplings_off_the_pattern_are_solved_without_a_new_analysis(monkeypatch, mixed):
    """A tangent with entries outside the analysed pattern in a few rows (contact points on
    new facets) is factorised without them and solved exactly by GMRES on the full matrix
    (theory section 4): no new analysis, the solution of a direct solve. More rows than
    PROJECT_ROWS off the pattern, or the projected solves' GMRES past an analysis's cost,
    grow the pattern (a new analysis) as before."""
    import scipy.sparse.linalg as spla

    import msfe.fe.linear as L

    if mixed:
        monkeypatch.setattr(L, "MIXED_MIN_DOF", 0)
    rng = np.random.default_rng(11)
    n = 4000
    base = (rng.integers(0, n, 300), rng.integers(0, n, 300))
    lin = LinearSolver("pardiso", symmetric=False, threads=1, saddle_point=False, mixed=mixed)
    tol = L.MIXED_RTOL if mixed else L.SOLVE_RTOL
    lin.solve(_matrix(n, base, rng, False), rng.standard_normal(n))
    assert lin.stats()["analyses"] == 1
    # an analysis of this small matrix takes a few ms, GMRES about as long: the budget
    # made ample, whatever the timing (the last part below sets it to nothing)
    lin._pardiso.t_analyse = 1e9
    # 6 new couplings (12 rows with their transposes): projected, exact
    few = (np.r_[base[0], rng.integers(0, n, 6)], np.r_[base[1], rng.integers(0, n, 6)])
    K = _matrix(n, few, rng, False)
    b = rng.standard_normal(n)
    x = lin.solve(K, b)
    st = lin.stats()
    assert st["analyses"] == 1 and st["projected_solves"] == 1 and st["projected_fails"] == 0
    assert np.linalg.norm(K @ x - b) <= tol * np.linalg.norm(b)
    ref = spla.spsolve(K.tocsc(), b)
    assert np.linalg.norm(x - ref) < 1e-7 * np.linalg.norm(ref)
    # the analysed pattern did not grow: the next matrix with those couplings projects too
    x = lin.solve(K, b)
    assert lin.stats()["analyses"] == 1 and lin.stats()["projected_solves"] == 2
    # rows off the pattern beyond PROJECT_ROWS: the pattern grows
    many = (np.r_[base[0], rng.integers(0, n, L.PROJECT_ROWS)],
            np.r_[base[1], rng.integers(0, n, L.PROJECT_ROWS)])
    K = _matrix(n, many, rng, False)
    x = lin.solve(K, b)
    assert lin.stats()["analyses"] == 2 and lin.stats()["projected_solves"] == 2
    assert np.linalg.norm(K @ x - b) <= tol * np.linalg.norm(b)
    # the projected solves' extra cost past an analysis's: the pattern grows
    lin._pardiso.t_analyse = 0.0
    K = _matrix(n, (np.r_[many[0], 7], np.r_[many[1], 3000]), rng, False)
    x = lin.solve(K, b)
    assert lin.stats()["analyses"] == 3 and lin.stats()["projected_solves"] == 2
    assert np.linalg.norm(K @ x - b) <= tol * np.linalg.norm(b)
    lin.release()


def test_weighted_matching_only_for_saddle_point_systems():
    """Pardiso's weighted matching (iparm 13) is on for a system with a zero (pressure)
    diagonal block and off for a solid-only one; both solve to round-off."""
    rng = np.random.default_rng(1)
    n, m = 3000, 600
    A = _matrix(n, (rng.integers(0, n, 200), rng.integers(0, n, 200)), rng, True)
    B = sp.random(m, n, density=3.0 / n, random_state=2, format="csr") + sp.eye(m, n)
    KKT = sp.bmat([[A, B.T], [B, None]], format="csr")  # u-p-like: zero p-p block
    for K, saddle in ((KKT, True), (A, False)):
        lin = LinearSolver("pardiso", threads=1, saddle_point=saddle)
        b = rng.standard_normal(K.shape[0])
        x = lin.solve(K, b)
        assert np.linalg.norm(K @ x - b) < 1e-10 * np.linalg.norm(b)
        assert lin._pardiso.s.get_iparm(13) == (1 if saddle else 0)
        assert lin._pardiso.s.get_iparm(2) == 0  # minimum degree below AMD_MAX_DOF
        lin.release()


def test_ordering_by_size(monkeypatch):
    """Minimum degree (iparm 2 = 0) below AMD_MAX_DOF DOFs, parallel nested dissection
    (iparm 2 = 3) from there on; both solve to round-off."""
    import msfe.fe.linear as L

    rng = np.random.default_rng(7)
    n = 3000
    K = _matrix(n, (rng.integers(0, n, 200), rng.integers(0, n, 200)), rng, False)
    b = rng.standard_normal(n)
    for limit, order in ((n + 1, 0), (n, 3)):
        monkeypatch.setattr(L, "AMD_MAX_DOF", limit)
        lin = LinearSolver("pardiso", threads=1, saddle_point=False)
        x = lin.solve(K, b)
        assert lin._pardiso.s.get_iparm(2) == order
        assert np.linalg.norm(K @ x - b) < 1e-10 * np.linalg.norm(b)
        lin.release()


@pytest.mark.parametrize("symmetric", [False, True])
def test_eliminated_dofs_leave_the_analysed_pattern(symmetric):
    """Prescribed DOFs and rigid slaves are eliminated in the fixed pattern (zero rows and
    columns, 1 on the diagonal): strip_eliminated drops those stored zeros and nothing
    else (a stored zero between two live DOFs, e.g. a zero-force contact entry, stays),
    and Pardiso analyses the stripped pattern and solves K exactly."""
    from msfe.fe.linear import _strip, _strip_py, strip_eliminated

    rng = np.random.default_rng(3)
    n = 3000
    Kp = _matrix(n, (rng.integers(0, n, 400), rng.integers(0, n, 400)), rng, symmetric)
    Kp.sum_duplicates()
    Kp.sort_indices()
    g = np.zeros(n, bool)
    g[rng.choice(n, 300, replace=False)] = True
    r = np.repeat(np.arange(n), np.diff(Kp.indptr))
    out = g[r] | g[Kp.indices]
    Kp.data[out] = 0.0  # eliminated: kept in the pattern as stored zeros ...
    Kp.data[out & (r == Kp.indices)] = 1.0  # ... with 1 on the diagonal
    a = int(np.nonzero(~g[:-3] & ~g[1:-2] & ~g[2:-1] & ~g[3:])[0][0]) + 1  # neighbours live
    b_ = a + 1
    Kp.data[(r == a) & (Kp.indices == b_)] = 0.0  # a stored zero between two live DOFs
    Kp.data[(r == b_) & (Kp.indices == a)] = 0.0
    S = strip_eliminated(Kp)
    assert abs(S - Kp).max() == 0.0
    expected = int(np.sum(~(g[r] | g[Kp.indices]) | (r == Kp.indices)))
    assert S.nnz == expected < Kp.nnz
    sr = np.repeat(np.arange(n), np.diff(S.indptr))
    assert np.any((S.data == 0) & (sr == a) & (S.indices == b_))  # the live zero stays
    for f in (_strip, _strip_py):
        bp, bi, bx = f(Kp.indptr, Kp.indices, Kp.data)
        assert np.array_equal(bp, S.indptr) and np.array_equal(bi, S.indices)
    for f in (_strip, _strip_py):  # a stripped matrix comes back as it is, not copied
        assert len(f(S.indptr, S.indices, S.data)[1]) == S.nnz
    lin = LinearSolver("pardiso", symmetric=symmetric, threads=1)
    rhs = rng.standard_normal(n)
    x = lin.solve(Kp, rhs)
    assert np.linalg.norm(Kp @ x - rhs) < 1e-10 * np.linalg.norm(rhs)
    assert lin._pardiso._U.nnz == (sp.triu(S).nnz if symmetric else S.nnz)
    lin.release()


def test_gmres_with_a_low_rank_change_converges_in_rank_plus_one():
    """Right-preconditioned GMRES with the exact inverse of A0 as preconditioner, on
    A = A0 + U V^T of rank k: (A M^-1) = I + rank k has a minimal polynomial of degree
    k + 1, so GMRES ends in at most k + 1 iterations; the solution equals SciPy's direct
    solve. Without a usable preconditioner the budget runs out and x is None."""
    import scipy.sparse.linalg as spla

    from msfe.fe.linear import gmres_right

    rng = np.random.default_rng(5)
    n, k = 2000, 3
    A0 = _matrix(n, (rng.integers(0, n, 200), rng.integers(0, n, 200)), rng, False)
    idx = rng.choice(n, 12, replace=False)
    U = sp.csr_matrix((rng.random(12), (idx, rng.integers(0, k, 12))), shape=(n, k))
    V = sp.csr_matrix((rng.random(12), (rng.choice(n, 12, replace=False), rng.integers(0, k, 12))),
                      shape=(n, k))
    A = sp.csr_matrix(A0 + U @ V.T)
    b = rng.standard_normal(n)
    lu = spla.splu(A0.tocsc())
    x, its, rel = gmres_right(A.dot, lu.solve, b, 1e-12, 20)
    assert its <= k + 1 and rel < 1e-12
    ref = spla.spsolve(A.tocsc(), b)
    assert np.linalg.norm(x - ref) < 1e-10 * np.linalg.norm(ref)
    x, its, rel = gmres_right(A.dot, lambda v: v, b, 1e-12, 4)
    assert x is None and its == 4 and rel > 1e-6


@pytest.mark.parametrize("symmetric", [False, True])
def test_krylov_mode_reuses_the_factorisation(monkeypatch, symmetric):
    """LinearSolver(krylov=True): a sequence of Newton-like tangents (values drifting by
    0.1 %, the contact couplings changing among three patterns) is solved to 1e-8 with
    GMRES on the last factorisation, without new analyses or factorisations; a matrix
    far from the factorised one fails the GMRES budget and is factorised, exactly."""
    import msfe.fe.linear as L

    monkeypatch.setattr(L, "KRYLOV_SHARE", 1e9)  # the budget KRYLOV_MAX, whatever the timing
    rng = np.random.default_rng(7)
    n = 4000
    pool = [(rng.integers(0, n, 300), rng.integers(0, n, 300)) for _ in range(3)]
    base = _matrix(n, pool[0], rng, symmetric)
    lin = LinearSolver("pardiso", symmetric=symmetric, threads=1, saddle_point=False, krylov=True)
    for j in range(8):
        drift = 1.0 + 1e-3 * j
        K = sp.csr_matrix(base * drift + 1e-3 * _matrix(n, pool[j % 3], rng, symmetric))
        b = rng.standard_normal(n)
        x = lin.solve(K, b)
        assert np.linalg.norm(K @ x - b) <= 1e-8 * np.linalg.norm(b)
    st = lin.stats()
    assert st["factorisations"] == 1 and st["analyses"] == 1
    assert st["krylov_solves"] == 7 and st["krylov_fails"] == 0
    # a different matrix: the old factorisation is no preconditioner for it
    K = sp.csr_matrix(_matrix(n, pool[1], rng, symmetric) + sp.diags(10.0 ** rng.uniform(-2, 4, n)))
    b = rng.standard_normal(n)
    x = lin.solve(K, b)
    assert np.linalg.norm(K @ x - b) <= 1e-8 * np.linalg.norm(b)
    st = lin.stats()
    assert st["krylov_fails"] == 1 and st["factorisations"] == 2
    # KRYLOV_GIVE_UP failures in a row (the one above and the next): the mode stops
    # trying for the rest of the run, the last matrix is factorised without an attempt
    monkeypatch.setattr(L, "KRYLOV_GIVE_UP", 2)
    for _ in range(2):
        K = sp.csr_matrix(_matrix(n, pool[2], rng, symmetric) + sp.diags(10.0 ** rng.uniform(-2, 4, n)))
        x = lin.solve(K, b)
        assert np.linalg.norm(K @ x - b) <= 1e-8 * np.linalg.norm(b)
    st = lin.stats()
    assert st["krylov_fails"] == 2 and st["factorisations"] == 4
    assert not lin._pardiso.krylov
    lin.release()


def _laplacian_1d(n):
    """[-1, 2, -1]: condition number ~ 4 n^2 / pi^2 (6.5e6 at n = 4000, 4e9 at 1e5)."""
    return sp.csr_matrix(sp.diags([-np.ones(n - 1), 2.0 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1]))


@pytest.mark.parametrize("symmetric", [False, True])
def test_mixed_precision_refines_to_the_float64_accuracy(monkeypatch, symmetric):
    """On a matrix of condition ~1e7 the float32 factorisation's solution is refined in
    float64 to MIXED_RTOL (at least one refinement step), the x of a float64 solve; a
    modified-Newton resolve is refined too. Below MIXED_MIN_DOF the solver stays in
    float64."""
    import msfe.fe.linear as L

    n = 4000
    rng = np.random.default_rng(5)
    K = _laplacian_1d(n) + _matrix(n, (rng.integers(0, n, 50), rng.integers(0, n, 50)), rng,
                                   symmetric) * 1e-3
    b = rng.standard_normal(n)
    x64 = LinearSolver("pardiso", symmetric=symmetric, threads=1).solve(K, b)
    small = LinearSolver("pardiso", symmetric=symmetric, threads=1, mixed=True)
    small.solve(K, b)
    assert small.stats()["mixed"] is False  # n < MIXED_MIN_DOF
    monkeypatch.setattr(L, "MIXED_MIN_DOF", 0)
    lin = LinearSolver("pardiso", symmetric=symmetric, threads=1, mixed=True)
    x = lin.solve(K, b)
    st = lin.stats()
    assert st["mixed"] is True and st["mixed_fallbacks"] == 0 and st["refinements"] >= 1
    assert np.linalg.norm(K @ x - b) <= L.MIXED_RTOL * np.linalg.norm(b)
    assert np.linalg.norm(x - x64) < 1e-6 * np.linalg.norm(x64)
    b2 = rng.standard_normal(n)
    x2 = lin.resolve(b2)
    assert np.linalg.norm(K @ x2 - b2) <= L.MIXED_RTOL * np.linalg.norm(b2)
    lin.release()


@pytest.mark.parametrize("symmetric", [False, True])
def test_mixed_precision_stops_its_refinement_at_the_requested_accuracy(monkeypatch, symmetric):
    """An inexact-Newton solve (rtol above MIXED_RTOL) ends its refinement once
    |K x - b| <= rtol |b|: fewer refinement steps than the full one on the same matrix, a
    residual within rtol but above MIXED_RTOL; rtol below MIXED_RTOL still stops at
    MIXED_RTOL; a resolve takes the same argument."""
    import msfe.fe.linear as L

    monkeypatch.setattr(L, "MIXED_MIN_DOF", 0)
    n = 4000
    rng = np.random.default_rng(7)
    K = _laplacian_1d(n) + _matrix(n, (rng.integers(0, n, 50), rng.integers(0, n, 50)), rng,
                                   symmetric) * 1e-3
    b = rng.standard_normal(n)

    def run(rtol):
        lin = LinearSolver("pardiso", symmetric=symmetric, threads=1, mixed=True)
        x = lin.solve(K, b, rtol)
        rel = np.linalg.norm(K @ x - b) / np.linalg.norm(b)
        x2 = lin.resolve(b, rtol)
        rel2 = np.linalg.norm(K @ x2 - b) / np.linalg.norm(b)
        steps = lin.stats()["refinements"]
        lin.release()
        return rel, rel2, steps

    full, full2, n_full = run(0.0)
    assert full <= L.MIXED_RTOL and full2 <= L.MIXED_RTOL
    loose, loose2, n_loose = run(1e-4)  # the float32 solve alone gives ~1e-5 here
    assert L.MIXED_RTOL < loose <= 1e-4 and loose2 <= 1e-4
    assert n_loose < n_full
    tight, _, _ = run(1e-14)  # asks for more than float64 refinement gives: MIXED_RTOL
    assert tight <= L.MIXED_RTOL


def test_mixed_precision_falls_back_to_float64(monkeypatch):
    """A matrix of condition ~4e9 is beyond float32 (its refinement does not converge): it
    is solved by a float64 factorisation, the next modified-Newton resolve uses that one,
    and after MIXED_GIVE_UP fallbacks in a row the solver stays in float64."""
    import msfe.fe.linear as L

    monkeypatch.setattr(L, "MIXED_MIN_DOF", 0)
    n = 100_000
    K = _laplacian_1d(n)
    rng = np.random.default_rng(6)
    lin = LinearSolver("pardiso", symmetric=False, threads=1, mixed=True)
    for k in range(L.MIXED_GIVE_UP):
        b = rng.standard_normal(n)
        x = lin.solve(K * (1.0 + 0.1 * k), b)
        assert np.linalg.norm(K * (1.0 + 0.1 * k) @ x - b) < 1e-8 * np.linalg.norm(b)
        if k == 0:
            x2 = lin.resolve(b)
            assert np.linalg.norm(K @ x2 - b) < 1e-8 * np.linalg.norm(b)
    st = lin.stats()
    assert st["mixed_fallbacks"] == L.MIXED_GIVE_UP and st["mixed"] is False
    x = lin.solve(K, b)  # float64 from now on, on its own handle
    assert np.linalg.norm(K @ x - b) < 1e-8 * np.linalg.norm(b)
    assert lin.stats()["mixed_fallbacks"] == L.MIXED_GIVE_UP
    lin.release()
