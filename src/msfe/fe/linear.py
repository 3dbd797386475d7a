"""Sparse linear solvers behind one interface: LinearSolver(kind).solve(K, b).

- pardiso: MKL Pardiso through pypardiso's library handle; the symbolic analysis
  (reordering, phase 11) is done on a pattern that only grows: each matrix is written into
  the union of the patterns seen so far (explicit zeros where it has no entry), so a
  Newton iteration whose contact couplings moved only factorises and solves (phase 23);
  a new entry outside the union re-analyses the larger union, unless it lies in a few
  rows only: then the matrix without those entries is factorised on the analysed pattern
  and the full one solved by GMRES preconditioned with it (PROJECT_ROWS). (On the coarse
  knee the contact couplings changed the pattern at 160 of 193 solves and the analysis
  was 60 % of the linear-solve time.) A solve whose relative residual |K x - b| / |b| exceeds 1e-8
  (a reordering and matching made on older values) is repeated after a fresh analysis.
  Symmetric-indefinite mode (mtype -2, upper triangle) when the tangent is symmetric, real
  unsymmetric (mtype 11) otherwise. With krylov=True a tangent is first solved by GMRES
  preconditioned with the last factorisation (gmres_right), within a budget set by the
  measured cost of a factorisation; a failure factorises (docs/theory.md section 4).
  With mixed=True a system of at least MIXED_MIN_DOF DOFs is factorised in float32 and
  its solution refined in float64 (iterative refinement, then GMRES on the correction),
  a matrix that float32 cannot factorise well solved in float64.
- superlu: SciPy's SuperLU (always available; fine for small models only: measured here
  it did not finish a 122k-DOF u-p solve in 300 s).
- amg: pyamg smoothed-aggregation preconditioned GMRES, for large solid-only models.
"auto" takes pardiso when it loads and the system has more than a few thousand DOF.
"""

from __future__ import annotations

import ctypes
import os
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from msfe.fe.assembly import add_keep_pattern, canonical, csr, zeros


class LinearSolverError(RuntimeError):
    pass


def cap_threads(n: int | None = None) -> int:
    """Cap BLAS/OpenMP/MKL/numba threads at the cores available (oversubscription is slow)."""
    if n is None:
        n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, str(n))
    try:
        import numba

        numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
    except Exception:  # numba threading layer may be unavailable; not fatal
        pass
    return n


def _mkl_rt_hint():
    """Point pypardiso at mkl_rt before it is imported: without PYPARDISO_MKL_RT it globs
    sys.prefix recursively at import and again at every PyPardisoSolver (~1.3 s each here,
    ~2.5 s of every process that solves); the pip wheel puts the library in sys.prefix/lib."""
    if os.environ.get("PYPARDISO_MKL_RT"):
        return
    import glob
    import site
    import sys

    for base in (sys.prefix, site.USER_BASE):
        for lib in ("lib", "Lib", "Library/bin"):
            hits = sorted(glob.glob(os.path.join(base, lib, "*mkl_rt*")), key=len)
            if hits:
                os.environ["PYPARDISO_MKL_RT"] = hits[0]
                return


def pardiso_available() -> bool:
    _mkl_rt_hint()
    try:
        import pypardiso  # noqa: F401
    except Exception:
        return False
    return True


def _scatter_py(ap, ai, ax, up, ui, out) -> int:
    """Write the CSR matrix (ap, ai, ax) into out, the values of the CSR pattern (up, ui)
    (both with sorted column indices, no duplicates), leaving out the entries that are not
    in it; returns the number of rows that had such entries. Threaded over rows under
    numba."""
    n = len(ap) - 1
    missing = np.zeros(n, np.bool_)
    for r in _prange(n):
        k, ke = up[r], up[r + 1]
        for j in range(ap[r], ap[r + 1]):
            c = ai[j]
            while k < ke and ui[k] < c:
                k += 1
            if k == ke or ui[k] != c:
                missing[r] = True
                continue
            out[k] = ax[j]
            k += 1
    return int(missing.sum())


