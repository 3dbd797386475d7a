"""DOF numbering, element colouring and the CSR pattern computed once per model.

DOF layout: node i has u DOFs 3i, 3i+1, 3i+2; nodes of poroelastic blocks have one
pressure DOF each, numbered after all u DOFs (3 n_nodes + rank among pressure nodes).
The CSR pattern is built from node adjacency (elements plus any extra node groups, e.g.
springs), and kmap gives, for every element and local (i, j), the index of that entry in
the CSR value array, so each iteration fills values in place.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np
import scipy.sparse as sp


@dataclass
class DofMap:
    n_nodes: int
    p_index: np.ndarray  # (n_nodes,) pressure DOF of each node or -1

    @property
    def n_u(self) -> int:
        return 3 * self.n_nodes

    @property
    def n_dof(self) -> int:
        return self.n_u + int((self.p_index >= 0).sum())

    def u(self, nodes, comp) -> np.ndarray:
        return 3 * np.asarray(nodes, dtype=np.int64) + comp

    def p(self, nodes) -> np.ndarray:
        d = self.p_index[np.asarray(nodes, dtype=np.int64)]
        if (d < 0).any():
            raise ValueError("pressure DOF requested on nodes that belong to no poroelastic block")
        return d

    def edof(self, conn: np.ndarray, with_p: bool) -> np.ndarray:
        u = (3 * conn[:, :, None] + np.arange(3)).reshape(len(conn), 24)
        if not with_p:
            return np.ascontiguousarray(u)
        return np.ascontiguousarray(np.hstack([u, self.p_index[conn]]))


def make_dofmap(n_nodes: int, poro_conns: list[np.ndarray]) -> DofMap:
    has_p = np.zeros(n_nodes, dtype=bool)
    for c in poro_conns:
        has_p[c.ravel()] = True
    p_index = np.full(n_nodes, -1, dtype=np.int64)
    p_index[has_p] = 3 * n_nodes + np.arange(int(has_p.sum()))
    return DofMap(n_nodes, p_index)


@nb.njit(cache=True)
def _greedy_colors(conn):
    nn = conn.max() + 1 if conn.size else 0
    mask = np.zeros(nn, dtype=np.uint64)
    color = np.empty(conn.shape[0], dtype=np.int64)
    for e in range(conn.shape[0]):
        used = np.uint64(0)
        for a in range(conn.shape[1]):
            used |= mask[conn[e, a]]
        c = 0
        while (used >> np.uint64(c)) & np.uint64(1):
            c += 1
        if c >= 64:
            raise ValueError("element colouring needs more than 64 colours")
        color[e] = c
        bit = np.uint64(1) << np.uint64(c)
        for a in range(conn.shape[1]):
            mask[conn[e, a]] |= bit
    return color


def colour(conn: np.ndarray):
    """Colour classes (ptr, elems): elements of one class share no node."""
    col = _greedy_colors(np.ascontiguousarray(conn))
    order = np.argsort(col, kind="stable")
    counts = np.bincount(col) if len(col) else np.zeros(0, np.int64)
    ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return ptr, order.astype(np.int64)


@dataclass
class Pattern:
    indptr: np.ndarray
    indices: np.ndarray
    n: int

    @property
    def nnz(self) -> int:
        return len(self.indices)

    def matrix(self, data: np.ndarray, n: int | None = None) -> sp.csr_matrix:
        """The (n, n) matrix of these values (n >= self.n: empty rows and columns after
        the pattern's, e.g. reference-point DOFs), on cached 32-bit index arrays."""
        n = self.n if n is None else n
        if getattr(self, "_idx32_n", None) != n:
            ptr = np.concatenate([self.indptr, np.full(n - self.n, self.indptr[-1])])
            self._idx32, self._idx32_n = (index32(ptr), index32(self.indices)), n
        ptr, ind = self._idx32
        return csr(data, ind, ptr, (n, n), canonical_format=True)  # built sorted, unique


def build_pattern(dofmap: DofMap, groups: list[np.ndarray]) -> Pattern:
    """CSR pattern from node groups (element connectivities and any extra (k, m) node tuples)."""
    nn = dofmap.n_nodes
    keys = []
    for g in groups:
        g = np.asarray(g, dtype=np.int64)
        if g.size == 0:
            continue
        keys.append((g[:, :, None] * nn + g[:, None, :]).ravel())
    keys.append(np.arange(nn, dtype=np.int64) * (nn + 1))  # every node couples to itself
    k = np.unique(np.concatenate(keys))
    rows, cols = k // nn, k % nn
    nptr = np.zeros(nn + 1, dtype=np.int64)
    np.add.at(nptr, rows + 1, 1)
    nptr = np.cumsum(nptr)
    indptr, indices = _expand(nptr, cols, dofmap.p_index, dofmap.n_dof)
    return Pattern(indptr, indices, dofmap.n_dof)


@nb.njit(cache=True)
def _expand(nptr, ncol, p_index, ndof):
    nn = len(nptr) - 1
    rowlen_node = np.empty(nn, dtype=np.int64)
    for i in range(nn):
        c = 3 * (nptr[i + 1] - nptr[i])
        for t in range(nptr[i], nptr[i + 1]):
            if p_index[ncol[t]] >= 0:
                c += 1
        rowlen_node[i] = c
    indptr = np.zeros(ndof + 1, dtype=np.int64)
    for i in range(nn):
        for d in range(3):
            indptr[3 * i + d + 1] = rowlen_node[i]
        if p_index[i] >= 0:
            indptr[p_index[i] + 1] = rowlen_node[i]
    for r in range(ndof):
        indptr[r + 1] += indptr[r]
    indices = np.empty(indptr[ndof], dtype=np.int64)
    for i in range(nn):
        rows = [3 * i, 3 * i + 1, 3 * i + 2]
        if p_index[i] >= 0:
            rows.append(p_index[i])
        for r in rows:
            pos = indptr[r]
            for t in range(nptr[i], nptr[i + 1]):
                j = ncol[t]
                for d in range(3):
                    indices[pos] = 3 * j + d
                    pos += 1
            for t in range(nptr[i], nptr[i + 1]):
                j = ncol[t]
                if p_index[j] >= 0:
                    indices[pos] = p_index[j]
                    pos += 1
    return indptr, indices


@nb.njit(cache=True, parallel=True)
def _kmap(indptr, indices, edof):
    ne, nde = edof.shape
    out = np.empty((ne, nde * nde), dtype=np.int64)
    for e in nb.prange(ne):
        for i in range(nde):
            r = edof[e, i]
            lo = indptr[r]
            hi = indptr[r + 1]
            for j in range(nde):
                c = edof[e, j]
                a, b = lo, hi
                while a < b:
                    m = (a + b) // 2
                    if indices[m] < c:
                        a = m + 1
                    else:
                        b = m
                out[e, i * nde + j] = a
    return out


def kmap(pattern: Pattern, edof: np.ndarray) -> np.ndarray:
    """CSR value index of every element matrix entry, (ne, nde*nde)."""
    return _kmap(pattern.indptr, pattern.indices, np.ascontiguousarray(edof))


@nb.njit(cache=True, inline="always")
def _merge_row(ia, da, a, ae, ib, db, b, be, keep, masked, ind, dat, k, write):
    """Merge one row of A (entries at kept columns only when masked) with one row of B;
    the number of merged entries, written from position k when write."""
    c = 0
    if b >= be:  # most rows: nothing of B, A's (kept) entries copied without the merge's
        # comparisons
        if not masked:
            if write:
                for i in range(ae - a):
                    ind[k + i], dat[k + i] = ia[a + i], da[a + i]
            return ae - a
        for i in range(a, ae):
            if keep[ia[i]]:
                if write:
                    ind[k + c], dat[k + c] = ia[i], da[i]
                c += 1
        return c
    while True:
        if masked:
            while a < ae and not keep[ia[a]]:
                a += 1
        if a >= ae and b >= be:
            break
        if b >= be or (a < ae and ia[a] < ib[b]):
            if write:
                ind[k + c], dat[k + c] = ia[a], da[a]
            a += 1
        elif a >= ae or ib[b] < ia[a]:
            if write:
                ind[k + c], dat[k + c] = ib[b], db[b]
            b += 1
        else:
            if write:
                ind[k + c], dat[k + c] = ia[a], da[a] + db[b]
            a += 1
            b += 1
        c += 1
    return c


@nb.njit(cache=True, parallel=True)
def _merge_count(n, pa, ia, da, bs, be, ib, db, keep, masked):
    """Row pointers of the merge of row r of A (A's masked as in _merge_row) with B's
    entries bs[r]:be[r] (sorted, distinct columns), every row; threaded over rows."""
    cnt = np.zeros(n + 1, dtype=np.int64)
    dummy_i = np.empty(0, dtype=ia.dtype)
    dummy_d = np.empty(0)
    for r in nb.prange(n):
        ae = pa[r + 1] if (not masked or keep[r]) else pa[r]
        cnt[r + 1] = _merge_row(ia, da, pa[r], ae, ib, db, bs[r], be[r], keep, masked,
                                dummy_i, dummy_d, 0, False)
    for r in range(n):
        cnt[r + 1] += cnt[r]
    return cnt


@nb.njit(cache=True, parallel=True)
def _merge_fill(n, pa, ia, da, bs, be, ib, db, keep, masked, cnt, ind, dat):
    for r in nb.prange(n):
        ae = pa[r + 1] if (not masked or keep[r]) else pa[r]
        _merge_row(ia, da, pa[r], ae, ib, db, bs[r], be[r], keep, masked, ind, dat,
                   cnt[r], True)


def _merge_rows(n, pa, ia, da, bs, be, ib, db, keep, masked):
    """Row r of A merged with B's entries bs[r]:be[r], every row: counted, then filled
    (_merge_count, _merge_fill). Returns the CSR arrays (indptr in A's index type). The
    output is allocated and touched here, by numpy (zeros), not inside the compiled
    passes: numba's allocator gave the merge fresh 4 kB pages to fault in from its
    threads, numpy advises huge pages for large arrays (a paper-sized tangent's merge in
    a loop: 56-60 ms with numba's allocation, 30-32 ms with numpy's; a copy of the matrix
    10 ms; the touch adds ~10 ms, repaid in a run: see zeros).
    """
    cnt = _merge_count(n, pa, ia, da, bs, be, ib, db, keep, masked)
    ind = zeros(cnt[n], dtype=ia.dtype)
    dat = zeros(cnt[n])
    _merge_fill(n, pa, ia, da, bs, be, ib, db, keep, masked, cnt, ind, dat)
    return cnt.astype(pa.dtype), ind, dat


def _csr_union_add(n, pa, ia, da, pb, ib, db, keep, masked):
    """A + B on the union of the patterns (both canonical CSR); with masked, A's entries
    outside the rows and columns where keep holds are left out."""
    return _merge_rows(n, pa, ia, da, pb[:n], pb[1:], ib, db, keep, masked)


def _csr_add_coo(n, pa, ia, da, rows, cols, vals, keep, masked):
    """A + B for B given as COO triplets (duplicates summed), on the union of the patterns
    (A canonical CSR); with masked, A's entries outside the rows and columns where keep
    holds are left out. B is put in row-major order with sorted columns, duplicates
    summed (_coo_rows), then each row merged with A's (_merge_rows)."""
    bp, be, bi, bd = _coo_rows(n, rows, cols, vals, ia[:0])
    return _merge_rows(n, pa, ia, da, bp[:n], be, bi, bd, keep, masked)


@nb.njit(cache=True, parallel=True)
def _coo_rows(n, rows, cols, vals, itype):
    """COO triplets in row-major order with sorted columns, duplicates summed in place:
    (row pointers, end of each row's distinct entries, columns in itype's type, values)."""
    m = len(rows)
    # row-major order with columns sorted: counting sort by column, then a stable one by
    # row (two linear passes; a comparison sort per row took 3x as long)
    cc = np.zeros(n + 1, dtype=np.int64)
    for k in range(m):
        cc[cols[k] + 1] += 1
    for c in range(n):
        cc[c + 1] += cc[c]
    by_col = np.empty(m, dtype=np.int64)
    for k in range(m):
        by_col[cc[cols[k]]] = k
        cc[cols[k]] += 1
    bp = np.zeros(n + 1, dtype=np.int64)
    for k in range(m):
        bp[rows[k] + 1] += 1
    for r in range(n):
        bp[r + 1] += bp[r]
    fill = bp[:n].copy()
    bi = np.empty(m, dtype=itype.dtype)
    bd = np.empty(m)
    for t in range(m):
        k = by_col[t]
        r = rows[k]
        bi[fill[r]], bd[fill[r]] = cols[k], vals[k]
        fill[r] += 1
    be = np.empty(n, dtype=np.int64)  # end of each row's distinct entries, summed in place
    for r in nb.prange(n):
        w = bp[r]
        for i in range(bp[r], bp[r + 1]):
            if i > bp[r] and bi[i] == bi[w - 1]:
                bd[w - 1] += bd[i]
            else:
                bi[w], bd[w] = bi[i], bd[i]
                w += 1
        be[r] = w
    return bp, be, bi, bd


def zeros(shape, dtype=np.float64) -> np.ndarray:
    """np.zeros for a large array that threaded compiled loops fill next (merged CSR
    arrays, the linear solver's pattern values): its pages are touched here, by numpy's
    sequential fill, instead of on first write inside the loop, where the page faults of
    fresh memory (np.zeros maps it lazily) cost more. Measured in a paper-sized stance run
    (cProfile, the same 9 increments resumed): a tangent merge's fill 93 -> 21 ms per call
    plus 29 ms for this touch, the linear solver's scatter 53 -> 13.5 ms. In a tight loop
    that gets the same freed memory back the faults vanish and the touch only costs its
    ~10 ms per 100 MB; the element tangent values (System.evaluate) are left lazy: touched
    first, the per-call times in the run did not change."""
    a = np.empty(shape, dtype)
    a.fill(0)
    return a


def csr(data, indices, indptr, shape, canonical_format=False) -> sp.csr_matrix:
    """A CSR matrix on the given arrays. With 32-bit indices scipy takes them as they are;
    64-bit ones it scans and copies at every construction (the coarse knee's tangent: 2-4
    ms each, several per Newton step). canonical_format: the caller knows the rows are
    sorted and free of duplicates (scipy would otherwise check when asked)."""
    M = sp.csr_matrix((data, indices, indptr), shape=shape, copy=False)
    if canonical_format:
        M.has_canonical_format = True
    return M


def index32(a: np.ndarray) -> np.ndarray:
    """a as int32 when its values fit (the sparse index arrays scipy and Pardiso take)."""
    if a.dtype == np.int32 or (a.size and int(a.max()) >= 2**31):
        return a
    return a.astype(np.int32)


def canonical(M: sp.csr_matrix) -> sp.csr_matrix:
    """M with sorted indices and no duplicates, without touching the caller's arrays (they
    may be shared with the fixed Pattern)."""
    M = M.tocsr()
    if not M.has_canonical_format:
        M = M.copy()
        M.sum_duplicates()
    return M


def add_keep_pattern(A: sp.csr_matrix, B: sp.csr_matrix, keep: np.ndarray | None = None
                     ) -> sp.csr_matrix:
    """A + B on the union of both patterns, explicit zeros kept (scipy's + drops them, which
    changes the pattern from one iteration to the next and forces a new Pardiso analysis).
    keep (bool, per row/column): A's entries outside the rows and columns where it holds
    are left out (B is taken whole)."""
    A, B = canonical(A), canonical(B)
    n = A.shape[0]
    masked = keep is not None
    kp = np.ascontiguousarray(keep, dtype=np.bool_) if masked else np.ones(1, np.bool_)
    ptr, ind, dat = _csr_union_add(n, A.indptr, A.indices, A.data, B.indptr, B.indices, B.data,
                                   kp, masked)
    return csr(dat, ind, ptr, A.shape, canonical_format=True)  # merged rows: canonical


def add_coo_keep_pattern(A: sp.csr_matrix, rows, cols, vals, keep: np.ndarray | None = None
                         ) -> sp.csr_matrix:
    """add_keep_pattern(A, B) for B given as COO triplets (rows, cols, vals; duplicates are
    summed), in one threaded pass instead of scipy's COO -> CSR conversion, its sort and
    duplicate sum, and the union merge (the coarse knee's contact block: 144k triplets onto
    a 0.8M-entry tangent, 19-20 -> 6-8 ms with the 32-bit pattern matrix)."""
    A = canonical(A)
    masked = keep is not None
    kp = np.ascontiguousarray(keep, dtype=np.bool_) if masked else np.ones(1, np.bool_)
    ptr, ind, dat = _csr_add_coo(A.shape[0], A.indptr, A.indices, A.data,
                                 np.ascontiguousarray(rows, dtype=np.int64),
                                 np.ascontiguousarray(cols, dtype=np.int64),
                                 np.ascontiguousarray(vals, dtype=np.float64), kp, masked)
    return csr(dat, ind, ptr, A.shape, canonical_format=True)
