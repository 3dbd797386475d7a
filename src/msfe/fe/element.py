"""Hex8 u-p (and pure-u) element kernels: residual, consistent tangent, Gauss-point output.

Total-Lagrangian bookkeeping, evaluated in the current configuration: Gauss-point
gradients dN/dX come from the reference geometry, dN/dx = dN/dX F^-1, and the
integrals are written over the current volume dv = J dV (Bonet & Wood 2008, ch. 7).
Unknowns per node: u (3) and, for poroelastic blocks, p (1). Residual R = f_int - f_ext
with (docs/theory.md, section "u-p element"):

  R_u^a = int sigma_s grad(N_a) dv - int p grad(N_a) dv
  R_p^a = -int N_a (J - J_n) dV - dt int grad(N_a) . k grad(p) dv      (backward Euler)

small-strain blocks use the same expressions with x = X, J - J_n -> div(u - u_n).
Elements are processed colour by colour (no two elements of a colour share a node), so the
scatter into the CSR values needs no atomics under prange.
"""

import numba as nb
import numpy as np

from msfe.fe import hex8

N_GP, DN_GP = hex8.gauss_tables()
W_GP = hex8.GAUSS_W.copy()


@nb.njit(cache=True, inline="always")
def _inv3(A, out):
    d = (
        A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1])
        - A[0, 1] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0])
        + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0])
    )
    if d == 0.0:
        return d
    r = 1.0 / d
    out[0, 0] = (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]) * r
    out[0, 1] = (A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]) * r
    out[0, 2] = (A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]) * r
    out[1, 0] = (A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]) * r
    out[1, 1] = (A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]) * r
    out[1, 2] = (A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]) * r
    out[2, 0] = (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]) * r
    out[2, 1] = (A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]) * r
    out[2, 2] = (A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]) * r
    return d


@nb.njit(cache=True, inline="always")
def _mirror_solid(Ke):
    """The solid block's blocks b < a from its blocks b > a (Ke[3b+k, 3a+i] = Ke[3a+i, 3b+k])."""
    for a in range(8):
        for b in range(a + 1, 8):
            for i in range(3):
                for k in range(3):
                    Ke[3 * b + k, 3 * a + i] = Ke[3 * a + i, 3 * b + k]