def _strip_py(ap, ai, ax):
    """The CSR matrix without the stored zeros in the rows and columns of DOFs that have
    no nonzero off-diagonal entry in their row or column (prescribed DOFs and rigid
    slaves, eliminated with 1 on the diagonal): (bp, bi, bx), the arrays given when there
    is nothing to strip. Each pass is threaded over rows (under numba; the flags set from
    columns are only ever set to True)."""
    n = len(ap) - 1
    live = np.zeros(n, np.bool_)
    for r in _prange(n):
        for j in range(ap[r], ap[r + 1]):
            c = ai[j]
            if c != r and ax[j] != 0.0:
                live[r] = True
                live[c] = True
    cnt = np.zeros(n + 1, ap.dtype)
    for r in _prange(n):
        k = 0
        for j in range(ap[r], ap[r + 1]):
            c = ai[j]
            if c == r or (live[r] and live[c]):
                k += 1
        cnt[r + 1] = k
    for r in range(n):
        cnt[r + 1] += cnt[r]
    if cnt[n] == len(ai):
        return ap, ai, ax
    bi = np.empty(cnt[n], ai.dtype)
    bx = np.empty(cnt[n])
    for r in _prange(n):
        k = cnt[r]
        for j in range(ap[r], ap[r + 1]):
            c = ai[j]
            if c == r or (live[r] and live[c]):
                bi[k] = c
                bx[k] = ax[j]
                k += 1
    return cnt, bi, bx


def _csr_matvec_py(ap, ai, ax, x):
    n = len(ap) - 1
    y = np.empty(n)
    for r in _prange(n):  # rows are independent: threaded under numba
        acc = 0.0
        for j in range(ap[r], ap[r + 1]):
            acc += ax[j] * x[ai[j]]
        y[r] = acc
    return y


try:
    import numba

    _prange = numba.prange
    _scatter = numba.njit(cache=True, parallel=True)(_scatter_py)
    _strip = numba.njit(cache=True, parallel=True)(_strip_py)
    _csr_matvec = numba.njit(cache=True, parallel=True)(_csr_matvec_py)
except ImportError:  # numba is a core dependency; the plain loops keep this importable
    _prange = range
    _scatter = _scatter_py
    _strip = _strip_py
    _csr_matvec = _csr_matvec_py


def strip_eliminated(K: sp.csr_matrix) -> sp.csr_matrix:
    """K without the stored zeros of eliminated DOFs' rows and columns (_strip_py), with
    sorted indices and no duplicates. Those zeros are structural: the fixed pattern keeps
    every DOF's element entries, and the eliminated ones (the knee's bone-side cartilage
    layers, ~20 % of the coarse knee's entries) still made fill; without them Pardiso's
    analysis and factorisation of a coarse stance tangent take 0.77x and 0.74x the time
    (medians of 3 and 6 on 2 threads; a run of the first 12 stance frames: linear solves
    24.2 -> 20.1 s)."""
    K = canonical(K if sp.issparse(K) else sp.csr_matrix(K))
    bp, bi, bx = _strip(K.indptr, K.indices, K.data)
    if len(bi) == K.nnz:  # nothing to strip (e.g. a tangent reduced by Rigid.reduce)
        return K
    return csr(bx, bi, bp, K.shape, canonical_format=True)


# frozen-factorisation GMRES (LinearSolver(krylov=True)): a Newton tangent is first solved
# by GMRES preconditioned with the last factorisation (one Pardiso back-substitution per
# iteration, no analysis, no factorisation); the attempt is given a share of what a
# factorisation costs, measured as the run goes, and a failure factorises as before
KRYLOV_RTOL = 1e-8  # |K x - b| / |b|, as the direct path's check
KRYLOV_MAX = 40  # GMRES iterations at most (Krylov vectors kept)
KRYLOV_SHARE = 0.6  # an attempt's budget: this share of a direct solve's time
KRYLOV_MIN = 3  # fewer iterations than this in the budget: factorise directly
KRYLOV_REFRESH = 0.5  # a solve that took this share of its budget: refactorise next time
# this many failed attempts in a row: the tangents change too much between solves for the
# last factorisation to precondition them, and the mode stops trying for the run (the
# coarse knee's contact stance: 555 of 606 attempts failed, linear solves 75 -> 195 s)
KRYLOV_GIVE_UP = 8


