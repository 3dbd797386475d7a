"""Rigid reference points: 6-DOF bodies, node sets tied to them by elimination.

DOF layout (after all nodal u and p DOFs of the DofMap): reference point r has
  n0 + 6 r + (0, 1, 2)  translation u_ref (mm)
  n0 + 6 r + (3, 4, 5)  total rotation vector theta (rad), R = exp([theta]x)
and every attachment point j (model.ReferencePoint.points) has 3 displacement DOFs
  n0 + 6 n_rp + 3 j + (0, 1, 2)
so springs and other interactions address it like a node. Tied nodes and attachment
points are the slaves: u_s = u_ref + R(theta) a_s - a_s with a_s = X_s - X_ref.

The slave DOFs are eliminated by the transformation q -> x(q) of the independent
unknowns q (all other DOFs): the reduced residual is r = J^T R and the reduced tangent
  K_r = J^T K J + sum_s d^2 x_s/dq^2 : R_s  -  d(T^T m_ext)/dtheta
(the second term is the geometric term of the finite rotation, the third the tangent of
a dead global moment), all in closed form (docs/theory.md part E). Slave rows
and columns keep a 1 on the diagonal and a zero right-hand side, so the system keeps its
size; after each update `apply` sets the slaves exactly from the rigid map.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import factorial

import numba as nb
import numpy as np
import scipy.sparse as sp

from msfe.fe.assembly import add_coo_keep_pattern, canonical
from msfe.fe.model import RP_DOFS, ModelError, factor


@nb.njit(cache=True, parallel=True)
def _slave_products(indptr, indices, data, colpos, Cd, srows):
    """A = K C and B = C^T K for C with rows Cd at the slave DOFs: colpos[c] is the row of
    Cd for column c of K (-1 if c is no slave), srows[q] the DOF of Cd's row q."""
    n = len(indptr) - 1
    m = Cd.shape[1]
    A = np.zeros((n, m))
    for r in nb.prange(n):
        for j in range(indptr[r], indptr[r + 1]):
            q = colpos[indices[j]]
            if q >= 0:
                v = data[j]
                for k in range(m):
                    A[r, k] += v * Cd[q, k]
    B = np.zeros((m, n))
    for q in range(len(srows)):  # the slave rows: a few thousand at most, serial
        s = srows[q]
        for j in range(indptr[s], indptr[s + 1]):
            c = indices[j]
            v = data[j]
            for k in range(m):
                B[k, c] += v * Cd[q, k]
    return A, B


# ---------------------------------------------------------------- rotation vector kinematics
# The maps used are v(theta) = a + c1(s) theta x a + c2(s) theta x (theta x a), s = theta.theta:
#   R a      : c1 = sin(phi)/phi,  c2 = (1 - cos phi)/phi^2                (Rodrigues)
#   T^T m    : c1 = -(1 - cos phi)/phi^2,  c2 = (phi - sin phi)/phi^3       (T: dR R^T = [T dtheta]x)
_NSER = 14
_SERIES = {
    "a": np.array([(-1) ** k / factorial(2 * k + 1) for k in range(_NSER)]),
    "b": np.array([(-1) ** k / factorial(2 * k + 2) for k in range(_NSER)]),
    "g": np.array([(-1) ** k / factorial(2 * k + 3) for k in range(_NSER)]),
}


def coef(kind: str, s: float) -> tuple[float, float, float]:
    """(f, df/ds, d2f/ds2) of f = sin(phi)/phi ('a'), (1-cos phi)/phi^2 ('b') or
    (phi - sin phi)/phi^3 ('g') at s = phi^2; power series below phi = 1 (no cancellation)."""
    if s < 1.0:
        c = _SERIES[kind]
        k = np.arange(_NSER)
        sp_ = s ** k
        f = float(c @ sp_)
        f1 = float((k[1:] * c[1:]) @ sp_[:-1])
        f2 = float((k[2:] * (k[2:] - 1) * c[2:]) @ sp_[:-2])
        return f, f1, f2
    p = np.sqrt(s)
    sn, cs = np.sin(p), np.cos(p)
    if kind == "a":
        f, fp = sn / p, cs / p - sn / p**2
        fpp = -sn / p - 2 * cs / p**2 + 2 * sn / p**3
    elif kind == "b":
        f, fp = (1 - cs) / p**2, sn / p**2 - 2 * (1 - cs) / p**3
        fpp = cs / p**2 - 4 * sn / p**3 + 6 * (1 - cs) / p**4
    else:
        f, fp = (p - sn) / p**3, (1 - cs) / p**3 - 3 * (p - sn) / p**4
        fpp = sn / p**3 - 6 * (1 - cs) / p**4 + 12 * (p - sn) / p**5
    return float(f), float(fp / (2 * p)), float((fpp - fp / p) / (4 * p * p))