def _element(
    e, X, conn, edof, x, xn, dt, small, has_p, want_K,
    params, aux, h_old, h_new, pparams,
    Re, Ke, gp_sig, gp_eps, gp_p, gp_J, fail, N_GP, DN_GP, W_GP,
):
    nu_ = 24
    nde = edof.shape[1]
    Xe = np.empty((8, 3))
    ue = np.empty((8, 3))
    une = np.empty((8, 3))
    pe = np.zeros(8)
    for a in range(8):
        n = conn[e, a]
        for i in range(3):
            Xe[a, i] = X[n, i]
            ue[a, i] = x[edof[e, 3 * a + i]]
            une[a, i] = xn[edof[e, 3 * a + i]]
        if has_p:
            pe[a] = x[edof[e, nu_ + a]]
    for i in range(nde):
        Re[i] = 0.0
    if want_K:
        for i in range(nde):
            for j in range(nde):
                Ke[i, j] = 0.0
    J0 = np.empty((3, 3))
    J0i = np.empty((3, 3))
    F = np.empty((3, 3))
    Fn = np.empty((3, 3))
    Fi = np.empty((3, 3))
    dNdX = np.empty((8, 3))
    g = np.empty((8, 3))
    sig = np.empty(6)
    c = np.empty((6, 6))
    CB = np.empty((8, 6, 3))
    gp_ = np.empty(3)
    half = want_K  # the solid block summed for b >= a only (see below)
    for q in range(8):
        for i in range(3):
            for j in range(3):
                s = 0.0
                for a in range(8):
                    s += Xe[a, i] * DN_GP[q, a, j]
                J0[i, j] = s
        detJ0 = _inv3(J0, J0i)
        if detJ0 <= 0.0:
            fail[0] = e + 1
            return
        for a in range(8):
            for j in range(3):
                dNdX[a, j] = (
                    DN_GP[q, a, 0] * J0i[0, j] + DN_GP[q, a, 1] * J0i[1, j] + DN_GP[q, a, 2] * J0i[2, j]
                )
        for i in range(3):
            for j in range(3):
                s = 1.0 if i == j else 0.0
                sn = s
                for a in range(8):
                    s += ue[a, i] * dNdX[a, j]
                    sn += une[a, i] * dNdX[a, j]
                F[i, j] = s
                Fn[i, j] = sn
        dV = detJ0 * W_GP[q]
        if small:
            J = 1.0 + (F[0, 0] - 1.0) + (F[1, 1] - 1.0) + (F[2, 2] - 1.0)
            Jn = 1.0 + (Fn[0, 0] - 1.0) + (Fn[1, 1] - 1.0) + (Fn[2, 2] - 1.0)
            for a in range(8):
                for j in range(3):
                    g[a, j] = dNdX[a, j]
            dv = dV
        else:
            J = _inv3(F, Fi)
            Jn = (
                Fn[0, 0] * (Fn[1, 1] * Fn[2, 2] - Fn[1, 2] * Fn[2, 1])
                - Fn[0, 1] * (Fn[1, 0] * Fn[2, 2] - Fn[1, 2] * Fn[2, 0])
                + Fn[0, 2] * (Fn[1, 0] * Fn[2, 1] - Fn[1, 1] * Fn[2, 0])
            )
            if J <= 0.0:
                fail[0] = e + 1
                return
            for a in range(8):
                for j in range(3):
                    g[a, j] = dNdX[a, 0] * Fi[0, j] + dNdX[a, 1] * Fi[1, j] + dNdX[a, 2] * Fi[2, j]
            dv = J * dV
        POINT(F, params, aux[e, q], h_old[e, q], h_new[e, q], dt, sig, c)
        pq = 0.0
        if has_p:
            for a in range(8):
                pq += N_GP[q, a] * pe[a]
        # Gauss-point output
        for m in range(6):
            gp_sig[e, q, m] = sig[m]
        if small:
            gp_eps[e, q, 0] = F[0, 0] - 1.0
            gp_eps[e, q, 1] = F[1, 1] - 1.0
            gp_eps[e, q, 2] = F[2, 2] - 1.0
            gp_eps[e, q, 3] = 0.5 * (F[0, 1] + F[1, 0])
            gp_eps[e, q, 4] = 0.5 * (F[1, 2] + F[2, 1])
            gp_eps[e, q, 5] = 0.5 * (F[0, 2] + F[2, 0])
        else:  # Green-Lagrange strain
            for m in range(6):
                i = (0, 1, 2, 0, 1, 0)[m]
                j = (0, 1, 2, 1, 2, 2)[m]
                s = 0.0
                for k in range(3):
                    s += F[k, i] * F[k, j]
                gp_eps[e, q, m] = 0.5 * (s - (1.0 if i == j else 0.0))
        gp_p[e, q] = pq
        gp_J[e, q] = J
        # internal force of the solid and of the pore pressure
        for a in range(8):
            g0 = g[a, 0]
            g1 = g[a, 1]
            g2 = g[a, 2]
            Re[3 * a + 0] += (sig[0] * g0 + sig[3] * g1 + sig[5] * g2 - pq * g0) * dv
            Re[3 * a + 1] += (sig[3] * g0 + sig[1] * g1 + sig[4] * g2 - pq * g1) * dv
            Re[3 * a + 2] += (sig[5] * g0 + sig[4] * g1 + sig[2] * g2 - pq * g2) * dv
        k = 0.0
        dk = 0.0
        if has_p:
            k, dk = PERM(J, pparams, aux[e, q])
            for i in range(3):
                s = 0.0
                for a in range(8):
                    s += pe[a] * g[a, i]
                gp_[i] = s
            for a in range(8):
                flux = g[a, 0] * gp_[0] + g[a, 1] * gp_[1] + g[a, 2] * gp_[2]
                Re[nu_ + a] -= N_GP[q, a] * (J - Jn) * dV + dt * k * flux * dv
        if not want_K:
            continue
        # a symmetric c (every material so far) makes the solid block symmetric: only its
        # blocks b >= a are summed and the others mirrored once at the end, 36 instead of
        # 64 block products per point. The first unsymmetric c switches to the full sum
        # (the lower blocks made from the upper ones so far)
        if half:
            for i in range(6):
                for j in range(i + 1, 6):
                    if c[i, j] != c[j, i]:
                        half = False
            if not half:
                _mirror_solid(Ke)
        # material tangent B_a^T c B_b
        for b in range(8):
            g0 = g[b, 0]
            g1 = g[b, 1]
            g2 = g[b, 2]
            for m in range(6):
                CB[b, m, 0] = (c[m, 0] * g0 + c[m, 3] * g1 + c[m, 5] * g2) * dv
                CB[b, m, 1] = (c[m, 1] * g1 + c[m, 3] * g0 + c[m, 4] * g2) * dv
                CB[b, m, 2] = (c[m, 2] * g2 + c[m, 4] * g1 + c[m, 5] * g0) * dv
        for a in range(8):
            a0 = g[a, 0]
            a1 = g[a, 1]
            a2 = g[a, 2]
            for b in range(a if half else 0, 8):
                b0 = g[b, 0]
                b1 = g[b, 1]
                b2 = g[b, 2]
                for kk in range(3):
                    Ke[3 * a + 0, 3 * b + kk] += a0 * CB[b, 0, kk] + a1 * CB[b, 3, kk] + a2 * CB[b, 5, kk]
                    Ke[3 * a + 1, 3 * b + kk] += a1 * CB[b, 1, kk] + a0 * CB[b, 3, kk] + a2 * CB[b, 4, kk]
                    Ke[3 * a + 2, 3 * b + kk] += a2 * CB[b, 2, kk] + a1 * CB[b, 4, kk] + a0 * CB[b, 5, kk]
                if not small:
                    # initial-stress (geometric) term of the solid stress
                    sg = (
                        a0 * (sig[0] * b0 + sig[3] * b1 + sig[5] * b2)
                        + a1 * (sig[3] * b0 + sig[1] * b1 + sig[4] * b2)
                        + a2 * (sig[5] * b0 + sig[4] * b1 + sig[2] * b2)
                    ) * dv
                    Ke[3 * a + 0, 3 * b + 0] += sg
                    Ke[3 * a + 1, 3 * b + 1] += sg
                    Ke[3 * a + 2, 3 * b + 2] += sg
                    if has_p:
                        # linearisation of -p grad(N_a) dv at fixed p
                        for i in range(3):
                            for kk in range(3):
                                Ke[3 * a + i, 3 * b + kk] -= pq * (g[a, i] * g[b, kk] - g[a, kk] * g[b, i]) * dv
        if has_p:
            for a in range(8):
                for b in range(8):
                    Nb = N_GP[q, b]
                    Na = N_GP[q, a]
                    for i in range(3):
                        Ke[3 * a + i, nu_ + b] -= g[a, i] * Nb * dv
                    gab = g[a, 0] * g[b, 0] + g[a, 1] * g[b, 1] + g[a, 2] * g[b, 2]
                    Ke[nu_ + a, nu_ + b] -= dt * k * gab * dv
                    if small:
                        for j in range(3):
                            Ke[nu_ + a, 3 * b + j] -= Na * g[b, j] * dv
                    else:
                        ga_h = g[a, 0] * gp_[0] + g[a, 1] * gp_[1] + g[a, 2] * gp_[2]
                        gb_h = g[b, 0] * gp_[0] + g[b, 1] * gp_[1] + g[b, 2] * gp_[2]
                        for j in range(3):
                            dflux = (
                                k * (-g[a, j] * gb_h - gab * gp_[j]) + ga_h * (k + J * dk) * g[b, j]
                            )
                            Ke[nu_ + a, 3 * b + j] -= Na * g[b, j] * dv + dt * dflux * dv
    if half:
        _mirror_solid(Ke)