def gmres_right(matvec, precond, b: np.ndarray, rtol: float, maxit: int):
    """Right-preconditioned GMRES from x0 = 0 (Saad 2003, section 9.3.2, without restarts):
    the residual it minimises is the unpreconditioned |b - A x|, the criterion. Classical
    Gram-Schmidt with one reorthogonalisation (Giraud et al. 2005), the small least-squares
    problem solved by Givens rotations. Returns (x, iterations, |b - A x| / |b|), x None
    when maxit iterations did not reach rtol."""
    n = b.shape[0]
    beta = float(np.linalg.norm(b))
    if beta == 0.0:
        return np.zeros(n), 0, 0.0
    V = np.empty((maxit + 1, n))
    Z = np.empty((maxit, n))
    H = np.zeros((maxit + 1, maxit))
    cs = np.zeros(maxit)
    sn = np.zeros(maxit)
    g = np.zeros(maxit + 1)
    g[0] = beta
    V[0] = b / beta
    k = 0
    rel = 1.0
    for j in range(maxit):
        Z[j] = precond(V[j])
        w = matvec(Z[j])
        h = V[: j + 1] @ w
        w -= V[: j + 1].T @ h
        h2 = V[: j + 1] @ w
        w -= V[: j + 1].T @ h2
        h += h2
        hn = float(np.linalg.norm(w))
        col = np.empty(j + 2)
        col[: j + 1] = h
        col[j + 1] = hn
        for i in range(j):  # the earlier rotations
            a, c = col[i], col[i + 1]
            col[i], col[i + 1] = cs[i] * a + sn[i] * c, -sn[i] * a + cs[i] * c
        r = float(np.hypot(col[j], col[j + 1]))
        if r == 0.0:
            break
        cs[j], sn[j] = col[j] / r, col[j + 1] / r
        col[j], col[j + 1] = r, 0.0
        H[: j + 2, j] = col
        g[j + 1] = -sn[j] * g[j]
        g[j] = cs[j] * g[j]
        k = j + 1
        rel = abs(g[j + 1]) / beta
        if rel <= rtol or hn == 0.0:
            break
        V[j + 1] = w / hn
    if k == 0:
        return None, 0, 1.0
    y = np.linalg.solve(np.triu(H[:k, :k]), g[:k]) if k > 1 else g[:1] / H[0, 0]
    x = Z[:k].T @ y
    rel = float(np.linalg.norm(b - matvec(x))) / beta  # the true residual decides
    return (x if rel <= rtol else None), k, rel


# mixed precision (LinearSolver(mixed=True), Pardiso): the factorisation in float32 (iparm
# 28) takes 0.5-0.6x the time and half the memory of the float64 one on a paper-sized
# stance tangent (2.3 vs 3.8-4.9 s; factor 0.34 vs 0.68 GB), and three refinement steps
# in float64 take |K x - b| / |b| from 1.6e-3 to 6e-11 (~0.1 s each)
SOLVE_RTOL = 1e-8  # a solve with a reused reordering and matching: redone above this
MIXED_RTOL = 1e-10  # |K x - b| / |b| the refinement reaches (the float64 solves' ~1e-12)
# unless the caller asks for less (LinearSolver.solve's rtol: an inexact Newton step whose
# linear residual is far below the Newton tolerance, Eisenstat & Walker 1996)
REFINE_MAX = 8  # refinement steps at most before GMRES takes over
MIXED_GIVE_UP = 3  # this many fallbacks to float64 in a row: float64 for the rest of the run
# systems smaller than this are factorised in float64 even with mixed=True: on the coarse
# knee (13k DOF, factorisation ~0.08 s, analyses at ~57 % of the solves) the refinement's
# ~2 extra back-substitutions and products per solve cost more than float32 saves
# (linear solves 0.123 -> 0.136 s each over the full stance)
MIXED_MIN_DOF = 50_000

# systems smaller than this are ordered by minimum degree (Pardiso iparm 2 = 0), larger ones
# by nested dissection (iparm 2 = 3). Measured on captured stance tangents: coarse knee
# (13k DOF, 0.72M entries) minimum degree 7 % less fill, 12 % fewer flops, analysis 0.84x
# and factorisation 0.8x the time; paper-sized knee (121k DOF) 1.3x the fill and 1.85x the
# flops, factorisation 1.4x. The crossover lies between the two; 30k is a guess within it
AMD_MAX_DOF = 30_000

