"""Frictionless contact between element-face surfaces, against rigid planes, and ties.

Contact points on the slave surface (its nodes, or n_g x n_g Gauss points per slave face,
the default) are projected onto the master's bilinear quad facets (closest point, Newton
on (s, t)); candidate facets come from a bucket grid rebuilt at every evaluation. The
normal gap g = (x_s - x_m(s, t)) . n_m is positive when open and negative when
penetrating; the contact pressure is p = <lambda - eps g> (Macaulay bracket) with lambda
interpolated from augmented-Lagrangian multipliers at the slave nodes (0 in pure penalty)
and eps the penalty in MPa/mm. On one facet the point's term derives from the potential
    W = A <lambda - eps g>^2 / (2 eps)      (A: the point's reference area)
(its tangent, with the change of the projection point and of the normal, symmetric);
near a facet's edge the point's traction is blended over the facets that meet there,
and at the master's rim it fades out (weights c_i, C20 and C22), and the tangent is the
exact derivative of that residual, weights included (unsymmetric). Equations and sources
in docs/theory.md part F.

Surfaces are impermeable: nothing is added to pore-pressure rows.

Usage: Model(..., interactions=[Contact("tf_med", slave="tib_med", master="fem_med")]),
with master either a surface name or a RigidPlane. Output per increment under
/interactions/<name>/: gap, pressure (per slave node, `Contact.slave_nodes` order =
np.unique of the slave face nodes; pressure = nodal contact force / tributary area),
force (3,) total force on the slave surface, area (1,) slave area with p > 0.01 MPa.
Tied pairs write force (3,) and traction (ns, 3) instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from msfe.fe.interactions import Contribution
from msfe.fe.model import Amplitude, ModelError, factor

AREA_THRESHOLD = 0.01  # MPa: contact area = slave area with p above this (the paper's rule)
_SV = np.array([-1.0, 1.0, 1.0, -1.0])
_TV = np.array([-1.0, -1.0, 1.0, 1.0])


@dataclass
class RigidPlane:
    """Analytic rigid flat: points y with (y - point) . normal <= 0 are inside the body.

    normal is the body's outward normal (pointing toward the slave). The plane translates
    by motion * amplitude(t).
    """

    point: tuple[float, float, float]
    normal: tuple[float, float, float]
    motion: tuple[float, float, float] = (0.0, 0.0, 0.0)
    amplitude: Amplitude | None = None


# ------------------------------------------------------------------ numba kernels

@nb.njit(cache=True)
def _facet_at(P, s, t):
    """x_m, a_1, a_2, x_m,st of the bilinear quad P (4, 3) at (s, t), as 12 scalars."""
    n0 = 0.25 * (1 - s) * (1 - t)
    n1 = 0.25 * (1 + s) * (1 - t)
    n2 = 0.25 * (1 + s) * (1 + t)
    n3 = 0.25 * (1 - s) * (1 + t)
    out = np.empty((4, 3))
    for k in range(3):
        p0, p1, p2, p3 = P[0, k], P[1, k], P[2, k], P[3, k]
        out[0, k] = n0 * p0 + n1 * p1 + n2 * p2 + n3 * p3
        out[1, k] = 0.25 * ((1 - t) * (p1 - p0) + (1 + t) * (p2 - p3))
        out[2, k] = 0.25 * ((1 - s) * (p3 - p0) + (1 + s) * (p2 - p1))
        out[3, k] = 0.25 * (p0 - p1 + p2 - p3)
    return out


@nb.njit(cache=True)
def _project(P, x):
    """Closest point of x on the bilinear quad P (4, 3): (s, t, converged).

    Newton on the squared distance, with Gauss-Newton steps (the metric alone, without the
    curvature term d . x_st) for the first step from the centre, which is then the exact
    projection onto a parallelogram, and wherever the Hessian is indefinite. When the first
    step lands far outside the facet the search gives up early (not converged): most
    candidate facets of a point are neighbours of its own. (Full Newton steps wandered
    for 25 iterations on a warped meniscal facet of the paper-sized knee whose Hessian at
    the centre is indefinite, and converged 1e-6 of a Newton step later: the point's
    13 N contact force came and went, a jump in the residual.)"""
    s = 0.0
    t = 0.0
    ds = 0.0
    dt = 0.0
    for it in range(25):
        f = _facet_at(P, s, t)
        r1 = 0.0
        r2 = 0.0
        m11 = 0.0
        m22 = 0.0
        m12 = 0.0
        h = 0.0
        for k in range(3):
            d = x[k] - f[0, k]
            r1 += d * f[1, k]
            r2 += d * f[2, k]
            m11 += f[1, k] * f[1, k]
            m22 += f[2, k] * f[2, k]
            m12 += f[1, k] * f[2, k]
            h += d * f[3, k]
        j12 = m12 - h
        det = m11 * m22 - j12 * j12
        if it == 0 or det <= 0.0:  # Gauss-Newton: the first step, and where H is indefinite
            j12 = m12
            det = m11 * m22 - j12 * j12
        if det == 0.0:
            return s, t, False
        ds = (m22 * r1 - j12 * r2) / det
        dt = (m11 * r2 - j12 * r1) / det
        s += ds
        t += dt
        if it == 0 and max(abs(s), abs(t)) > 2.5:
            return s, t, False
        s = min(max(s, -3.0), 3.0)
        t = min(max(t, -3.0), 3.0)
        if abs(ds) + abs(dt) < 1e-13:
            return s, t, True
    return s, t, abs(ds) + abs(dt) < 1e-8


@nb.njit(cache=True)
def _gap(P, x, s, t):
    f = _facet_at(P, s, t)
    n = np.empty(3)
    n[0] = f[1, 1] * f[2, 2] - f[1, 2] * f[2, 1]
    n[1] = f[1, 2] * f[2, 0] - f[1, 0] * f[2, 2]
    n[2] = f[1, 0] * f[2, 1] - f[1, 1] * f[2, 0]
    nn = np.sqrt(n[0] ** 2 + n[1] ** 2 + n[2] ** 2)
    g = 0.0
    for k in range(3):
        n[k] /= nn
        g += (x[k] - f[0, k]) * n[k]
    return g, n


@nb.njit(cache=True)
def _try_facet(P, xa, na, radius):
    """(eligible, s, t, g) of the point xa (slave normal na) on the facet P, the rules of
    _search."""
    s, t, ok = _project(P, xa)
    if not ok:
        return False, s, t, 0.0
    g, n = _gap(P, xa, s, t)
    if abs(g) > radius or n[0] * na[0] + n[1] * na[1] + n[2] * na[2] >= 0.0:
        return False, s, t, g
    return True, s, t, g


_NO_PREV = np.empty(0, np.int64)


def _search(xs, nrm_s, xc, fm, radius, tol_out, prev=None):
    """_search_points (below) with prev optional."""
    return _search_points(xs, nrm_s, xc, fm, radius, tol_out, _NO_PREV if prev is None else
                          np.ascontiguousarray(prev, dtype=np.int64))


@nb.njit(cache=True, parallel=True)
def _search_points(xs, nrm_s, xc, fm, radius, tol_out, prev):
    """For each slave point: master facet (-1 if none), (s, t), gap.

    Candidates come from a uniform bucket grid over facet boxes padded by `radius`
    (keys sorted once; each slave binary-searches its cell). A facet is eligible when the
    projection converged, |g| <= radius, the facet faces the slave (n_m . n_s < 0) and
    max(|s|, |t|) <= 1 + tol_out. Preference: projections inside the facet by smallest
    |g|, else the smallest excursion outside (dead zones at convex kinks).

    prev (per point, -1 for none; e.g. the last search's facets) is tried first: once a
    projection inside a facet is known, a candidate whose box lies farther from the point
    than that |g| cannot beat it (a closest-point gap is the distance to a point of the
    facet, which lies in its box) and is not projected. The choice is the same as without
    prev except between facets at equal |g| (a point on their shared edge), where prev
    keeps its facet.
    """
    nf = fm.shape[0]
    ns = xs.shape[0]
    facet = np.full(ns, -1, np.int64)
    xi = np.zeros((ns, 2))
    gap = np.full(ns, np.inf)
    if nf == 0 or ns == 0:
        return facet, xi, gap
    lo = np.empty((nf, 3))
    hi = np.empty((nf, 3))
    ext = 0.0
    for f in range(nf):
        for k in range(3):
            a = xc[fm[f, 0], k]
            b = a
            for c in range(1, 4):
                v = xc[fm[f, c], k]
                a = min(a, v)
                b = max(b, v)
            lo[f, k] = a - radius
            hi[f, k] = b + radius
        e = max(hi[f, 0] - lo[f, 0], max(hi[f, 1] - lo[f, 1], hi[f, 2] - lo[f, 2]))
        ext += e
    cell = ext / nf
    g0 = np.empty(3)
    nc = np.empty(3, np.int64)
    for k in range(3):
        g0[k] = lo[:, k].min()
        nc[k] = int((hi[:, k].max() - g0[k]) / cell) + 1
    cnt = 0
    for f in range(nf):
        n_ = 1
        for k in range(3):
            n_ *= int((hi[f, k] - g0[k]) / cell) - int((lo[f, k] - g0[k]) / cell) + 1
        cnt += n_
    keys = np.empty(cnt, np.int64)
    ids = np.empty(cnt, np.int64)
    q = 0
    for f in range(nf):
        i0 = int((lo[f, 0] - g0[0]) / cell)
        i1 = int((hi[f, 0] - g0[0]) / cell)
        j0 = int((lo[f, 1] - g0[1]) / cell)
        j1 = int((hi[f, 1] - g0[1]) / cell)
        k0 = int((lo[f, 2] - g0[2]) / cell)
        k1 = int((hi[f, 2] - g0[2]) / cell)
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                for k in range(k0, k1 + 1):
                    keys[q] = (i * nc[1] + j) * nc[2] + k
                    ids[q] = f
                    q += 1
    order = np.argsort(keys)
    keys = keys[order]
    ids = ids[order]
    for a in nb.prange(ns):  # the slave points are independent: threaded
        P = np.empty((4, 3))
        out = False
        key = 0
        for k in range(3):
            v = (xs[a, k] - g0[k]) / cell
            if v < 0 or v >= nc[k]:
                out = True
            else:
                key = key * nc[k] + int(v)
        if out:
            continue
        r0 = np.searchsorted(keys, key)
        best_in = np.inf
        best_out = np.inf
        f0 = prev[a] if len(prev) == ns else -1
        # r = r0 - 1 stands for the last facet f0, tried before the cell's candidates
        for r in range(r0 - 1, len(keys)):
            if r < r0:
                if f0 < 0 or f0 >= nf:
                    continue
                f = f0
            else:
                if keys[r] != key:
                    break
                f = ids[r]
                if f == f0:
                    continue
            inside_box = True
            d2 = 0.0  # squared distance to the facet's own (unpadded) box
            for k in range(3):
                if xs[a, k] < lo[f, k] or xs[a, k] > hi[f, k]:
                    inside_box = False
                e = max(lo[f, k] + radius - xs[a, k], xs[a, k] - hi[f, k] + radius, 0.0)
                d2 += e * e
            if not inside_box or d2 > best_in * best_in:
                continue
            for c in range(4):
                for k in range(3):
                    P[c, k] = xc[fm[f, c], k]
            ok, s, t, g = _try_facet(P, xs[a], nrm_s[a], radius)
            if not ok:
                continue
            exc = max(abs(s), abs(t)) - 1.0
            if exc <= 1e-9:
                if abs(g) < best_in:
                    best_in = abs(g)
                    facet[a] = f
                    xi[a, 0] = s
                    xi[a, 1] = t
                    gap[a] = g
            elif exc <= tol_out and best_in == np.inf and exc < best_out:
                best_out = exc
                facet[a] = f
                xi[a, 0] = s
                xi[a, 1] = t
                gap[a] = g
    return facet, xi, gap


@nb.njit(cache=True)
def _point_block(xsa, ws, P, s, t, Re, Ke, want_K, coef_p, coef_k, wk):
    """Residual coef_p * dg/dq and tangent coef_k dg dg + coef_p d2g/dq2 of one contact point.

    The point is x_s = sum_a ws_a x_a over k slave nodes (k = 1: a node; k = 4: a Gauss
    point of a slave face), q = (x_a..., x_m0..x_m3), d = 3 (k + 4). With coef_p = -p A
    and coef_k = eps A this is the point's contribution (docs/theory.md part F, C5-C9).
    wk (9, >= d) is scratch space (rows G, T_1, T_2, N_1, N_2, D_1, D_2, W_1, W_2).
    """
    k_s = ws.shape[0]
    d = 3 * (k_s + 4)
    o = 3 * k_s
    N = np.empty(4)
    dN = np.empty((4, 2))
    xb = np.zeros(3)
    a1 = np.zeros(3)
    a2 = np.zeros(3)
    a12 = np.zeros(3)
    for b in range(4):
        sb = _SV[b]
        tb = _TV[b]
        N[b] = 0.25 * (1 + sb * s) * (1 + tb * t)
        dN[b, 0] = 0.25 * sb * (1 + tb * t)
        dN[b, 1] = 0.25 * tb * (1 + sb * s)
        for k in range(3):
            xb[k] += N[b] * P[b, k]
            a1[k] += dN[b, 0] * P[b, k]
            a2[k] += dN[b, 1] * P[b, k]
            a12[k] += 0.25 * sb * tb * P[b, k]
    n = np.cross(a1, a2)
    n /= np.sqrt(n[0] ** 2 + n[1] ** 2 + n[2] ** 2)
    g = 0.0
    for k in range(3):
        g += (xsa[k] - xb[k]) * n[k]
    G = wk[0]
    for k in range(3):
        for c in range(k_s):
            G[3 * c + k] = ws[c] * n[k]
        for b in range(4):
            G[o + 3 * b + k] = -N[b] * n[k]
    for i in range(d):
        Re[i] = coef_p * G[i]
    if not want_K:
        return g
    a = np.empty((2, 3))
    a[0] = a1
    a[1] = a2
    m = np.empty((2, 2))
    for i in range(2):
        for j in range(2):
            m[i, j] = a[i, 0] * a[j, 0] + a[i, 1] * a[j, 1] + a[i, 2] * a[j, 2]
    k12 = n[0] * a12[0] + n[1] * a12[1] + n[2] * a12[2]
    kap = np.array([[0.0, k12], [k12, 0.0]])
    detm = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
    mi = np.array([[m[1, 1], -m[0, 1]], [-m[1, 0], m[0, 0]]]) / detm
    A = m - g * kap
    detA = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    Ai = np.array([[A[1, 1], -A[0, 1]], [-A[1, 0], A[0, 0]]]) / detA
    T = wk[1:3]  # a_alpha . (dx_s - N_b dx_b)
    Nv = wk[3:5]  # n . (dN_b,alpha dx_b)
    Nv[:, :d] = 0.0
    for al in range(2):
        for k in range(3):
            for c in range(k_s):
                T[al, 3 * c + k] = ws[c] * a[al, k]
            for b in range(4):
                T[al, o + 3 * b + k] = -N[b] * a[al, k]
                Nv[al, o + 3 * b + k] = dN[b, al] * n[k]
    D = wk[5:7]  # d xi^gamma / dq
    D[:, :d] = 0.0
    for ga in range(2):
        for be in range(2):
            for i in range(d):
                D[ga, i] += Ai[ga, be] * (T[be, i] + g * Nv[be, i])
    W = wk[7:9]  # n . d a_alpha = Nv_alpha + kappa_alpha,gamma D_gamma
    for al in range(2):
        for i in range(d):
            W[al, i] = Nv[al, i] + kap[al, 0] * D[0, i] + kap[al, 1] * D[1, i]
    for i in range(d):
        for j in range(d):
            h = 0.0
            for al in range(2):
                for be in range(2):
                    h -= mi[al, be] * T[be, i] * W[al, j]
                h -= Nv[al, i] * D[al, j]
            Ke[i, j] = coef_k * G[i] * G[j] + coef_p * h
    # the Hessian is symmetric; remove round-off asymmetry
    for i in range(d):
        for j in range(i + 1, d):
            v = 0.5 * (Ke[i, j] + Ke[j, i])
            Ke[i, j] = v
            Ke[j, i] = v
    return g


def smooth_pressure(z, w):
    """Contact pressure p(z) and dp/dz of the trial pressure z = lambda - eps g: the
    Macaulay bracket <z> with a C1 quadratic blend (z + w/2)^2 / (2 w) over |z| < w/2
    (w in MPa, scalar or per point; w = 0: exact bracket). docs/theory.md part F (C16)."""
    z = np.asarray(z, dtype=float)
    w = np.broadcast_to(np.asarray(w, dtype=float), z.shape)
    ws = np.where(w > 0, w, 1.0)
    band = (w > 0) & (np.abs(z) < 0.5 * w)
    up = z >= np.where(w > 0, 0.5 * w, 0.0)
    p = np.where(up, np.maximum(z, 0.0), np.where(band, (z + 0.5 * ws) ** 2 / (2 * ws), 0.0))
    dp = np.where(up & (z > 0), 1.0, np.where(band, (z + 0.5 * ws) / ws, 0.0))
    return p, dp


@nb.njit(cache=True)
def _smooth_p(z, w):
    if w <= 0.0:
        return (z, 1.0) if z > 0.0 else (0.0, 0.0)
    if z >= 0.5 * w:
        return z, 1.0
    if z <= -0.5 * w:
        return 0.0, 0.0
    return (z + 0.5 * w) ** 2 / (2 * w), (z + 0.5 * w) / w


@nb.njit(cache=True)
def _fade(s, t, tol):
    """Weight of a point projected outside its facet by exc = max(|s|, |t|) - 1 (accepted
    up to tol): 1 - 3 r^2 + 2 r^3, r = exc / tol, so a point leaving the master's
    boundary loses its force continuously instead of at once (theory C20)."""
    exc = max(abs(s), abs(t)) - 1.0
    if exc <= 0.0 or tol <= 0.0:
        return 1.0
    r = min(exc / tol, 1.0)
    return 1.0 - r * r * (3.0 - 2.0 * r)


@nb.njit(cache=True)
def _phi(exc, band):
    """Blend weight of a facet onto which a point projects with excursion exc:
    1 for exc <= -band, 0 for exc >= band, the C1 step 1/2 - (3 r - r^3)/4 (r = exc / band)
    between, so phi(-e) + phi(e) = 1 across a straight edge (theory C22)."""
    if band <= 0.0:
        return 1.0 if exc <= 0.0 else 0.0
    r = exc / band
    if r <= -1.0:
        return 1.0
    if r >= 1.0:
        return 0.0
    return 0.5 - 0.25 * r * (3.0 - r * r)


@nb.njit(cache=True)
def _dphi(exc, band):
    if band <= 0.0:
        return 0.0
    r = exc / band
    if r <= -1.0 or r >= 1.0:
        return 0.0
    return -0.75 * (1.0 - r * r) / band


@nb.njit(cache=True)
def _candidates(xsa, nrma, xc, fm, fadj, f0, s0, t0, radius, band, tol_out, cf, cxi):
    """The point's facets to blend (theory C22): its own f0 (the search's choice) and the
    facets sharing a node with f0 onto which it projects with exc < max(band, tol_out),
    facing it and within the search radius. Fills cf, cxi; returns how many."""
    cf[0] = f0
    cxi[0, 0] = s0
    cxi[0, 1] = t0
    n = 1
    if band <= 0.0:
        return n
    lim = max(band, tol_out)
    P = np.empty((4, 3))
    for j in range(fadj.shape[1]):
        f = fadj[f0, j]
        if f < 0:
            break
        for c in range(4):
            for k in range(3):
                P[c, k] = xc[fm[f, c], k]
        s, t, ok = _project(P, xsa)
        if not ok or max(abs(s), abs(t)) - 1.0 >= lim:
            continue
        g, nv = _gap(P, xsa, s, t)
        if abs(g) > radius or nv[0] * nrma[0] + nv[1] * nrma[1] + nv[2] * nrma[2] >= 0.0:
            continue
        cf[n] = f
        cxi[n, 0] = s
        cxi[n, 1] = t
        n += 1
    return n


@nb.njit(cache=True)
def _dfade(exc, tol):
    """d fade / d exc of _fade (theory C20)."""
    if exc <= 0.0 or tol <= 0.0 or exc >= tol:
        return 0.0
    r = exc / tol
    return 6.0 * r * (r - 1.0) / tol


@nb.njit(cache=True)
def _weights(cxi, n, band, tol_out, c, dcx):
    """c_i = w_i fade_i, w_i = phi_i / sum_j phi_j (theory C20, C22), and dc_i / dexc_j
    (dcx, n x n). One facet, or none within the band (then all lie past it, and past
    tol_out <= band, where the fade is 0): its rim fade alone."""
    S = 0.0
    for i in range(n):
        S += _phi(max(abs(cxi[i, 0]), abs(cxi[i, 1])) - 1.0, band)
    for i in range(n):
        exc = max(abs(cxi[i, 0]), abs(cxi[i, 1])) - 1.0
        fa = _fade(cxi[i, 0], cxi[i, 1], tol_out)
        for j in range(n):
            dcx[i, j] = 0.0
        if n == 1 or S <= 0.0:
            c[i] = fa if i == 0 else 0.0
            if i == 0:
                dcx[0, 0] = _dfade(exc, tol_out)
            continue
        ph = _phi(exc, band)
        w = ph / S
        c[i] = w * fa
        for j in range(n):
            excj = max(abs(cxi[j, 0]), abs(cxi[j, 1])) - 1.0
            dw = -ph * _dphi(excj, band) / (S * S)
            if j == i:
                dw += _dphi(exc, band) / S
            dcx[i, j] = fa * dw
        dcx[i, i] += w * _dfade(exc, tol_out)


@nb.njit(cache=True)
def _assemble(xs, nrm, xc, pn, pw, fm, fadj, facet, xi, area, eps, lam, want_K, g_touch, w,
              radius, band, tol_out):
    """COO contributions of the active contact points; (R_idx, R_val, rows, cols, vals, p).

    Point i sits at xs[i] = sum_a pw[i, a] x[pn[i, a]]. Its traction is blended over its
    candidate facets (_candidates), sum_i c_i p_i A G_i with G_i = dg_i/dq; the tangent is
    the exact derivative, including that of the weights c_i through the facets'
    projection points (theory C20, C22). With w = 0 (exact bracket) a facet is active when
    lambda - eps g > -eps g_touch, so surfaces that just touch (g = 0 to round-off) already
    carry the penalty stiffness (with zero force): a load-controlled first contact from
    touching is solvable. With w > 0 (smoothed bracket) active means z > -w/2 and the
    tangent carries dp/dz.
    """
    npt, k_s = pn.shape
    nmax = fadj.shape[1] + 1
    d1 = 3 * (k_s + 4)  # one facet's block
    o = 3 * k_s
    ncand, CF, CXI, CC, CP, CDP, DCX, p, _ = _point_states(
        xs, nrm, xc, fm, fadj, facet, xi, lam, eps, w, g_touch, radius, band, tol_out)
    P = np.empty((4, 3))
    nR = 0
    nK = 0
    for a in range(npt):
        dt_ = 3 * (k_s + 4 * ncand[a])
        if ncand[a] > 0:
            nR += dt_
            if want_K:
                nK += dt_ * dt_
    R_idx = np.empty(nR, np.int64)
    R_val = np.zeros(nR)
    rows = np.empty(nK, np.int64)
    cols = np.empty(nK, np.int64)
    vals = np.zeros(nK)
    Re = np.empty(d1)
    Ke = np.empty((d1, d1))
    wk = np.empty((9, d1))
    dmax = 3 * (k_s + 4 * nmax)
    Gs = np.zeros((nmax, dmax))  # dg_i / dq in the point's combined DOF layout
    Ex = np.zeros((nmax, dmax))  # dexc_i / dq
    Kt = np.zeros((dmax, dmax))
    Rt = np.zeros(dmax)
    dofs = np.empty(dmax, np.int64)
    # a point whose DOFs are those of the last one written (the Gauss points of one slave
    # face on the same facets) adds its block to that one's entries instead of writing new
    # ones: the paper-sized knee's stance tangents had 2.5M contact triplets
    last = np.empty(dmax, np.int64)
    d_last = -1
    qR0 = qK0 = 0  # where the last point's entries start
    qR = 0
    qK = 0
    for a in range(npt):
        n = ncand[a]
        if n == 0:
            continue
        dt_ = 3 * (k_s + 4 * n)
        for cc in range(k_s):
            for k in range(3):
                dofs[3 * cc + k] = 3 * pn[a, cc] + k
        for i in range(n):
            for cc in range(4):
                for k in range(3):
                    dofs[o + 12 * i + 3 * cc + k] = 3 * fm[CF[a, i], cc] + k
        same = dt_ == d_last
        if same:
            for r in range(dt_):
                if dofs[r] != last[r]:
                    same = False
                    break
        Rt[:dt_] = 0.0
        if want_K:
            Kt[:dt_, :dt_] = 0.0
            Gs[:n, :dt_] = 0.0
            Ex[:n, :dt_] = 0.0
        for i in range(n):
            for cc in range(4):
                for k in range(3):
                    P[cc, k] = xc[fm[CF[a, i], cc], k]
            ci = CC[a, i]
            _point_block(xs[a], pw[a], P, CXI[a, i, 0], CXI[a, i, 1], Re, Ke, want_K,
                         -CP[a, i] * area[a] * ci, CDP[a, i] * eps[a] * area[a] * ci, wk)
            # dexc/dq = sign(s) ds/dq where |s| >= |t|, else sign(t) dt/dq (rows 5, 6 of wk)
            al = 0 if abs(CXI[a, i, 0]) >= abs(CXI[a, i, 1]) else 1
            sg = 1.0 if CXI[a, i, al] > 0 else -1.0
            # local (slave, facet i's 4 nodes) -> combined index
            for r in range(d1):
                R_r = r if r < o else o + 12 * i + (r - o)
                Rt[R_r] += Re[r]
                if want_K:
                    Gs[i, R_r] = wk[0, r]
                    Ex[i, R_r] = sg * wk[5 + al, r]
                    for col in range(d1):
                        C_c = col if col < o else o + 12 * i + (col - o)
                        Kt[R_r, C_c] += Ke[r, col]
        if want_K:
            # the weights' own variation: sum_i (-p_i A) G_i (x) dc_i/dq, unsymmetric; with
            # one facet it is the rim fade's (without it Newton is linear at the rim, C20)
            for i in range(n):
                if CP[a, i] == 0.0:
                    continue
                cpa = -CP[a, i] * area[a]
                for j in range(n):
                    dd = DCX[a, i, j]
                    if dd == 0.0:
                        continue
                    for r in range(dt_):
                        gi = cpa * Gs[i, r] * dd
                        if gi == 0.0:
                            continue
                        for col in range(dt_):
                            Kt[r, col] += gi * Ex[j, col]
        if same:
            for r in range(dt_):
                R_val[qR0 + r] += Rt[r]
            if want_K:
                for r in range(dt_):
                    for col in range(dt_):
                        vals[qK0 + r * dt_ + col] += Kt[r, col]
            continue
        qR0, qK0, d_last = qR, qK, dt_
        for r in range(dt_):
            last[r] = dofs[r]
            R_idx[qR + r] = dofs[r]
            R_val[qR + r] = Rt[r]
        qR += dt_
        if want_K:
            for r in range(dt_):
                for col in range(dt_):
                    rows[qK] = dofs[r]
                    cols[qK] = dofs[col]
                    vals[qK] = Kt[r, col]
                    qK += 1
    return R_idx[:qR], R_val[:qR], rows[:qK], cols[:qK], vals[:qK], p


@nb.njit(cache=True)
def _point_states(xs, nrm, xc, fm, fadj, facet, xi, lam, eps, w, g_touch, radius, band,
                  tol_out):
    """Per point, its blended facets and what each carries (theory C20, C22): ncand (the
    number of facets where any is active, else 0), facets CF, projections CXI, weights
    CC = c_i, pressures CP and dp/dz CDP, dc_i/dexc_j DCX; the traction p = sum_i c_i p_i
    and the gap sum_i c_i g_i / sum_i c_i (the first facet's where all weights are 0, inf
    without a facet). With w = 0 (exact bracket) a facet is active when
    lambda - eps g > -eps g_touch; with w > 0 when z > -w/2."""
    npt = xs.shape[0]
    nmax = fadj.shape[1] + 1
    ncand = np.zeros(npt, np.int64)
    CF = np.full((npt, nmax), -1, np.int64)
    CXI = np.zeros((npt, nmax, 2))
    CC = np.zeros((npt, nmax))
    CP = np.zeros((npt, nmax))
    CDP = np.zeros((npt, nmax))
    DCX = np.zeros((npt, nmax, nmax))
    p = np.zeros(npt)
    gout = np.full(npt, np.inf)
    P = np.empty((4, 3))
    cf = np.empty(nmax, np.int64)
    cxi = np.empty((nmax, 2))
    c = np.empty(nmax)
    dcx = np.empty((nmax, nmax))
    for a in range(npt):
        f0 = facet[a]
        if f0 < 0:
            continue
        n = _candidates(xs[a], nrm[a], xc, fm, fadj, f0, xi[a, 0], xi[a, 1], radius, band,
                        tol_out, cf, cxi)
        _weights(cxi, n, band, tol_out, c, dcx)
        DCX[a, :n, :n] = dcx[:n, :n]
        any_act = False
        gs = 0.0
        cs = 0.0
        g0 = 0.0
        for i in range(n):
            for cc in range(4):
                for k in range(3):
                    P[cc, k] = xc[fm[cf[i], cc], k]
            g, _ = _gap(P, xs[a], cxi[i, 0], cxi[i, 1])
            if i == 0:
                g0 = g
            z = lam[a] - eps[a] * g
            if w[a] > 0.0:
                if z > -0.5 * w[a]:
                    CP[a, i], CDP[a, i] = _smooth_p(z, w[a])
                    any_act = True
            elif z > -eps[a] * g_touch:
                CP[a, i] = max(z, 0.0)
                CDP[a, i] = 1.0
                any_act = True
            CF[a, i] = cf[i]
            CXI[a, i, 0] = cxi[i, 0]
            CXI[a, i, 1] = cxi[i, 1]
            CC[a, i] = c[i]
            p[a] += c[i] * CP[a, i]
            gs += c[i] * g
            cs += c[i]
        gout[a] = gs / cs if cs > 0.0 else g0
        if any_act:
            ncand[a] = n
    return ncand, CF, CXI, CC, CP, CDP, DCX, p, gout


# ------------------------------------------------------------------ geometry helpers

def _quad_tables():
    g = 1.0 / np.sqrt(3.0)
    pts = np.array([[-g, -g], [g, -g], [g, g], [-g, g]])
    N = 0.25 * (1 + pts[:, :1] * _SV) * (1 + pts[:, 1:] * _TV)
    dNs = 0.25 * _SV * (1 + pts[:, 1:] * _TV)
    dNt = 0.25 * _TV * (1 + pts[:, :1] * _SV)
    return N, dNs, dNt


_QN, _QDS, _QDT = _quad_tables()


def face_areas_and_normals(x_faces: np.ndarray):
    """Nodal area shares int N_a dA (nf, 4) and unit normals at the face centres (nf, 3)."""
    return _face_shares(np.ascontiguousarray(x_faces, dtype=np.float64), _QN, _QDS, _QDT)


@nb.njit(cache=True)
def _face_shares(xf, QN, QDS, QDT):
    # compiled: the numpy form (einsums, cross, norms) took most of the ~0.6 ms of each
    # nodal_normals call on the coarse knee's slave surfaces, one per contact evaluation
    nf = xf.shape[0]
    w = np.zeros((nf, 4))
    nc = np.empty((nf, 3))
    for f in range(nf):
        c0 = c1 = c2 = 0.0
        for g in range(4):
            s0 = s1 = s2 = t0 = t1 = t2 = 0.0
            for b in range(4):
                s0 += QDS[g, b] * xf[f, b, 0]
                s1 += QDS[g, b] * xf[f, b, 1]
                s2 += QDS[g, b] * xf[f, b, 2]
                t0 += QDT[g, b] * xf[f, b, 0]
                t1 += QDT[g, b] * xf[f, b, 1]
                t2 += QDT[g, b] * xf[f, b, 2]
            n0 = s1 * t2 - s2 * t1
            n1 = s2 * t0 - s0 * t2
            n2 = s0 * t1 - s1 * t0
            ln = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
            for a in range(4):
                w[f, a] += QN[g, a] * ln
            c0 += n0
            c1 += n1
            c2 += n2
        nm = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        nc[f, 0] = c0 / nm
        nc[f, 1] = c1 / nm
        nc[f, 2] = c2 / nm
    return w, nc


def nodal_normals(x: np.ndarray, fn: np.ndarray, local: np.ndarray, n_local: int) -> np.ndarray:
    """Area-weighted unit normals at the surface nodes; local (nf, 4) numbers them 0..n-1."""
    w, nc = face_areas_and_normals(x[fn])
    return _sum_normals(w, nc, np.ascontiguousarray(local), int(n_local))


@nb.njit(cache=True)
def _sum_normals(w, nc, local, n_local):
    acc = np.zeros((n_local, 3))
    for f in range(local.shape[0]):
        for a in range(4):
            i = local[f, a]
            for k in range(3):
                acc[i, k] += w[f, a] * nc[f, k]
    for i in range(n_local):
        nm = np.sqrt(acc[i, 0] ** 2 + acc[i, 1] ** 2 + acc[i, 2] ** 2)
        if nm > 0:
            for k in range(3):
                acc[i, k] /= nm
    return acc


def facet_neighbours(fm: np.ndarray) -> np.ndarray:
    """(nf, k) the facets sharing at least one node with each facet (-1 padded)."""
    nf = len(fm)
    node, fac = fm.ravel(), np.repeat(np.arange(nf), fm.shape[1])
    o = np.argsort(node, kind="stable")
    node, fac = node[o], fac[o]
    # all (facet, facet) pairs meeting at a node
    starts = np.flatnonzero(np.r_[True, node[1:] != node[:-1]])
    ends = np.r_[starts[1:], len(node)]
    pairs = [np.stack(np.meshgrid(fac[a:b], fac[a:b], indexing="ij"), -1).reshape(-1, 2)
             for a, b in zip(starts, ends, strict=True)]
    pr = np.unique(np.concatenate(pairs), axis=0) if pairs else np.zeros((0, 2), np.int64)
    pr = pr[pr[:, 0] != pr[:, 1]]
    cnt = np.bincount(pr[:, 0], minlength=nf)
    out = np.full((nf, max(int(cnt.max()) if nf else 0, 1)), -1, np.int64)
    pos = np.arange(len(pr)) - np.repeat(np.r_[0, np.cumsum(cnt)[:-1]], cnt)
    out[pr[:, 0], pos] = pr[:, 1]
    return out


def check_orientation(fn: np.ndarray, what: str):
    """Neighbouring faces must list their shared edge in opposite directions."""
    edges = np.stack([fn, np.roll(fn, -1, axis=1)], axis=2).reshape(-1, 2)
    _, inv, cnt = np.unique(edges, axis=0, return_inverse=True, return_counts=True)
    bad = np.nonzero(cnt[inv.ravel()] > 1)[0] // 4
    if len(bad):
        f = np.unique(bad)
        raise ModelError(
            f"{what}: inconsistent normals: faces {f[:6].tolist()} (indices into the surface) "
            "share an edge with the same orientation, so their normals point to opposite sides "
            "(or a face is listed twice). A contact surface must be one side of a body: take "
            "faces of one body's boundary only and remove duplicates"
        )


def _p_wave_modulus(system) -> np.ndarray:
    """Per element: the material's c_11 (mean of the normal diagonal) at F = I, MPa."""
    mesh = system.model.mesh
    M = np.zeros(mesh.n_elements)
    for b in system.blocks:
        F = np.eye(3)
        sig = np.zeros(6)
        c = np.zeros((6, 6))
        h_old = np.ascontiguousarray(b.h0[0, 0])
        b.material.point(F, b.params, np.ascontiguousarray(b.aux[0, 0]), h_old, h_old.copy(),
                         1.0, sig, c)
        M[b.elements] = float(np.mean(np.diag(c)[:3]))
    return M