# Kernels are generated once per (material, permeability law) pair as a small module in
# the kernel cache folder (MSFE_KERNEL_CACHE, default ~/.cache/msfe/kernels), holding the
# sources of _element, _assemble_block and _element_matrices below with the material's
# point function and the permeability law as the module globals POINT and PERM. Numba can
# then cache them on disk; passing jitted functions as arguments instead would make every
# kernel uncacheable (a dispatcher value is a dynamic global) and cost ~10 s of compilation
# per material in every process. The module name carries a hash of the sources involved,
# so editing a material, a permeability law or this file compiles fresh kernels.
POINT = PERM = None  # bound in each generated kernel module

_HEADER = """# generated by msfe.fe.element for {pmod}.{pname} with {kmod}.{kname}; do not edit
import numba as nb
import numpy as np

from msfe.fe.element import DN_GP, N_GP, W_GP, _inv3, _mirror_solid
from {pmod} import {pname} as POINT
from {kmod} import {kname} as PERM
"""

_KERNELS: dict = {}


def kernel_cache_dir():
    import os
    from pathlib import Path

    d = os.environ.get("MSFE_KERNEL_CACHE")
    return Path(d) if d else Path.home() / ".cache" / "msfe" / "kernels"


def _kernel(point, perm):
    """The generated module for this (point, perm) pair (imported once per process)."""
    key = (point, perm)
    if key in _KERNELS:
        return _KERNELS[key]
    import hashlib
    import importlib.util
    import inspect
    import os
    import sys

    pf, kf = point.py_func, perm.py_func
    parts = [_HEADER.format(pmod=pf.__module__, pname=pf.__name__, kmod=kf.__module__,
                            kname=kf.__name__)]
    for fn, deco in ((_element, "@nb.njit(cache=True)"),
                     (_assemble_block, "@nb.njit(cache=True, parallel=True)"),
                     (_element_matrices, "@nb.njit(cache=True)")):
        parts.append(deco + "\n" + inspect.getsource(fn))
    src = "\n\n".join(parts)
    h = hashlib.sha1(src.encode())
    # numba checks only the generated file's date: hash every source the kernel may inline
    # (this module and all material modules, since materials may call one another)
    mods = {sys.modules[pf.__module__], sys.modules[kf.__module__], sys.modules[__name__]}
    mods |= {m for n, m in list(sys.modules.items()) if n.startswith("msfe.fe.materials")}
    for mod in sorted(mods, key=lambda m: m.__name__):
        h.update(inspect.getsource(mod).encode())
    name = f"msfe_kernel_{pf.__module__.rsplit('.', 1)[-1]}_{kf.__name__}_{h.hexdigest()[:12]}"
    folder = kernel_cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.py"
    if not path.exists():
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(src)
        tmp.replace(path)  # atomic: concurrent processes never read a half-written file
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    _KERNELS[key] = mod
    return mod