# a tangent with entries outside the analysed pattern in at most PROJECT_ROWS rows (a few
# contact points onto new facets) is factorised without them, on the analysed pattern, and
# solved exactly by GMRES preconditioned with that factorisation (at most PROJECT_MAXIT
# iterations; the left-out part has low rank). The pattern grows (a new analysis) when that
# fails, when more rows are off it, or once the projected solves' GMRES iterations have cost
# as much as an analysis. Measured on 150 coarse stance tangents: 57 of the 97 growths had
# <= 100 such rows, 2-8 iterations each (~8 ms per iteration there against a 0.065-0.09 s
# analysis; the paper-sized knee's analysis takes ~1 s); above ~200 rows 10-20 and failures.
PROJECT_ROWS = 100
PROJECT_MAXIT = 10

# the union of the contact couplings seen grows as the contact patches travel over the
# stance (coarse knee: 16 % more entries than any one tangent by the end, and each
# factorisation 50 % slower, 0.095 -> 0.142 s); at an increment's start the union is
# dropped once it holds this much more than the matrix in hand
TRIM_GROWTH = 0.05


class _Pardiso:
    def __init__(self, symmetric: bool, threads: int, matching: bool = True,
                 krylov: bool = False, mixed: bool = False, n: int = AMD_MAX_DOF):
        _mkl_rt_hint()
        from pypardiso import PyPardisoSolver

        self.s = PyPardisoSolver(mtype=-2 if symmetric else 11)
        # a library found by pypardiso's own search: skip that search for the next solver
        name = getattr(self.s.libmkl, "_name", None)
        if name and os.path.exists(name):
            os.environ.setdefault("PYPARDISO_MKL_RT", name)
        self.symmetric = symmetric
        self.threads, self.matching, self._n = threads, matching, n
        try:
            self.s.libmkl.MKL_Set_Num_Threads(ctypes.c_int(threads))
        except AttributeError:
            pass
        self.s.set_iparm(1, 1)  # use the iparm values below, not defaults
        # fill-reducing ordering: nested dissection (METIS, its OpenMP version: analysis
        # 0.88x / 0.86x the serial one's on the coarse / paper-sized knee) for large
        # systems, minimum degree below AMD_MAX_DOF DOFs
        self.s.set_iparm(2, 0 if n < AMD_MAX_DOF else 3)
        self.s.set_iparm(10, 13)  # pivot perturbation 1e-13
        self.s.set_iparm(11, 1)  # scaling
        # weighted matching: needed for the zero pressure block of u-p (saddle-point)
        # systems; a solid-only tangent has a full diagonal, and without matching (and with
        # the OpenMP ordering) the knee's analysis takes 0.52x the time (coarse 0.089 ->
        # 0.046 s, paper-sized 1.15 -> 0.61 s), factorisation alike, residuals 2e-11 and
        # 1.5e-10 (benchmarks/bench_pardiso_options.py)
        self.s.set_iparm(13, 1 if matching else 0)
        # mixed precision: factorise in float32 (iparm 28), refine in float64 (_refine)
        self.mixed = mixed
        if mixed:
            self.s.set_iparm(28, 1)
        self._data32 = None  # float32 values of the matrix factorised (mixed)
        self._A = None  # the full matrix last factorised, for the refinement's residuals
        self._fallback = None  # a double-precision solver for what float32 cannot factorise
        self._last_fallback = False  # the last solve was the fallback's (resolve uses it)
        self.refinements = self.mixed_fallbacks = 0
        self._mixed_fails = 0
        self._U = None  # the pattern analysed: the union of every matrix's so far
        self._M = None  # the last matrix factorised (for resolve)
        self.analyses = 0
        self._trim = False  # the next solve may start the union again (trim_pattern)
        self._ia = self._ja = None  # the analysed pattern's 1-based int32 indices
        self.krylov = krylov
        self.t_direct = None  # running mean of a direct solve's wall time (s)
        self.t_iter = None  # running mean of a GMRES iteration's wall time (s)
        self._refresh = False  # the last GMRES solve neared its budget: factorise next
        self.factorisations = self.krylov_solves = self.krylov_iters = self.krylov_fails = 0
        self._fails_in_row = 0
        # projected solves (PROJECT_ROWS): their count, failures, and the wall time their
        # GMRES has cost since the last analysis, against an analysis's (running mean)
        self.projected = self.projected_fails = 0
        self._proj_cost = self.projected_s = 0.0
        self.t_analyse = None
        self.t_refine = None  # running mean of a mixed-precision refinement's wall time (s)
        self.rtol = 0.0  # the current solve's requested accuracy (LinearSolver.solve)

    def _call(self, phase: int, M: sp.csr_matrix, b: np.ndarray) -> np.ndarray:
        """pypardiso's call with the pattern's 1-based indices made once per analysis
        (pypardiso converts them at every call: ~20 ms per back-substitution of the
        paper-sized knee). In single precision the values, b and x are float32 (the
        values of M as last factorised, self._data32)."""
        from pypardiso.pardiso_wrapper import PyPardisoError

        s = self.s
        single = self.mixed
        dt = np.float32 if single else np.float64
        data = self._data32 if single else M.data
        b = np.ascontiguousarray(b, dtype=dt)
        x = np.zeros_like(b)
        err = ctypes.c_int32(0)
        i32 = ctypes.POINTER(ctypes.c_int32)
        vp = ctypes.c_void_p
        s._mkl_pardiso(s.pt.ctypes.data_as(ctypes.POINTER(s._pt_type[0])),
                       ctypes.byref(ctypes.c_int32(1)), ctypes.byref(ctypes.c_int32(1)),
                       ctypes.byref(ctypes.c_int32(s.mtype)), ctypes.byref(ctypes.c_int32(phase)),
                       ctypes.byref(ctypes.c_int32(M.shape[0])), data.ctypes.data_as(vp),
                       self._ia.ctypes.data_as(i32), self._ja.ctypes.data_as(i32),
                       s.perm.ctypes.data_as(i32),
                       ctypes.byref(ctypes.c_int32(1 if b.ndim == 1 else b.shape[1])),
                       s.iparm.ctypes.data_as(i32), ctypes.byref(ctypes.c_int32(s.msglvl)),
                       b.ctypes.data_as(vp), x.ctypes.data_as(vp), ctypes.byref(err))
        if err.value != 0:
            raise PyPardisoError(err.value)
        return x.astype(np.float64) if single else x

    def _analyse(self, M: sp.csr_matrix):
        t0 = time.perf_counter()
        self.s._check_A(M)
        self._ia = (M.indptr + 1).astype(np.int32)
        self._ja = (M.indices + 1).astype(np.int32)
        self._call(11, M, np.zeros((M.shape[0], 1)))
        self.analyses += 1
        self._proj_cost = 0.0
        dt = time.perf_counter() - t0
        self.t_analyse = dt if self.t_analyse is None else 0.7 * self.t_analyse + 0.3 * dt

    def _factor_solve(self, M: sp.csr_matrix, b: np.ndarray, check: bool,
                      projected: bool = False):
        """Factorise M and solve; None when the solution misses SOLVE_RTOL (checked in
        double precision when `check`; always in mixed precision, by its refinement).
        projected: M is the tangent self._A without its entries off the analysed pattern
        (PROJECT_ROWS); self._A is solved by refinement and GMRES preconditioned with M,
        at most PROJECT_MAXIT iterations, and the wall time that costs beyond a plain
        solve's is charged to the projected solves."""
        if self.mixed:
            self._call(22, M, np.zeros((M.shape[0], 1)))
            self.factorisations += 1
            t0 = time.perf_counter()
            x = self._refine(b, PROJECT_MAXIT if projected else None)
            dt = time.perf_counter() - t0
            if projected:  # what the refinement of a matrix on its own pattern would not cost
                self._charge(dt - (self.t_refine or 0.0))
            else:
                self.t_refine = dt if self.t_refine is None else 0.7 * self.t_refine + 0.3 * dt
            return x
        x = self._call(23, M, b)
        self.factorisations += 1
        if check:
            t0 = time.perf_counter()
            nb = float(np.linalg.norm(b))
            r = b - self._matvec(x)
            nr = float(np.linalg.norm(r))
            if nb > 0 and not nr <= SOLVE_RTOL * nb:
                d = None
                if projected and np.isfinite(nr):
                    d, _, _ = gmres_right(self._matvec, lambda v: self._call(33, M, v), r,
                                          SOLVE_RTOL * nb / nr, PROJECT_MAXIT)
                x = None if d is None else x + d
            if projected:
                self._charge(time.perf_counter() - t0)
        return x

    def _charge(self, dt: float):
        """Add a projected solve's extra wall time to the run's and the analysis's account."""
        dt = max(dt, 0.0)
        self._proj_cost += dt
        self.projected_s += dt

    def _matvec(self, v: np.ndarray) -> np.ndarray:
        A = self._A
        return _csr_matvec(A.indptr, A.indices, A.data, v)

    def _refine(self, b: np.ndarray, maxit: int | None = None):
        """x for the float32 factorisation and b by iterative refinement in float64
        (Wilkinson 1963; Higham 2002, ch. 12): x += solve(b - A x) while |b - A x| / |b|
        falls by at least half a step, then GMRES on the correction preconditioned by the
        same factorisation (Carson & Higham 2018); None if that misses MIXED_RTOL too."""
        nb = float(np.linalg.norm(b))
        if nb == 0.0:
            return np.zeros_like(b, dtype=np.float64)
        target = max(MIXED_RTOL, self.rtol)
        x = self._call(33, self._M, b)
        r = b - self._matvec(x)
        rel = float(np.linalg.norm(r)) / nb
        for _ in range(REFINE_MAX):
            if not np.isfinite(rel):
                return None
            if rel <= target:
                return x
            x1 = x + self._call(33, self._M, r)
            self.refinements += 1
            r1 = b - self._matvec(x1)
            rel1 = float(np.linalg.norm(r1)) / nb
            if not rel1 <= 0.5 * rel:
                break
            x, r, rel = x1, r1, rel1
        if not np.isfinite(rel):
            return None
        d, _, _ = gmres_right(self._matvec, lambda v: self._call(33, self._M, v), r,
                              target * nb / float(np.linalg.norm(r)),
                              KRYLOV_MAX if maxit is None else maxit)
        return None if d is None else x + d

    def solve(self, K: sp.csr_matrix, b: np.ndarray, rtol: float = 0.0) -> np.ndarray:
        self.rtol = rtol  # what the mixed-precision refinement may stop at (above MIXED_RTOL)
        if self.krylov and self._M is not None and not self._refresh and K.shape == self._M.shape:
            x = self._krylov(K, b)
            if x is not None:
                return x
        t0 = time.perf_counter()
        x = self._direct(K, b)
        dt = time.perf_counter() - t0
        self.t_direct = dt if self.t_direct is None else 0.7 * self.t_direct + 0.3 * dt
        self._refresh = False
        return x

    def _krylov(self, K: sp.csr_matrix, b: np.ndarray):
        """GMRES on K preconditioned by the last factorisation, within a budget of
        KRYLOV_SHARE of a direct solve's measured time; None when it does not converge."""
        # the first attempt, with no iteration time measured yet, is given a few iterations
        n_max = 4 if self.t_iter is None else \
            min(KRYLOV_MAX, int(KRYLOV_SHARE * self.t_direct / self.t_iter))
        if n_max < KRYLOV_MIN:
            return None
        M = self._M
        t0 = time.perf_counter()
        K = sp.csr_matrix(K)
        ap, ai, ax = K.indptr, K.indices, K.data
        x, its, _ = gmres_right(lambda v: _csr_matvec(ap, ai, ax, v),
                                lambda v: self._call(33, M, v), np.asarray(b, float),
                                KRYLOV_RTOL, n_max)
        if its:
            dt = (time.perf_counter() - t0) / (its + 1)  # + the closing residual check
            self.t_iter = dt if self.t_iter is None else 0.7 * self.t_iter + 0.3 * dt
        if x is None:
            self.krylov_fails += 1
            self._fails_in_row += 1
            if self._fails_in_row >= KRYLOV_GIVE_UP:
                self.krylov = False
            return None
        self._fails_in_row = 0
        self.krylov_solves += 1
        self.krylov_iters += its
        self._refresh = its > KRYLOV_REFRESH * n_max
        return x

    def _direct(self, K: sp.csr_matrix, b: np.ndarray) -> np.ndarray:
        A = A_full = strip_eliminated(K)
        if self.symmetric:
            A = sp.triu(A, format="csr")
            A.sort_indices()
        U = self._U
        if self._trim and U is not None and U.nnz > (1.0 + TRIM_GROWTH) * A.nnz:
            U = self._U = None
        self._trim = False
        data = None
        projected = False  # solved on the analysed pattern without entries off it
        if U is not None and U.shape == A.shape:
            data = zeros(U.nnz)  # touched before the threaded scatter (assembly.zeros)
            off = _scatter(A.indptr, A.indices, A.data, U.indptr, U.indices, data)
            projected = 0 < off <= PROJECT_ROWS and self.t_analyse is not None \
                and self._proj_cost < self.t_analyse
            if off and not projected:
                data = None
        fresh = data is None
        if fresh:  # grow the pattern: the union of the old one and this matrix's, in one
            # threaded merge (scipy's + of two patterns of ones took 0.15 s on the
            # paper-sized knee's tangents, its sort and the scatter 0.05 s more)
            if U is not None and U.shape == A.shape:
                U = add_keep_pattern(A, csr(np.zeros(U.nnz), U.indices, U.indptr, A.shape,
                                            canonical_format=True))
            else:
                U = csr(A.data.copy(), A.indices, A.indptr, A.shape, canonical_format=True)
            self._U = U  # its pattern is what later tangents are scattered into
            data = U.data
        M = csr(data, U.indices, U.indptr, A.shape, canonical_format=True)
        self._M, self._A = M, A_full
        if self.mixed:  # what every phase reads in single precision
            self._data32 = M.data.astype(np.float32)
        if fresh:
            self._analyse(M)
        x = self._factor_solve(M, b, check=not fresh, projected=projected)
        if projected:
            if x is not None and np.all(np.isfinite(x)):
                self.projected += 1
            else:  # grow the pattern after all: a fresh analysis (it resets the account)
                self.projected_fails += 1
                self._proj_cost = np.inf
                return self._direct(K, b)
        if x is None and not fresh:
            self._analyse(M)  # reordering / matching of older values: redo them
            x = self._factor_solve(M, b, check=False)
        if x is None:  # mixed precision only: float32 cannot factorise this matrix well
            self.mixed_fallbacks += 1
            self._mixed_fails += 1
            if self._mixed_fails >= MIXED_GIVE_UP:  # the run's tangents stay that way
                self._switch_to_double()
                return self._direct(K, b)
            if self._fallback is None:
                self._fallback = _Pardiso(self.symmetric, self.threads, self.matching,
                                          n=self._n)
            self._last_fallback = True
            return self._fallback._direct(K, b)
        self._mixed_fails = 0
        if self._last_fallback:  # its factorisation is not needed any more
            self._drop_fallback()
        return x

    def _drop_fallback(self):
        """Free the float64 fallback's memory (kept as an object for its counts)."""
        if self._fallback is not None:
            self._fallback.release()
            self._fallback._U = None  # its next solve analyses afresh
        self._last_fallback = False

    def _switch_to_double(self):
        """Go on in double precision: a fresh analysis on the next matrix."""
        self.release()
        self.s.pt[:] = 0
        self.mixed = False
        self.s.set_iparm(28, 0)
        self._U = None

    def trim_pattern(self):
        """Let the next solve re-analyse on its own matrix's pattern if the union has grown
        by more than TRIM_GROWTH over it (called at the start of an increment)."""
        self._trim = True

    def resolve(self, b: np.ndarray, rtol: float = 0.0) -> np.ndarray | None:
        """Solve with the last factorisation (phase 33): a modified-Newton step; None
        where mixed precision's refinement does not reach max(MIXED_RTOL, rtol)."""
        self.rtol = rtol
        if self._last_fallback:
            return self._fallback.resolve(b)
        if self.mixed:
            return self._refine(b)
        return self._call(33, self._M, b)

    def release(self):
        try:
            self.s.free_memory(everything=True)
        except Exception:
            pass
        self._drop_fallback()