# ------------------------------------------------------------------ the interaction

class Contact:
    """Frictionless contact of a slave surface against a master surface or a RigidPlane.

    integration: "gauss" (default: n_gauss x n_gauss points per slave face, Gauss-point-
    to-surface; the master forces are integrated, 6 x 6 passes the patch test within 1 %,
    V11) or "node" (node-to-surface: one point per slave node with its tributary area;
    cheapest and exact against a RigidPlane, but the master forces are lumped at the slave
    nodes, which scatters the pressures between non-matching deformable meshes).
    Tied contact always uses the nodes.
    penalty: factor on the auto penalty eps = penalty * M / h (M the P-wave modulus of the
    slave element at F = I, h its size normal to the face: volume / face area).
    penalty_value: an absolute eps (MPa/mm) instead. augmented: augmented-Lagrangian
    updates of the slave-node multipliers after each converged Newton solve (node points:
    lambda_a <- <lambda_a - eps_a g_a>; Gauss points: the L2 projection of the point
    pressures onto the nodes, theory C9), until they change by less than al_tol
    (relative, 2-norm) and the largest penetration is below gap_tol (mm, if given); each
    update costs Newton iterations, so allow SolverOptions.max_iter for them (2-3 updates
    of ~2 iterations are typical). search_radius (mm): candidate facets lie within it
    (default: the mean master edge length). tied=True ties each slave node to its initial
    projection point in all three directions (penalty + AL tractions, e.g. meniscus
    layers; make the finer mesh the slave).
    smooth: width of the C1 blend of the pressure law p = <lambda - eps g> around p = 0,
    as a gap band relative to the slave face size h (theory C16): the pressure band is
    eps * smooth * h (~1e-3 M: at g = 0 the pressure is 1/8 of it, far below what counts
    as contact). It removes the active-set chattering of points that come to rest at
    g ~ 0 (first contact, the edge of a patch); 0: the exact bracket.
    blend: half-width, in the facet's parametric coordinates (1 = half the facet), of the
    band around a master facet's edges over which a point's traction is blended with the
    facets next to it (theory C22). Across an edge the master's normal jumps by the
    facets' angle; without the blend a point crossing it switches facet and its force
    turns at once, a jump in the residual that holds Newton at a floor (on a curved
    master of ~7 deg per facet, 1e-1 of the point's force). 0 (default): no blend, a point
    uses its one facet; otherwise in [tol_outside, 1).
    """

    def __init__(self, name: str, slave: str, master, penalty: float = 10.0,
                 penalty_value: float | None = None, augmented: bool = True,
                 al_tol: float = 0.01, gap_tol: float | None = None, max_augment: int = 25,
                 search_radius: float | None = None, tied: bool = False,
                 integration: str = "gauss", n_gauss: int = 2, tol_outside: float = 0.05,
                 smooth: float = 1e-4, blend: float = 0.0):
        self.name = name
        self.slave = slave
        self.master = master
        self.penalty = penalty
        self.penalty_value = penalty_value
        self.augmented = augmented
        self.al_tol = al_tol
        self.gap_tol = gap_tol
        self.max_augment = max_augment
        self.search_radius = search_radius
        self.tied = tied
        self.integration = integration
        self.n_gauss = n_gauss
        self.tol_outside = tol_outside
        self.smooth = float(smooth)
        self.blend = float(blend)
        self.n_augment = 0
        self.augment_log: list[tuple[float, float]] = []  # (rel. multiplier change, max penetration)
        self._last_search = None  # (coordinates, search result) of the last search

    @property
    def symmetric(self) -> bool:
        """The fade at the master's rim (C20) and the facet blend (C22) make the tangent
        unsymmetric."""
        return self.tied or not isinstance(self.master, str) or \
            (self.tol_outside <= 0 and self.blend == 0)

    # -------------------------------------------------------------- setup
    def setup(self, system):
        mesh = system.model.mesh
        what = f"contact {self.name!r}"
        if self.penalty_value is None and not self.penalty > 0:
            raise ModelError(f"{what}: penalty factor must be > 0, got {self.penalty}")
        if self.penalty_value is not None and not self.penalty_value > 0:
            raise ModelError(f"{what}: penalty_value must be > 0 MPa/mm, got {self.penalty_value}")
        if not (np.isfinite(self.smooth) and self.smooth >= 0):
            raise ModelError(f"{what}: smooth must be >= 0 MPa, got {self.smooth}")
        if not (self.blend == 0 or (np.isfinite(self.blend) and self.tol_outside <= self.blend < 1)):
            raise ModelError(f"{what}: blend must be 0 (off) or in [tol_outside, 1) = "
                             f"[{self.tol_outside}, 1), got {self.blend}")
        if self.integration not in ("node", "gauss"):
            raise ModelError(f"{what}: integration must be 'node' or 'gauss', got {self.integration!r}")
        if self.integration == "gauss" and not (1 <= int(self.n_gauss) <= 8):
            raise ModelError(f"{what}: n_gauss must be 1..8, got {self.n_gauss}")
        if self.tied:
            self.integration = "node"  # a tie constrains nodes
        self.rigid = isinstance(self.master, RigidPlane)
        if not self.rigid and not isinstance(self.master, str):
            raise ModelError(f"{what}: master must be a surface name or a RigidPlane")
        if self.master == self.slave:
            raise ModelError(f"{what}: slave and master are the same surface {self.slave!r}; "
                             "self-contact is not supported: give the two facing surfaces")
        try:
            fs = mesh.face_nodes(self.slave)
            fm = None if self.rigid else mesh.face_nodes(self.master)
        except Exception as exc:
            raise ModelError(f"{what}: {exc}") from exc
        if len(fs) == 0:
            raise ModelError(f"{what}: slave surface {self.slave!r} has no faces")
        check_orientation(fs, f"{what}: slave surface {self.slave!r}")
        nodes, local = np.unique(fs, return_inverse=True)
        local = local.reshape(fs.shape)
        self.slave_nodes = nodes
        self._fs, self._local = fs, local
        X = mesh.nodes
        w, _ = face_areas_and_normals(X[fs])
        self.area = np.bincount(local.ravel(), w.ravel(), minlength=len(nodes))
        # auto penalty from the slave elements: M / (volume / face area)
        from msfe.fe.mesh import element_jacobians

        s = mesh.surface(self.slave)
        vol = element_jacobians(X, mesh.elements[s[:, 0]])[:, :8].sum(axis=1)
        M = _p_wave_modulus(system)[s[:, 0]]
        kf = M * w.sum(axis=1) / vol  # (nf,) MPa/mm
        if self.penalty_value is not None:
            kf = np.full(len(fs), float(self.penalty_value))
        elif not np.all(kf > 0):
            raise ModelError(f"{what}: the slave elements have no stiffness at F = I; "
                             "give penalty_value (MPa/mm)")
        else:
            kf = self.penalty * kf
        self._make_points(X, fs, local, kf)
        # multipliers live at the slave nodes (one constraint per node: with Gauss points
        # a multiplier per point would over-determine the constraint); points interpolate
        self.lam = np.zeros(len(nodes))
        wA = (self.pw * self.parea[:, None]).ravel()
        self._node_w = np.bincount(self._plocal.ravel(), wA, minlength=len(nodes))
        self.eps_node = np.bincount(self._plocal.ravel(), wA * np.repeat(self.peps, self.pw.shape[1]),
                                    minlength=len(nodes)) / self._node_w
        self._mass_lu = None
        if self.pw.shape[1] > 1:  # consistent surface "mass" M_ab = sum_p w_a w_b A_p (C9)
            import scipy.sparse as sp
            from scipy.sparse.linalg import splu

            k = self.pw.shape[1]
            r = np.repeat(self._plocal, k, axis=1).ravel()
            c = np.tile(self._plocal, (1, k)).ravel()
            v = (self.pw[:, :, None] * self.pw[:, None, :] * self.parea[:, None, None]).ravel()
            M = sp.csc_matrix((v, (r, c)), shape=(len(nodes), len(nodes)))
            self._mass_lu = splu(M)
        # "touching" tolerance for the active set, relative to the slave face size
        self._g_touch = 1e-9 * float(np.sqrt(self.area.mean()))
        # smoothing band of the pressure law: gap width smooth * h, pressure width eps g_w
        self._g_smooth = self.smooth * float(np.sqrt(self.area.mean()))
        self._w = np.ascontiguousarray(self.peps * self._g_smooth)
        if self.rigid:
            pl = self.master
            nv = np.asarray(pl.normal, dtype=float)
            if not np.linalg.norm(nv) > 0:
                raise ModelError(f"{what}: RigidPlane normal must be non-zero")
            self._pn = nv / np.linalg.norm(nv)
            self._p0 = np.asarray(pl.point, dtype=float)
            self._pm = np.asarray(pl.motion, dtype=float)
            if pl.amplitude is not None and not pl.amplitude.covers(0.0, system.model.steps[-1].t_end):
                raise ModelError(f"{what}: RigidPlane amplitude {pl.amplitude.name!r} does not cover "
                                 "the analysis time; extend the table")
            if self.tied:
                raise ModelError(f"{what}: tied contact needs a master surface, not a RigidPlane")
            return
        if len(fm) == 0:
            raise ModelError(f"{what}: master surface {self.master!r} has no faces")
        check_orientation(fm, f"{what}: master surface {self.master!r}")
        shared = np.intersect1d(nodes, np.unique(fm))
        if len(shared):
            raise ModelError(
                f"{what}: slave {self.slave!r} and master {self.master!r} share {len(shared)} "
                f"node(s) (e.g. node {int(shared[0])}); contact surfaces belong to separate "
                "bodies: split the nodes (or use a tie / one mesh instead of contact)")
        self.fm = np.ascontiguousarray(fm)
        # the master's nodes and reference tributary areas, for its pressure output
        mnodes, mlocal = np.unique(fm, return_inverse=True)
        self.master_nodes, self._mlocal = mnodes, np.ascontiguousarray(mlocal.reshape(fm.shape))
        wm, _ = face_areas_and_normals(X[fm])
        self.master_area = np.bincount(self._mlocal.ravel(), wm.ravel(), minlength=len(mnodes))
        self._fadj = facet_neighbours(self.fm)
        self._fadj0 = np.zeros((len(self.fm), 0), np.int64)  # no blend: one facet per point
        edges = X[fm] - X[np.roll(fm, -1, axis=1)]
        h_m = float(np.linalg.norm(edges, axis=2).mean())
        self.radius = float(self.search_radius) if self.search_radius else h_m
        if not self.radius > 0:
            raise ModelError(f"{what}: search_radius must be > 0")
        self._check_facing(X)
        if self.tied:
            facet, xi, _ = self._search(X)
            if not (facet >= 0).all():
                miss = nodes[facet < 0]
                raise ModelError(
                    f"{what}: {len(miss)} slave node(s) of {self.slave!r} (e.g. node {int(miss[0])}) "
                    f"have no master facet of {self.master!r} within {self.radius:.3g} mm to tie to; "
                    "give a larger search_radius or check the surfaces")
            self._tie = (facet, xi)
            self.lam_tie = np.zeros((len(nodes), 3))  # traction multipliers, MPa

    def _make_points(self, X, fs, local, kf):
        """Contact points: nodes (npt, k), weights (npt, k), reference area, penalty."""
        if self.integration == "node":
            cnt = np.bincount(local.ravel(), minlength=len(self.slave_nodes))
            k_node = np.bincount(local.ravel(), np.repeat(kf, 4), minlength=len(cnt)) / cnt
            self.pn = self.slave_nodes[:, None].copy()
            self.pw = np.ones((len(self.slave_nodes), 1))
            self.parea = self.area.copy()
            self.peps = k_node
            self._plocal = np.arange(len(self.slave_nodes))[:, None]
            return
        q = int(self.n_gauss)
        g, wg = np.polynomial.legendre.leggauss(q)
        S, T = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
        W = np.outer(wg, wg).ravel()
        N = 0.25 * (1 + S[:, None] * _SV) * (1 + T[:, None] * _TV)  # (q2, 4)
        dS = 0.25 * _SV * (1 + T[:, None] * _TV)
        dT = 0.25 * _TV * (1 + S[:, None] * _SV)
        xf = X[fs]
        J = np.linalg.norm(np.cross(np.einsum("gb,fbk->fgk", dS, xf),
                                    np.einsum("gb,fbk->fgk", dT, xf)), axis=2)  # (nf, q2)
        nf, q2 = J.shape
        self.pn = np.repeat(fs, q2, axis=0)
        self.pw = np.tile(N, (nf, 1))
        self.parea = (J * W).ravel()
        self.peps = np.repeat(kf, q2)
        self._plocal = np.repeat(local, q2, axis=0)

    def _check_facing(self, X):
        """Where slave points lie close to master facets, the normals must face each other."""
        xs, nrm = self._points(X)
        # search with the slave normals flipped: finds facets that face the same way
        facet_same, _, _ = _search(xs, -nrm, X, self.fm, self.radius, self.tol_outside)
        facet_ok, _, _ = _search(xs, nrm, X, self.fm, self.radius, self.tol_outside)
        n_same, n_ok = int((facet_same >= 0).sum()), int((facet_ok >= 0).sum())
        if n_same > n_ok and n_same > 0:
            raise ModelError(
                f"contact {self.name!r}: inconsistent normals: near {n_same} slave point(s) the "
                f"normals of slave {self.slave!r} and master {self.master!r} point the same way; "
                "they must face each other: pick the surfaces on the facing sides of the two bodies")

    # -------------------------------------------------------------- evaluation
    def _coords(self, system, x):
        X = system.model.mesh.nodes
        return np.ascontiguousarray(X + x[: 3 * len(X)].reshape(-1, 3))

    def _points(self, xc):
        """Current contact-point coordinates (npt, 3) and slave normals there (npt, 3)."""
        nrm_nodes = nodal_normals(xc, self._fs, self._local, len(self.slave_nodes))
        xs = np.einsum("pa,pak->pk", self.pw, xc[self.pn])
        nrm = np.einsum("pa,pak->pk", self.pw, nrm_nodes[self._plocal])
        return np.ascontiguousarray(xs), np.ascontiguousarray(nrm)

    def _search(self, xc, pts=None):
        # the same coordinates are searched up to three times per Newton iteration (the
        # line search's residual, the tangent, the multiplier update): keep the last
        c = self._last_search
        if c is not None and c[0].shape == xc.shape and np.array_equal(c[0], xc):
            return c[1]
        xs, nrm = self._points(xc) if pts is None else pts
        # the last search's facets first: most points stay on theirs between iterations
        # (the same choice, fewer projections; _search_points)
        prev = c[1][0] if c is not None and len(c[1][0]) == len(xs) else None
        out = _search(xs, nrm, xc, self.fm, self.radius, self.tol_outside, prev)
        self._last_search = (xc.copy(), out)
        return out

    def _plane(self, t):
        return self._p0 + self._pm * factor(self.master.amplitude, t)

    def gaps(self, system, x, t):
        """Gap of every contact point at the state x (inf where no facet was found)."""
        xc = self._coords(system, x)
        if self.rigid:
            xs, _ = self._points(xc)
            return (xs - self._plane(t)) @ self._pn
        return self._search(xc)[2]

    def _neighbours(self):
        """The facets a point's traction may be blended over (none without the blend)."""
        return self._fadj if self.blend > 0 else self._fadj0

    def _tractions(self, system, x, t):
        """(gap, pressure) of every contact point as the residual has them: against a
        master surface blended over the point's facets with the rim fade (C20, C22), the
        gap the weighted mean of its facets' gaps."""
        if self.rigid:
            g = self.gaps(system, x, t)
            return g, smooth_pressure(self._lam_points() - self.peps * g, self._w)[0]
        xc = self._coords(system, x)
        xs, nrm = self._points(xc)
        facet, xi, _ = self._search(xc, (xs, nrm))
        st = _point_states(xs, nrm, xc, self.fm, self._neighbours(), facet, xi,
                           self._lam_points(), self.peps, self._w, self._g_touch,
                           self.radius, self.blend, self.tol_outside)
        return st[8], st[7]

    def evaluate(self, system, x, t, want_K):
        self._t = t
        xc = self._coords(system, x)
        if self.tied:
            return self._evaluate_tied(xc, want_K)
        if self.rigid:
            return self._evaluate_plane(xc, t, want_K)
        pts = self._points(xc)
        facet, xi, _ = self._search(xc, pts)
        ri, rv, rows, cols, vals, _ = _assemble(
            pts[0], pts[1], xc, self.pn, self.pw, self.fm, self._neighbours(), facet, xi, self.parea,
            self.peps, self._lam_points(), want_K, self._g_touch, self._w, self.radius,
            self.blend, self.tol_outside)
        if not want_K:
            return Contribution(ri, rv)
        return Contribution(ri, rv, rows, cols, vals)

    def _evaluate_plane(self, xc, t, want_K):
        xs, _ = self._points(xc)
        n = self._pn
        g = (xs - self._plane(t)) @ n
        z = self._lam_points() - self.peps * g
        if self.smooth > 0:
            act = np.nonzero(z > -0.5 * self._w)[0]
        else:
            act = np.nonzero(z > -self.peps * self._g_touch)[0]
        p, dp = smooth_pressure(z, self._w)
        k = self.pn.shape[1]
        dofs = (3 * self.pn[act][:, :, None] + np.arange(3)).reshape(len(act), 3 * k)
        wn = (self.pw[act][:, :, None] * n).reshape(len(act), 3 * k)  # dg/dq
        R = -(p[act] * self.parea[act])[:, None] * wn
        if not want_K:
            return Contribution(dofs.ravel(), R.ravel())
        K = (dp[act] * self.peps[act] * self.parea[act])[:, None, None] * wn[:, :, None] * \
            wn[:, None, :]
        rows = np.repeat(dofs, 3 * k, axis=1).ravel()
        cols = np.tile(dofs, (1, 3 * k)).ravel()
        return Contribution(dofs.ravel(), R.ravel(), rows, cols, K.ravel())

    def _tie_gap(self, xc):
        facet, xi = self._tie
        s, t = xi[:, 0], xi[:, 1]
        N = 0.25 * (1 + s[:, None] * _SV) * (1 + t[:, None] * _TV)
        return xc[self.slave_nodes] - np.einsum("sb,sbk->sk", N, xc[self.fm[facet]])

    def _evaluate_tied(self, xc, want_K):
        facet, xi = self._tie
        s, t = xi[:, 0], xi[:, 1]
        N = 0.25 * (1 + s[:, None] * _SV) * (1 + t[:, None] * _TV)  # (ns, 4)
        fn = self.fm[facet]  # (ns, 4)
        d = xc[self.slave_nodes] - np.einsum("sb,sbk->sk", N, xc[fn])
        c = np.concatenate([np.ones((len(N), 1)), -N], axis=1)  # (ns, 5) node weights
        nodes = np.concatenate([self.slave_nodes[:, None], fn], axis=1)
        dofs = (3 * nodes[:, :, None] + np.arange(3)).reshape(len(N), 15)
        ka = self.peps * self.parea
        trac = self.lam_tie + self.peps[:, None] * d  # traction on the master, MPa
        R = (self.parea[:, None, None] * c[:, :, None] * trac[:, None, :]).reshape(len(N), 15)
        if not want_K:
            return Contribution(dofs.ravel(), R.ravel())
        K = np.einsum("s,sa,sb,ij->saibj", ka, c, c, np.eye(3)).reshape(len(N), 15, 15)
        rows = np.repeat(dofs, 15, axis=1).ravel()
        cols = np.tile(dofs, (1, 15)).ravel()
        return Contribution(dofs.ravel(), R.ravel(), rows, cols, K.ravel())

    # -------------------------------------------------------------- augmented Lagrangian
    def augment(self, system, x) -> bool:
        if not self.augmented:
            return False
        if self.tied:
            return self._augment_tie(system, x)
        g, pp = self._tractions(system, x, getattr(self, "_t", 0.0))
        gn = self._nodal_gap(g)
        # the multipliers follow the traction the points really carry: a point faded at
        # the master's rim (C20) cannot close its gap, and an update from its full trial
        # pressure would raise its multiplier at every update without converging
        if self._mass_lu is None:  # node points: the node's own pressure
            lam_new = pp
        else:  # L2 projection of the point pressures onto the nodes
            f = np.bincount(self._plocal.ravel(), (self.pw * (pp * self.parea)[:, None]).ravel(),
                            minlength=len(self.lam))
            lam_new = np.maximum(self._mass_lu.solve(f), 0.0)
        dn = float(np.linalg.norm(lam_new - self.lam))
        ln = float(np.linalg.norm(lam_new))
        rel = dn / ln if ln > 0 else 0.0
        pen = float(max(-gn[lam_new > 0].min(), 0.0)) if (lam_new > 0).any() else 0.0
        self.augment_log.append((rel, pen))
        done = rel <= self.al_tol and (self.gap_tol is None or pen <= self.gap_tol)
        if done or self.n_augment >= self.max_augment:
            return False
        self.lam = lam_new
        self.n_augment += 1
        return True

    def _augment_tie(self, system, x) -> bool:
        """Uzawa update of the tie tractions, lambda <- lambda + eps d (C14)."""
        d = self._tie_gap(self._coords(system, x))
        new = self.lam_tie + self.peps[:, None] * d
        ln = float(np.linalg.norm(new))
        rel = float(np.linalg.norm(new - self.lam_tie)) / ln if ln > 0 else 0.0
        gap = float(np.linalg.norm(d, axis=1).max()) if len(d) else 0.0
        self.augment_log.append((rel, gap))
        if (rel <= self.al_tol and (self.gap_tol is None or gap <= self.gap_tol)) or \
                self.n_augment >= self.max_augment:
            return False
        self.lam_tie = new
        self.n_augment += 1
        return True

    def commit(self, system, x, t):
        self.n_augment = 0

    # -------------------------------------------------------------- output and restart
    def point_pressures(self, system, x, t=None):
        """(gap, pressure) of every contact point; p = fade <lambda - eps g> (C20)."""
        t = getattr(self, "_t", 0.0) if t is None else t
        return self._tractions(system, x, t)

    def _lam_points(self) -> np.ndarray:
        return np.einsum("pa,pa->p", self.pw, self.lam[self._plocal])

    def _nodal_gap(self, g: np.ndarray) -> np.ndarray:
        """Weighted nodal gap sum_p w_a A g / sum_p w_a A (the node's own gap for "node");
        points without a facet count as open by the search radius."""
        g = np.where(np.isfinite(g), g, getattr(self, "radius", 1.0))
        wA = (self.pw * (self.parea * g)[:, None]).ravel()
        return np.bincount(self._plocal.ravel(), wA, minlength=len(self.lam)) / self._node_w

    def nodal(self, system, x, t=None):
        """(gap, pressure, normal) per slave node: pressure = contact force / tributary area.

        The gap is that of the node itself (its own closest-point projection), also for
        integration="gauss"."""
        t = getattr(self, "_t", 0.0) if t is None else t
        gp, pp = self.point_pressures(system, x, t)
        f = np.bincount(self._plocal.ravel(), (self.pw * (pp * self.parea)[:, None]).ravel(),
                        minlength=len(self.slave_nodes))
        p = f / self.area
        xc = self._coords(system, x)
        xs = np.ascontiguousarray(xc[self.slave_nodes])
        if self.rigid:
            g = (xs - self._plane(t)) @ self._pn
            return g, p, np.broadcast_to(self._pn, (len(p), 3))
        nrm = nodal_normals(xc, self._fs, self._local, len(self.slave_nodes))
        facet, xi, g = _search(xs, nrm, xc, self.fm, self.radius, self.tol_outside)
        nvec = np.zeros((len(p), 3))
        ok = facet >= 0
        P = xc[self.fm[facet[ok]]]
        s, tt = xi[ok, 0], xi[ok, 1]
        a1 = np.einsum("sb,sbk->sk", 0.25 * _SV * (1 + tt[:, None] * _TV), P)
        a2 = np.einsum("sb,sbk->sk", 0.25 * _TV * (1 + s[:, None] * _SV), P)
        nn = np.cross(a1, a2)
        nvec[ok] = nn / np.linalg.norm(nn, axis=1, keepdims=True)
        return g, p, nvec

    def output(self, system, x) -> dict:
        if self.tied:
            xc = self._coords(system, x)
            c = self._evaluate_tied(xc, False)
            f = -c.R_val.reshape(-1, 5, 3)[:, 0, :]
            return {"force": f.sum(axis=0), "traction": f / self.area[:, None]}
        g, p, nvec = self.nodal(system, x)
        # the resultant on the slave exactly as the residual has it (point normals, the
        # rim fade C20): minus the contact residual at the slave DOFs
        c = self.evaluate(system, x, getattr(self, "_t", 0.0), False)
        on_slave = np.isin(c.R_idx // 3, self.slave_nodes)
        force = -np.bincount(c.R_idx[on_slave] % 3, c.R_val[on_slave], minlength=3)
        out = {
            "gap": np.where(np.isfinite(g), g, np.nan),
            "pressure": p,
            "force": force,
            "area": np.array([float(self.area[p > AREA_THRESHOLD].sum())]),
        }
        if not self.rigid:
            out["master_pressure"] = self._master_pressure(system, x, c)
        return out

    def _master_pressure(self, system, x, c) -> np.ndarray:
        """Pressure on the master per master node (np.unique(master face nodes) order): the
        contact force the points put on the node (their residual there, p A N_b n summed)
        along its outward normal, over its reference tributary area (theory C23), so a
        surface that is a master carries the same nodal pressure as a slave would."""
        nm = len(self.master_nodes)
        node = c.R_idx // 3
        pos = np.searchsorted(self.master_nodes, node)
        on = (pos < nm) & (self.master_nodes[np.minimum(pos, nm - 1)] == node)
        f = np.zeros((nm, 3))
        np.add.at(f, (pos[on], c.R_idx[on] % 3), c.R_val[on])
        nrm = nodal_normals(self._coords(system, x), self.fm, self._mlocal, nm)
        return np.einsum("ij,ij->i", f, nrm) / self.master_area

    def get_state(self) -> dict:
        if self.tied:
            return {"lam": self.lam.copy(), "lam_tie": self.lam_tie.copy()}
        return {"lam": self.lam.copy()}

    def set_state(self, state: dict):
        self.n_augment = 0
        if "lam" in state and len(state["lam"]) == len(self.lam):
            self.lam = np.asarray(state["lam"], dtype=float).copy()
        if self.tied and "lam_tie" in state and np.shape(state["lam_tie"]) == self.lam_tie.shape:
            self.lam_tie = np.asarray(state["lam_tie"], dtype=float).copy()