def skew(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def rotation(theta) -> np.ndarray:
    """R = exp([theta]x) by the Rodrigues formula."""
    th = np.asarray(theta, dtype=float)
    s = float(th @ th)
    S = skew(th)
    return np.eye(3) + coef("a", s)[0] * S + coef("b", s)[0] * (S @ S)


def tangent(theta) -> np.ndarray:
    """T(theta) with dR R^T = [T dtheta]x (spatial rotation increment)."""
    th = np.asarray(theta, dtype=float)
    s = float(th @ th)
    S = skew(th)
    return np.eye(3) + coef("b", s)[0] * S + coef("g", s)[0] * (S @ S)


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """theta with exp([theta]x) = R, |theta| <= pi (via the quaternion, stable near 0 and pi)."""
    tr = np.trace(R)
    q = np.empty(4)
    if tr > 0:
        w = 0.5 * np.sqrt(1.0 + tr)
        q[:] = w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w)
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        v = np.empty(3)
        v[i] = 0.5 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        v[j] = (R[j, i] + R[i, j]) / (4 * v[i])
        v[k] = (R[k, i] + R[i, k]) / (4 * v[i])
        w = (R[k, j] - R[j, k]) / (4 * v[i])
        q[0], q[1:] = w, v
    if q[0] < 0:
        q = -q
    nv = np.linalg.norm(q[1:])
    return np.zeros(3) if nv == 0 else 2.0 * np.arctan2(nv, q[0]) * q[1:] / nv


def _pair(s: float, kinds: tuple[str, str], sign1: float):
    c1 = tuple(sign1 * v for v in coef(kinds[0], s))
    return c1, coef(kinds[1], s)


def vmap_jac(theta, a: np.ndarray, c1, c2) -> np.ndarray:
    """d v / d theta for each row of a (n, 3) -> (n, 3, 3)."""
    th = np.asarray(theta, dtype=float)
    s = float(th @ th)
    a = np.atleast_2d(a)
    ta = a @ th  # theta . a
    txa = np.cross(th, a)
    J = -c1[0] * _skew_many(a)
    J = J + 2 * c1[1] * txa[:, :, None] * th[None, None, :]
    J = J + 2 * c2[1] * (th[None, :] * ta[:, None] - s * a)[:, :, None] * th[None, None, :]
    J = J + c2[0] * (ta[:, None, None] * np.eye(3) + th[None, :, None] * a[:, None, :]
                     - 2 * a[:, :, None] * th[None, None, :])
    return J


def vmap_hess(theta, W: np.ndarray, M: np.ndarray, c1, c2) -> np.ndarray:
    """sum_s d^2 (f_s . v_s)/dtheta^2 with W = sum a_s x f_s and
    M = sum [(f_s a_s^T + a_s f_s^T)/2 - (f_s . a_s) I] (the Hessian is linear in both)."""
    th = np.asarray(theta, dtype=float)
    p = float(W @ th)
    Mt = M @ th
    q = float(th @ Mt)
    tt = np.outer(th, th)
    I3 = np.eye(3)
    return (4 * c1[2] * p * tt + 2 * c1[1] * (np.outer(th, W) + np.outer(W, th)) + 2 * c1[1] * p * I3
            + 4 * c2[2] * q * tt + 4 * c2[1] * (np.outer(th, Mt) + np.outer(Mt, th))
            + 2 * c2[1] * q * I3 + 2 * c2[0] * M)


def _skew_many(a: np.ndarray) -> np.ndarray:
    z = np.zeros(len(a))
    return np.stack([np.stack([z, -a[:, 2], a[:, 1]], -1),
                     np.stack([a[:, 2], z, -a[:, 0]], -1),
                     np.stack([-a[:, 1], a[:, 0], z], -1)], -2)