def _assemble_block(X, conn, edof, x, xn, dt, small, has_p, want_K, params, aux, h_old, h_new,
                    pparams, color_ptr, color_elems, kmap, R, Kdata, gp_sig, gp_eps, gp_p, gp_J,
                    fail):
    nde = edof.shape[1]
    for col in range(len(color_ptr) - 1):
        lo = color_ptr[col]
        hi = color_ptr[col + 1]
        for t in nb.prange(hi - lo):
            e = color_elems[lo + t]
            Re = np.empty(nde)
            Ke = np.empty((nde, nde))
            _element(e, X, conn, edof, x, xn, dt, small, has_p, want_K, params, aux,
                     h_old, h_new, pparams, Re, Ke, gp_sig, gp_eps, gp_p, gp_J, fail,
                     N_GP, DN_GP, W_GP)
            for i in range(nde):
                R[edof[e, i]] += Re[i]
            if want_K:
                for i in range(nde):
                    for j in range(nde):
                        Kdata[kmap[e, i * nde + j]] += Ke[i, j]


def _element_matrices(X, conn, edof, x, xn, dt, small, has_p, params, aux, h_old, h_new,
                      pparams, elems):
    nde = edof.shape[1]
    ne = conn.shape[0]
    Rs = np.zeros((len(elems), nde))
    Ks = np.zeros((len(elems), nde, nde))
    gp_sig = np.zeros((ne, 8, 6))
    gp_eps = np.zeros((ne, 8, 6))
    gp_p = np.zeros((ne, 8))
    gp_J = np.zeros((ne, 8))
    fail = np.zeros(1, np.int64)
    for t in range(len(elems)):
        _element(elems[t], X, conn, edof, x, xn, dt, small, has_p, True, params, aux, h_old,
                 h_new, pparams, Rs[t], Ks[t], gp_sig, gp_eps, gp_p, gp_J, fail,
                 N_GP, DN_GP, W_GP)
    return Rs, Ks, fail[0]


def assemble_block(
    X, conn, edof, x, xn, dt, small, has_p, want_K,
    point, params, aux, h_old, h_new, perm, pparams,
    color_ptr, color_elems, kmap, R, Kdata,
    gp_sig, gp_eps, gp_p, gp_J, fail,
):
    """Add one element block's residual into R and tangent into the CSR values Kdata."""
    _kernel(point, perm)._assemble_block(
        X, conn, edof, x, xn, dt, small, has_p, want_K, params, aux, h_old, h_new, pparams,
        color_ptr, color_elems, kmap, R, Kdata, gp_sig, gp_eps, gp_p, gp_J, fail,
    )


def element_matrices(
    X, conn, edof, x, xn, dt, small, has_p, point, params, aux, h_old, h_new, perm, pparams, elems
):
    """Residuals (n, nde) and tangents (n, nde, nde) of selected elements, and the failed
    element + 1 (0 if none); for tests and diagnostics."""
    return _kernel(point, perm)._element_matrices(
        X, conn, edof, x, xn, dt, small, has_p, params, aux, h_old, h_new, pparams, elems
    )