class LinearSolver:
    def __init__(self, kind: str = "auto", symmetric: bool = False, threads: int | None = None,
                 saddle_point: bool = True, krylov: bool = False, mixed: bool = False):
        """saddle_point: the system has a zero (pressure) diagonal block, so Pardiso needs
        its weighted matching; False for solid-only systems. krylov: Pardiso tries
        GMRES preconditioned by its last factorisation before factorising (KRYLOV_*).
        mixed: Pardiso factorises in float32 and refines in float64 (MIXED_*), falling
        back to float64 for a matrix the refinement cannot solve."""
        self.krylov = krylov
        self.mixed = mixed
        self.threads = cap_threads(threads)
        self.symmetric = symmetric
        self.saddle_point = saddle_point
        if kind not in ("auto", "pardiso", "superlu", "amg"):
            raise LinearSolverError(f"unknown linear solver {kind!r}: use auto, pardiso, superlu or amg")
        if kind == "pardiso" and not pardiso_available():
            raise LinearSolverError("pardiso requested but pypardiso is not installed: pip install pypardiso")
        self.kind = kind
        self._pardiso = None

    def _choose(self, n: int) -> str:
        if self.kind != "auto":
            return self.kind
        return "pardiso" if (n > 3000 and pardiso_available()) else "superlu"

    def solve(self, K: sp.csr_matrix, b: np.ndarray, rtol: float = 0.0) -> np.ndarray:
        """x with K x = b. rtol: the relative residual |K x - b| / |b| the caller needs;
        only mixed-precision Pardiso stops its refinement earlier for it (it reaches
        MIXED_RTOL otherwise), the other solvers solve as accurately as they can."""
        kind = self._choose(K.shape[0])
        if kind == "pardiso":
            if self._pardiso is None:
                self._pardiso = _Pardiso(self.symmetric, self.threads, self.saddle_point,
                                         self.krylov, self.mixed and K.shape[0] >= MIXED_MIN_DOF,
                                         K.shape[0])
            x = self._pardiso.solve(K, b, rtol)
        elif kind == "superlu":
            x = spla.splu(K.tocsc(), permc_spec="COLAMD").solve(b)
        else:
            x = self._amg(K, b)
        if not np.all(np.isfinite(x)):
            raise LinearSolverError(
                "linear solve produced non-finite values: the tangent is singular "
                "(unconstrained rigid-body motion or a block with no pressure boundary?)"
            )
        return x

    def trim_pattern(self):
        """At an increment's start: the next Pardiso solve may drop the pattern union."""
        if self._pardiso is not None:
            self._pardiso.trim_pattern()

    def resolve(self, b: np.ndarray, rtol: float = 0.0) -> np.ndarray | None:
        """x for the last factorised matrix and a new right-hand side (Pardiso only; None
        when there is no factorisation to reuse); rtol as in solve."""
        if self._pardiso is None or self._pardiso._M is None:
            return None
        x = self._pardiso.resolve(b, rtol)
        return x if x is not None and np.all(np.isfinite(x)) else None

    def stats(self) -> dict:
        """Pardiso's counts: analyses, factorisations (float64 fallbacks included), the
        GMRES solves, iterations and failed attempts of the krylov mode, whether it is in
        mixed precision, its refinement steps and fallbacks, the projected solves and
        their failures, their extra wall time and an analysis's (running mean; empty for
        the other solvers)."""
        p = self._pardiso
        if p is None:
            return {}
        fb = p._fallback
        return {"analyses": p.analyses + (fb.analyses if fb else 0),
                "factorisations": p.factorisations + (fb.factorisations if fb else 0),
                "krylov_solves": p.krylov_solves, "krylov_iterations": p.krylov_iters,
                "krylov_fails": p.krylov_fails, "mixed": p.mixed,
                "refinements": p.refinements, "mixed_fallbacks": p.mixed_fallbacks,
                "projected_solves": p.projected + (fb.projected if fb else 0),
                "projected_fails": p.projected_fails + (fb.projected_fails if fb else 0),
                # their GMRES's wall time (beyond a plain refinement's), and an analysis's
                "projected_extra_s": round(p.projected_s + (fb.projected_s if fb else 0.0), 2),
                "analysis_s": round(p.t_analyse, 3) if p.t_analyse is not None else None}

    def _amg(self, K, b):
        import pyamg

        ml = pyamg.smoothed_aggregation_solver(K.tocsr(), symmetry="symmetric" if self.symmetric else "nonsymmetric")
        res = []
        x = ml.solve(b, tol=1e-10, accel="gmres", maxiter=500, residuals=res)
        if res and res[-1] > 1e-8 * max(res[0], 1e-300):
            raise LinearSolverError(f"AMG-GMRES did not converge (residual ratio {res[-1] / res[0]:.1e})")
        return x

    def release(self):
        if self._pardiso is not None:
            self._pardiso.release()