ROT = ("a", "b")  # R a
TTM = ("b", "g")  # T^T m (first coefficient negated)


# ---------------------------------------------------------------- compiled reference points
@dataclass
class Control:
    """How one RP DOF is driven: prescribed (value, amplitude) while t <= until, else the
    load (value, amplitude); either may be None."""

    pres: tuple | None
    load: tuple | None
    until: float | None
    handover: float | None = None
    release: float | None = None  # load equivalent to the reaction at the last t <= until

    def prescribed_at(self, t: float) -> bool:
        if self.pres is None:
            return False
        return self.until is None or t <= self.until + 1e-12 * max(1.0, abs(self.until))

    def load_at(self, t: float) -> float:
        if self.load is None or self.prescribed_at(t):
            return 0.0
        val = self.load[0] * factor(self.load[1], t)
        if self.handover and self.release is not None:
            s = (t - self.until) / self.handover
            if s < 1.0:  # E9: from the released reaction into the given load
                val += (self.release - self.load[0] * factor(self.load[1], self.until)) * (1.0 - s)
        return val


def _check_covers(amp, t_end: float, what: str) -> None:
    """Refuse an amplitude table that ends (or starts) inside the analysis 0..t_end;
    what: the message head with {} where the amplitude's name goes."""
    if amp is not None and not amp.covers(0.0, t_end):
        raise ModelError(f"{what.format(repr(amp.name))} covers t = {amp.time[0]}.."
                         f"{amp.time[-1]} s but the analysis runs 0..{t_end} s; extend the table")


@dataclass
class RPData:
    name: str
    X: np.ndarray  # (3,) reference position
    dof0: int
    controls: list  # per DOF 0..5: Control
    slaves: np.ndarray  # indices into Rigid.sdofs / Rigid.a
    points: dict  # point name -> slave index
    point_X: dict  # point name -> reference coordinates
    # RMS distance (mm) of the tied nodes and attachment points from X: a moment residual
    # M about X is carried over the body by forces of about M / length (the force norm)
    length: float = 1.0


class Rigid:
    """Compiled reference points of a System (see the module docstring)."""

    def __init__(self, system, n0: int):
        m = system.model
        mesh = m.mesh
        nn = mesh.n_nodes
        names = [rp.name for rp in m.reference_points]
        if len(set(names)) != len(names):
            raise ModelError(f"reference point names must be unique, got {names}")
        n_rp = len(names)
        owner = np.full(nn, -1, dtype=np.int64)
        sd, sa = [], []
        self.rps: list[RPData] = []
        pt_dof = n0 + 6 * n_rp
        node_slaves, rp_pts = [], []
        for r, rp in enumerate(m.reference_points):
            where = f"reference point {rp.name!r}"
            X = np.asarray(rp.position, dtype=float).ravel()
            if X.shape != (3,) or not np.all(np.isfinite(X)):
                raise ModelError(f"{where}: position must be 3 finite coordinates (mm), got {rp.position}")
            controls = self._controls(rp, where, system)
            nodes = []
            for k, ref in enumerate(rp.tie):
                label = ref if isinstance(ref, str) else f"tie[{k}]"
                ids = np.unique(m.nodes_of(ref, f"{where}: tie set {label!r}"))
                other = owner[ids]
                clash = (other >= 0) & (other != r)
                if clash.any():
                    raise ModelError(
                        f"{where}: tie set {label!r} shares {int(clash.sum())} node(s) (e.g. node "
                        f"{int(ids[clash][0])}) with reference point {names[other[clash][0]]!r}: a node "
                        "can be tied to one rigid body only (over-constrained); split the node sets")
                self._check_dirichlet(system, ids, where, label)
                owner[ids] = r
                nodes.append(ids)
            ids = np.unique(np.concatenate(nodes)) if nodes else np.zeros(0, np.int64)
            node_slaves.append(ids)
            pts = {}
            for pname, P in rp.points.items():
                P = np.asarray(P, dtype=float).ravel()
                if P.shape != (3,) or not np.all(np.isfinite(P)):
                    raise ModelError(f"{where}: point {pname!r} must be 3 finite coordinates (mm)")
                pts[pname] = (pt_dof, P)
                pt_dof += 3
            if not len(ids) and not pts and any(c.load is not None for c in controls):
                free = [RP_DOFS[i] for i, c in enumerate(controls) if c.load is not None]
                raise ModelError(
                    f"{where}: DOFs {free} are load-controlled but nothing is tied or attached to "
                    "it, so nothing restrains them (singular); tie a node set, attach a spring "
                    "to one of its points, or prescribe those DOFs")
            self.rps.append(RPData(rp.name, X, n0 + 6 * r, controls, np.zeros(0, np.int64), {}, {}))
            rp_pts.append(pts)
        # slave arrays: tied nodes, then attachment points
        for rpd, ids in zip(self.rps, node_slaves, strict=True):
            start = sum(len(x) for x in sd)
            sd.append(3 * ids[:, None] + np.arange(3))
            sa.append(mesh.nodes[ids] - rpd.X)
            rpd.slaves = np.arange(start, start + len(ids))
        for rpd, pts in zip(self.rps, rp_pts, strict=True):
            start = sum(len(x) for x in sd)
            if pts:
                sd.append(np.array([d0 + np.arange(3) for d0, _ in pts.values()]))
                sa.append(np.array([P for _, P in pts.values()]) - rpd.X)
            rpd.points = {name: start + i for i, name in enumerate(pts)}
            rpd.point_X = {name: P for name, (_, P) in pts.items()}
            rpd.slaves = np.concatenate([rpd.slaves, start + np.arange(len(pts))])
        self.sdofs = np.concatenate(sd).astype(np.int64) if sd else np.zeros((0, 3), np.int64)
        self.point_loads = self._point_loads(m, system)
        self._pl_dofs = np.array([p[0] for p in self.point_loads], dtype=np.int64)
        self.a = np.concatenate(sa) if sa else np.zeros((0, 3))
        for rpd in self.rps:
            if len(rpd.slaves):
                L = float(np.sqrt(np.mean(np.sum(self.a[rpd.slaves] ** 2, axis=1))))
                rpd.length = L if L > 0.0 else 1.0
        self.n = pt_dof
        self.is_slave = np.zeros(self.n, dtype=bool)
        self.is_slave[self.sdofs.ravel()] = True
        self.has_moment_load = any(c.load is not None and (c.load[0] != 0.0 or c.handover)
                                   for rpd in self.rps for c in rpd.controls[3:])
        self._t_cache = (None, None, None)

    def fixed_at(self, t: float) -> np.ndarray:
        """RP DOFs prescribed at time t (a prescription with `until` releases its DOF)."""
        return self._active(t)[0]

    def _active(self, t: float):
        if self._t_cache[0] != t:
            fixed = np.array([r.dof0 + i for r in self.rps for i, c in enumerate(r.controls)
                              if c.prescribed_at(t)], dtype=np.int64)
            keep = ~self.is_slave
            keep[fixed] = False
            self._t_cache = (t, fixed, keep)
        return self._t_cache[1], self._t_cache[2]

    # ------------------------------------------------------------ validation helpers
    @staticmethod
    def _controls(rp, where, system):
        t_end = system.model.steps[-1].t_end
        loads, pres, until, hand = {}, {}, {}, {}
        for kind, items, store in (("load", rp.loads, loads), ("prescription", rp.prescribed, pres)):
            for it in items:
                if it.dof not in RP_DOFS:
                    raise ModelError(f"{where}: unknown DOF {it.dof!r}; use one of {list(RP_DOFS)}")
                if it.dof in store:
                    raise ModelError(f"{where}: DOF {it.dof!r} has two of {kind}s; give one")
                amp = it.amplitude
                _check_covers(amp, t_end, f"{where}: amplitude {{}} of DOF {it.dof!r}")
                store[it.dof] = (float(it.value), amp)
                if kind == "prescription":
                    u = getattr(it, "until", None)
                    if u is not None and not (np.isfinite(u) and 0 < u < t_end):
                        raise ModelError(f"{where}: DOF {it.dof!r}: until = {u} must lie inside "
                                         f"the analysis (0, {t_end}) s")
                    until[it.dof] = u
                    h = getattr(it, "handover", None)
                    if h is not None:
                        if u is None or not (np.isfinite(h) and h > 0):
                            raise ModelError(f"{where}: DOF {it.dof!r}: handover = {h} needs a "
                                             "release time (until) and a duration > 0 s")
                        hand[it.dof] = float(h)
        out = []
        for d in RP_DOFS:
            p, ld, u = pres.get(d), loads.get(d), until.get(d)
            if p is None and ld is None:
                raise ModelError(
                    f"{where}: DOF {d!r} has neither a load nor a prescription; give each of "
                    f"{list(RP_DOFS)} an RPLoad (value 0 leaves it free) or an RPPrescribed")
            if p is not None and ld is not None and u is None:
                raise ModelError(
                    f"{where}: DOF {d!r} has both a load and a prescription (over-constrained); "
                    "give one, or release the prescription with RPPrescribed(..., until=t) so "
                    "that the load takes over after t")
            if p is not None and u is not None and ld is None:
                raise ModelError(
                    f"{where}: DOF {d!r} is released at t = {u} s but has no RPLoad to take over "
                    "(it would be uncontrolled); add RPLoad for it (value 0 leaves it free)")
            out.append(Control(p, ld, u, hand.get(d)))
        return out

    def _point_loads(self, m, system) -> list:
        """[(global DOF, value, amplitude)] of every RPPointLoad, validated."""
        t_end = m.steps[-1].t_end if m.steps else 0.0
        out = []
        for rp, r in zip(m.reference_points, self.rps, strict=True):
            for i, pl in enumerate(rp.point_loads):
                where = f"reference point {rp.name!r}: point load #{i}"
                if pl.point not in r.points:
                    raise ModelError(f"{where}: no attachment point {pl.point!r}; the reference "
                                     f"point has {list(r.points)} (add it to `points`)")
                if pl.dof not in ("ux", "uy", "uz"):
                    raise ModelError(f"{where}: DOF {pl.dof!r} must be ux, uy or uz (a force; "
                                     "moments go on the reference point's rx/ry/rz)")
                if not np.isfinite(pl.value):
                    raise ModelError(f"{where}: value {pl.value} must be finite (N)")
                amp = pl.amplitude
                if m.steps:
                    _check_covers(amp, t_end, f"{where}: amplitude {{}}")
                dof = int(self.sdofs[r.points[pl.point]][("ux", "uy", "uz").index(pl.dof)])
                out.append((dof, float(pl.value), amp))
        return out

    def point_forces(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(DOFs, values) of the point loads at time t, added to the external load vector:
        the reduction (J^T f and the geometric term from the slave forces) then carries
        them to the body, with their moment about the turned lever arm."""
        v = np.array([p[1] * factor(p[2], t) for p in self.point_loads])
        return self._pl_dofs, v

    @staticmethod
    def _check_dirichlet(system, ids, where, label):
        for i, (d, _, _) in enumerate(system.bc):
            u = d[d < system.dofmap.n_u]
            common = np.intersect1d(u // 3, ids)
            if len(common):
                pr = system.model.prescribed[i]
                pname = pr.nodes if isinstance(pr.nodes, str) else f"prescribed[{i}]"
                raise ModelError(
                    f"{where}: tie set {label!r} shares {len(common)} node(s) (e.g. node "
                    f"{int(common[0])}) with the Dirichlet set {pname!r} ({pr.dof}): tied nodes "
                    "move with the rigid body; remove them from one of the sets, or prescribe "
                    "the reference point's DOF instead")

    # ------------------------------------------------------------ queries
    def rp(self, name: str) -> RPData:
        for r in self.rps:
            if r.name == name:
                return r
        raise ModelError(f"unknown reference point {name!r}; the model has {[r.name for r in self.rps]}")

    def point(self, rp_name: str, point: str):
        """(dofs (3,), reference coordinates (3,)) of an attachment point."""
        r = self.rp(rp_name)
        if point not in r.points:
            raise ModelError(f"reference point {rp_name!r} has no point {point!r}; it has {list(r.points)}")
        return self.sdofs[r.points[point]].copy(), r.point_X[point].copy()

    def prescribed_values(self, t: float) -> np.ndarray:
        """Values at the DOFs of fixed_at(t), in that order."""
        return np.array([c.pres[0] * factor(c.pres[1], t) for r in self.rps for c in r.controls
                         if c.prescribed_at(t)])

    def loads(self, r: RPData, t: float) -> np.ndarray:
        return np.array([c.load_at(t) for c in r.controls])

    # ------------------------------------------------------------ kinematics
    def apply(self, x: np.ndarray) -> None:
        """Set every slave displacement from its reference point's motion (in place)."""
        for r in self.rps:
            if not len(r.slaves):
                continue
            u, th = x[r.dof0:r.dof0 + 3], x[r.dof0 + 3:r.dof0 + 6]
            a = self.a[r.slaves]
            x[self.sdofs[r.slaves]] = u + a @ rotation(th).T - a

    def _jacobians(self, r: RPData, th):
        s = float(th @ th)
        return vmap_jac(th, self.a[r.slaves], *_pair(s, ROT, 1.0))

    def reduce_residual(self, R: np.ndarray, x: np.ndarray, t: float, Js=None) -> np.ndarray:
        """r = J^T R minus the reference-point loads; zero at slave DOFs (prescribed RP DOFs
        are left for the caller, who takes their reactions)."""
        Rr = R.copy()
        for i, r in enumerate(self.rps):
            th = x[r.dof0 + 3:r.dof0 + 6]
            f = R[self.sdofs[r.slaves]]  # (ns, 3)
            J = Js[i] if Js is not None else self._jacobians(r, th)
            load = self.loads(r, t)
            Rr[r.dof0:r.dof0 + 3] += f.sum(axis=0) - load[:3]
            Rr[r.dof0 + 3:r.dof0 + 6] += np.einsum("sij,si->j", J, f) - tangent(th).T @ load[3:]
        Rr[self.is_slave] = 0.0
        return Rr

    def reduce(self, R: np.ndarray, K: sp.csr_matrix, x: np.ndarray, t: float,
               eliminated: np.ndarray | None = None):
        """Reduced residual and tangent (prescribed RP DOFs eliminated); returns
        (R_r, K_r, reactions at fixed_at(t)). eliminated (bool per DOF): DOFs whose rows and
        columns K already holds as zero with 1 on the diagonal; K_r keeps only that 1.

        With T = D + C (D: identity without the slave DOFs, C: slave rows -> RP columns),
        T^T K T = D K D + D K C + C^T K D + C^T K C. C has only 6 columns per RP, so K C
        and C^T K are computed as dense (n, 6 n_rp) blocks from the slave columns/rows
        of K (_slave_products), and D K D by leaving out K's entries in slave rows and
        columns (a slave, like a prescribed RP DOF, keeps 1 on the diagonal)."""
        n = len(R)
        sdall = self.sdofs.ravel()
        rp_dofs = np.concatenate([r.dof0 + np.arange(6) for r in self.rps])
        Cd = np.zeros((len(sdall), len(rp_dofs)))
        grow, gcol, gval = [], [], []
        Js = []
        for i, r in enumerate(self.rps):
            th = x[r.dof0 + 3:r.dof0 + 6]
            s = float(th @ th)
            J = self._jacobians(r, th)
            Js.append(J)
            pos = 3 * r.slaves[:, None] + np.arange(3)  # rows of this RP's slaves in Cd
            for c in range(3):  # translations: d u_s / d u_ref = I
                Cd[pos[:, c], 6 * i + c] = 1.0
                Cd[pos[:, c], 6 * i + 3:6 * i + 6] = J[:, c, :]
            # geometric term of the rotation, and the tangent of the dead moment -T^T m
            f = R[self.sdofs[r.slaves]]
            a = self.a[r.slaves]
            W = np.cross(a, f).sum(axis=0)
            fa = np.einsum("si,sj->ij", f, a)
            M = 0.5 * (fa + fa.T) - np.trace(fa) * np.eye(3)
            G = vmap_hess(th, W, M, *_pair(s, ROT, 1.0))
            m_ext = self.loads(r, t)[3:]
            if np.any(m_ext):
                G = G - vmap_jac(th, m_ext, *_pair(s, TTM, -1.0))[0]
            dd = r.dof0 + 3 + np.arange(3)
            grow.append(np.repeat(dd, 3))
            gcol.append(np.tile(dd, 3))
            gval.append(G.ravel())
        K = canonical(K)
        fixed, keep = self._active(t)
        # K C (n, 6 n_rp) from K's slave columns and C^T K (6 n_rp, n) from its slave rows
        colpos = np.full(n, -1, dtype=np.int64)
        colpos[sdall] = np.arange(len(sdall))
        A, B = _slave_products(K.indptr, K.indices, K.data, colpos, Cd, sdall)
        core = Cd.T @ A[sdall]  # C^T K C
        rA = np.nonzero(keep & np.any(A != 0, axis=1))[0]
        cB = np.nonzero(keep & np.any(B != 0, axis=0))[0]
        kc = keep[rp_dofs]
        rows = [np.repeat(rA, kc.sum()), np.repeat(rp_dofs[kc], len(cB)),
                np.repeat(rp_dofs[kc], kc.sum())] + grow
        cols = [np.tile(rp_dofs[kc], len(rA)), np.tile(cB, kc.sum()),
                np.tile(rp_dofs[kc], kc.sum())] + gcol
        vals = [A[np.ix_(rA, kc)].ravel(), B[np.ix_(kc, cB)].ravel(), core[np.ix_(kc, kc)].ravel()] + gval
        rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
        # D K D: K's entries in kept rows and columns only. The DOFs eliminated before
        # (prescribed nodal DOFs: zero rows and columns, 1 on the diagonal) are left out
        # too, so the matrix reaches the linear solver without their stored zeros
        live = keep if eliminated is None else keep & ~eliminated[:n]
        drop = np.nonzero(~live)[0]
        ok = live[rows] & live[cols]
        rows = np.concatenate([rows[ok], drop])
        cols = np.concatenate([cols[ok], drop])
        vals = np.concatenate([vals[ok], np.ones(len(drop))])
        Kr = add_coo_keep_pattern(K, rows, cols, vals, keep=live)
        Rr = self.reduce_residual(R, x, t, Js)
        react = Rr[fixed].copy()
        Rr[fixed] = 0.0
        return Rr, Kr, react

    # ------------------------------------------------------------ handover state
    def commit(self, x: np.ndarray, react_full: np.ndarray, t: float) -> None:
        """After an accepted increment: for DOFs that are still prescribed and hand over to
        a load at their release, keep the load equivalent to the present reaction (forces
        as they are; moments as the spatial moment m = T^-T Q + the applied moment, so that
        -T^T m balances the body exactly; E9)."""
        for r in self.rps:
            if not any(c.handover and c.prescribed_at(t) for c in r.controls):
                continue
            th = x[r.dof0 + 3:r.dof0 + 6]
            rf = react_full[r.dof0:r.dof0 + 6]
            applied = self.loads(r, t)
            eq = np.concatenate([rf[:3] + applied[:3],
                                 np.linalg.solve(tangent(th).T, rf[3:]) + applied[3:]])
            for i, c in enumerate(r.controls):
                if c.handover and c.prescribed_at(t):
                    c.release = float(eq[i])

    def get_state(self) -> np.ndarray:
        return np.array([np.nan if c.release is None else c.release
                         for r in self.rps for c in r.controls])

    def set_state(self, state) -> None:
        v = np.asarray(state, dtype=float).ravel()
        cs = [c for r in self.rps for c in r.controls]
        if len(v) == len(cs):
            for c, val in zip(cs, v, strict=True):
                c.release = None if np.isnan(val) else float(val)

    # ------------------------------------------------------------ output
    def output(self, x: np.ndarray, react_full: np.ndarray, t: float) -> dict:
        """Per reference point: u (3), theta (3), R (3,3), reaction (6: forces N, generalised
        moments N mm conjugate to theta), reaction_moment (3: spatial moment T^-T Q), load (6)."""
        out = {}
        for r in self.rps:
            th = x[r.dof0 + 3:r.dof0 + 6]
            reac = react_full[r.dof0:r.dof0 + 6].copy()
            out[r.name] = {
                "u": x[r.dof0:r.dof0 + 3].copy(),
                "theta": th.copy(),
                "R": rotation(th),
                "reaction": reac,
                "reaction_moment": np.linalg.solve(tangent(th).T, reac[3:]),
                "load": self.loads(r, t),
            }
        return out
