"""A Model compiled for solving: DOFs, pattern, element blocks, loads, constraints.

System.evaluate(x, x_n, hist, dt, t) returns the global residual R = f_int - f_ext and the
tangent dR/dx as CSR values on the fixed pattern, plus the Gauss-point output and the
updated history. Prescribed DOFs are eliminated by zeroing their rows and columns and
putting 1 on the diagonal (their correction is zero once x holds the prescribed value),
which keeps the pattern, and the Pardiso analysis, fixed for the whole run.

Reference points (msfe.fe.rigid) add DOFs after the nodal ones (n_dof >= pattern.n);
their tied slave DOFs are eliminated by the transformation in `linearize`, which the
solver calls for the reduced residual, tangent and reactions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from msfe.fe import assembly, element, hex8, rigid
from msfe.fe import materials as mats
from msfe.fe.materials import permeability as perms
from msfe.fe.mesh import check_quality
from msfe.fe.model import DOF_NAMES, Model, ModelError, factor


@dataclass
class BlockData:
    name: str
    material: mats.Material
    params: np.ndarray
    perm_law: object
    pparams: np.ndarray
    elements: np.ndarray  # ids into the mesh
    conn: np.ndarray
    edof: np.ndarray
    kmap: np.ndarray
    color_ptr: np.ndarray
    color_elems: np.ndarray
    small: bool
    has_p: bool
    aux: np.ndarray  # (ne, 8, NAUX)
    n_hist: int
    h0: np.ndarray  # (ne, 8, nh) initial history


@dataclass
class Evaluation:
    R: np.ndarray
    Kdata: np.ndarray | None
    hist: list[np.ndarray]
    gp: list[dict]
    fail_element: int  # -1 when all Jacobians are positive
    fail_block: str = ""
    K_extra: tuple | None = None  # (rows, cols, vals) COO from interactions


def gauss_aux(mesh, conn: np.ndarray) -> np.ndarray:
    """Interpolate the mesh's node fields to the Gauss points as the material aux vector."""
    aux = np.zeros((len(conn), 8, mats.NAUX))
    Ng = element.N_GP  # (gp, node)
    slots = {"depth": (mats.AUX_DEPTH, 1), "normal": (mats.AUX_NORMAL, 3),
             "split_line": (mats.AUX_SPLIT, 3), "circumferential": (mats.AUX_CIRC, 3)}
    for name, (i0, n) in slots.items():
        if name not in mesh.node_fields:
            continue
        f = mesh.node_fields[name].reshape(mesh.n_nodes, n)
        v = np.einsum("qa,eak->eqk", Ng, f[conn])
        if n == 3:
            nrm = np.linalg.norm(v, axis=2, keepdims=True)
            v = v / np.where(nrm > 0, nrm, 1.0)
        aux[:, :, i0 : i0 + n] = v
    return aux


class System:
    def __init__(self, model: Model, check_mesh: bool = True):
        self.model = model
        mesh = model.mesh
        if check_mesh:
            check_quality(mesh, source=f"model {model.name!r}")
        if not model.blocks:
            raise ModelError(f"model {model.name!r} has no element blocks")
        if not model.steps:
            raise ModelError(f"model {model.name!r} has no steps: add at least one Step")
        # blocks
        raw = []
        seen = np.zeros(mesh.n_elements, dtype=bool)
        for b in model.blocks:
            where = f"block {b.name!r}"
            mat = mats.get(b.material)
            pv = mat.check(dict(b.params), where)
            els = model.elements_of(b.elements, where)
            if seen[els].any():
                raise ModelError(f"{where}: elements also belong to another block")
            seen[els] = True
            if b.permeability is not None:
                pp = dict(b.permeability)
                law = perms.get(pp.pop("law", "constant"))
                ppv = law.check(pp, where + " permeability")
            else:
                law, ppv = None, np.zeros(1)
            for need in mat.needs_aux:
                if need not in mesh.node_fields:
                    raise ModelError(
                        f"{where}: material {mat.name!r} needs the node field {need!r} "
                        "(e.g. from the knee builder's layered mesh)"
                    )
            raw.append((b, mat, pv, law, ppv, els))
        self.dofmap = assembly.make_dofmap(
            mesh.n_nodes, [mesh.elements[els] for (_, _, _, law, _, els) in raw if law is not None]
        )
        # pressure loads: face dofs enter the pattern through their elements already
        self.pattern = assembly.build_pattern(self.dofmap, [mesh.elements[els] for *_, els in raw])
        self.blocks: list[BlockData] = []
        for b, mat, pv, law, ppv, els in raw:
            conn = mesh.elements[els]
            has_p = law is not None
            edof = self.dofmap.edof(conn, has_p)
            cptr, celems = assembly.colour(conn)
            aux = gauss_aux(mesh, conn)
            nh = int(mat.n_history(pv))
            h0 = np.zeros((len(els), 8, max(nh, 1)))
            if mat.init_history is not None and nh:
                h0[:] = mat.init_history(pv, aux.reshape(-1, mats.NAUX)).reshape(len(els), 8, nh)
            self.blocks.append(
                BlockData(b.name, mat, pv, law.law if has_p else perms.constant_law, ppv, els, conn,
                          edof, assembly.kmap(self.pattern, edof), cptr, celems, mat.small_strain,
                          has_p, aux, nh, h0)
            )
        self.symmetric = (not any(p.follower for p in model.pressures)) and all(
            bd.small or not bd.has_p for bd in self.blocks
        )
        self._setup_constraints()
        self._setup_loads()
        self._check_amplitudes()
        self.rigid = rigid.Rigid(self, self.pattern.n) if model.reference_points else None
        self.n_dof = self.rigid.n if self.rigid is not None else self.pattern.n
        if self.rigid is not None:
            self.symmetric = self.symmetric and not self.rigid.has_moment_load
        self.isfixed = np.concatenate([self.isfixed, np.zeros(self.n_dof - self.pattern.n, bool)])
        self.is_p = np.zeros(self.n_dof, dtype=bool)
        self.is_p[self.dofmap.n_u:self.pattern.n] = True
        # reference-point rotations: their residuals and reactions are moments (N mm). The
        # force norm counts a moment residual M as M / L, L the rigid body's RMS radius
        # (docs/theory.md section 4): counted in N, the femur's 10 N mm at the notch edge
        # of the paper-sized knee outweighed its 3 N of nodal forces and stopped the stance
        self.is_rot = np.zeros(self.n_dof, dtype=bool)
        self.norm_w = np.ones(self.n_dof)
        if self.rigid is not None:
            for r in self.rigid.rps:
                self.is_rot[r.dof0 + 3:r.dof0 + 6] = True
                self.norm_w[r.dof0 + 3:r.dof0 + 6] = 1.0 / r.length
        self.interactions = list(model.interactions)
        names = [i.name for i in self.interactions]
        if len(set(names)) != len(names):
            raise ModelError(f"interaction names must be unique, got {names}")
        for inter in self.interactions:
            inter.setup(self)
        self.symmetric = self.symmetric and all(getattr(i, "symmetric", True)
                                                for i in self.interactions)

    # ------------------------------------------------------------ constraints and loads
    def _dofs(self, nodes, dof: str, what: str) -> np.ndarray:
        if dof not in DOF_NAMES:
            raise ModelError(f"{what}: unknown DOF {dof!r}; use one of {list(DOF_NAMES)}")
        if dof == "p":
            bad = self.dofmap.p_index[nodes] < 0
            if bad.any():
                raise ModelError(
                    f"{what}: pore pressure prescribed on {int(bad.sum())} node(s) that belong to no "
                    f"poroelastic block (e.g. node {int(nodes[bad][0])}); restrict the node set"
                )
            return self.dofmap.p_index[nodes]
        return self.dofmap.u(nodes, DOF_NAMES[dof])

    def _setup_constraints(self):
        m = self.model
        self.bc = []
        for i, pr in enumerate(m.prescribed):
            what = f"prescribed[{i}] ({pr.dof} on {pr.nodes if isinstance(pr.nodes, str) else 'nodes'})"
            nodes = m.nodes_of(pr.nodes, what)
            d = self._dofs(nodes, pr.dof, what)
            val = np.broadcast_to(np.asarray(pr.value, dtype=float), d.shape).copy()
            self.bc.append((d, val, pr.amplitude))
        all_d = np.concatenate([d for d, _, _ in self.bc]) if self.bc else np.zeros(0, np.int64)
        self.fixed = np.unique(all_d)
        n = self.pattern.n
        isfixed = np.zeros(n, dtype=bool)
        isfixed[self.fixed] = True
        self.isfixed = isfixed
        rows = np.repeat(np.arange(n), np.diff(self.pattern.indptr))
        cols = self.pattern.indices
        self._zero_pos = np.nonzero(isfixed[rows] | isfixed[cols])[0]
        self._diag_pos = np.nonzero(isfixed[rows] & (rows == cols))[0]
        # pressure DOFs with no drainage anywhere make an undrained, still solvable system;
        # a u DOF set that leaves rigid motions is caught by the linear solver's check

    def prescribed_values(self, t: float) -> np.ndarray:
        g = np.zeros(self.pattern.n)
        for d, val, amp in self.bc:
            g[d] = val * factor(amp, t)
        return g[self.fixed]

    def fixed_at(self, t: float) -> np.ndarray:
        """All prescribed DOFs at time t (nodal, then reference-point DOFs)."""
        if self.rigid is None:
            return self.fixed
        return np.concatenate([self.fixed, self.rigid.fixed_at(t)])

    def prescribe(self, x: np.ndarray, t: float) -> None:
        """Put the prescribed values of time t into x (nodal and reference-point DOFs) and
        carry the tied slaves with their reference points (in place)."""
        x[self.fixed] = self.prescribed_values(t)
        if self.rigid is not None:
            x[self.rigid.fixed_at(t)] = self.rigid.prescribed_values(t)
            self.rigid.apply(x)

    def _setup_loads(self):
        m = self.model
        mesh = m.mesh
        n = self.pattern.n
        self.dead = []  # (unit vector, amplitude)
        for i, f in enumerate(m.nodal_forces):
            what = f"nodal_forces[{i}]"
            nodes = m.nodes_of(f.nodes, what)
            if f.dof == "p":
                raise ModelError(f"{what}: nodal forces act on ux, uy, uz only")
            v = np.zeros(n)
            np.add.at(v, self._dofs(nodes, f.dof, what), np.broadcast_to(f.value, nodes.shape))
            self.dead.append((v, f.amplitude))
        for i, tr in enumerate(m.tractions):
            fn = self._face_nodes(tr.surface, f"tractions[{i}]")
            v = np.zeros(n)
            w = _face_weights(mesh.nodes[fn])  # (nf, 4) nodal area shares
            for k in range(3):
                np.add.at(v, 3 * fn.ravel() + k, (w * tr.vector[k]).ravel())
            self.dead.append((v, tr.amplitude))
        self.follower = []
        for i, pr in enumerate(m.pressures):
            fn = self._face_nodes(pr.surface, f"pressures[{i}]")
            if pr.follower:
                fd = (3 * fn[:, :, None] + np.arange(3)).reshape(len(fn), 12)
                self.follower.append((fn, fd, assembly.kmap(self.pattern, fd), pr.value, pr.amplitude))
            else:
                X = mesh.nodes[fn]
                fvec = _pressure_forces(X, np.zeros_like(X))  # (nf, 4, 3) for unit pressure
                v = np.zeros(n)
                np.add.at(v, (3 * fn[:, :, None] + np.arange(3)).ravel(), -pr.value * fvec.ravel())
                self.dead.append((v, pr.amplitude))

    def _face_nodes(self, surface: str, what: str) -> np.ndarray:
        try:
            return self.model.mesh.face_nodes(surface)
        except Exception as exc:
            raise ModelError(f"{what}: {exc}") from exc

    def _check_amplitudes(self):
        m = self.model
        t_prev = 0.0
        for s in m.steps:
            if s.t_end <= t_prev:
                raise ModelError(f"step {s.name!r}: t_end = {s.t_end} must exceed the previous end {t_prev}")
            if s.dt <= 0:
                raise ModelError(f"step {s.name!r}: dt must be > 0")
            t_prev = s.t_end
        t_end = m.steps[-1].t_end
        items = [("prescribed", p.amplitude) for p in m.prescribed]
        items += [("nodal_forces", f.amplitude) for f in m.nodal_forces]
        items += [("pressures", p.amplitude) for p in m.pressures]
        items += [("tractions", p.amplitude) for p in m.tractions]
        for what, amp in items:
            if amp is not None and not amp.covers(0.0, t_end):
                raise ModelError(
                    f"{what}: amplitude {amp.name!r} covers t = {amp.time[0]}..{amp.time[-1]} s but the "
                    f"analysis runs 0..{t_end} s; extend the table to cover every step"
                )

    # ------------------------------------------------------------ state
    def initial_state(self):
        x = np.zeros(self.n_dof)
        return x, [b.h0.copy() for b in self.blocks]

    def external(self, t: float) -> np.ndarray:
        f = np.zeros(self.n_dof)
        n = self.pattern.n
        for v, amp in self.dead:
            f[:n] += v * factor(amp, t)
        if self.rigid is not None:
            d, v = self.rigid.point_forces(t)
            np.add.at(f, d, v)
        return f

    # ------------------------------------------------------------ evaluation
    def evaluate(self, x, xn, hist_old, dt, t, want_K=True) -> Evaluation:
        """Residual and tangent at x; with reference points, x's slave DOFs are first set
        from the rigid map (in place), so the caller's x stays consistent."""
        if self.rigid is not None:
            self.rigid.apply(x)
        R = np.zeros(self.n_dof)
        Kdata = np.zeros(self.pattern.nnz) if want_K else np.zeros(1)
        X = self.model.mesh.nodes
        hist_new, gps = [], []
        fail = np.zeros(1, np.int64)
        fail_el, fail_block = -1, ""
        for b, ho in zip(self.blocks, hist_old, strict=True):
            ne = len(b.conn)
            hn = ho.copy()
            gp = {
                "stress": np.zeros((ne, 8, 6)),
                "strain": np.zeros((ne, 8, 6)),
                "p": np.zeros((ne, 8)),
                "J": np.zeros((ne, 8)),
            }
            element.assemble_block(
                X, b.conn, b.edof, x, xn, dt, b.small, b.has_p, want_K,
                b.material.point, b.params, b.aux, ho, hn, b.perm_law, b.pparams,
                b.color_ptr, b.color_elems, b.kmap, R, Kdata,
                gp["stress"], gp["strain"], gp["p"], gp["J"], fail,
            )
            if fail[0] and fail_el < 0:
                fail_el, fail_block = int(b.elements[fail[0] - 1]), b.name
            hist_new.append(hn)
            gps.append(gp)
        R -= self.external(t)
        for fn, fd, km, val, amp in self.follower:
            P = val * factor(amp, t)
            X_ = X[fn]
            u_ = x[fd].reshape(len(fn), 4, 3)
            fvec = _pressure_forces(X_, u_)
            np.add.at(R, fd.ravel(), P * fvec.ravel())
            if want_K and P != 0.0:
                Kf = _pressure_tangent(X_ + u_)
                np.add.at(Kdata, km.ravel(), P * Kf.ravel())
        K_extra = None
        if self.interactions:
            rows, cols, vals = [], [], []
            for inter in self.interactions:
                c = inter.evaluate(self, x, t, want_K)
                np.add.at(R, c.R_idx, c.R_val)
                if want_K and c.K_rows is not None and len(c.K_rows):
                    rows.append(c.K_rows)
                    cols.append(c.K_cols)
                    vals.append(c.K_vals)
            if want_K and rows:
                K_extra = (np.concatenate(rows), np.concatenate(cols), np.concatenate(vals))
        return Evaluation(R, Kdata if want_K else None, hist_new, gps, fail_el, fail_block, K_extra)

    def eliminate(self, R: np.ndarray, Kdata: np.ndarray, K_extra=None):
        """Reactions at prescribed DOFs, then zero their rows/columns (1 on the diagonal).

        Returns (reactions, K_extra without the entries in prescribed rows/columns)."""
        react = R[self.fixed].copy()
        R[self.fixed] = 0.0
        Kdata[self._zero_pos] = 0.0
        Kdata[self._diag_pos] = 1.0
        if K_extra is not None:
            r, c, v = K_extra
            keep = ~(self.isfixed[r] | self.isfixed[c])
            K_extra = (r[keep], c[keep], v[keep])
        return react, K_extra

    def matrix(self, Kdata, K_extra=None) -> sp.csr_matrix:
        # reference-point DOFs: empty rows/columns after the nodal pattern
        K = self.pattern.matrix(Kdata, self.n_dof)
        if K_extra is not None and len(K_extra[0]):
            K = assembly.add_coo_keep_pattern(K, *K_extra)
        return K

    def linearize(self, ev: Evaluation, x: np.ndarray, t: float):
        """(R, K, reactions) ready for the Newton solve: prescribed DOFs and tied slaves
        eliminated, R and K reduced by the rigid transformation; reactions (n_dof,) hold
        R at prescribed nodal DOFs and the reduced residual at prescribed RP DOFs.
        ev.R and ev.Kdata are modified."""
        react, K_extra = self.eliminate(ev.R, ev.Kdata, ev.K_extra)
        react_full = np.zeros(self.n_dof)
        react_full[self.fixed] = react
        K = self.matrix(ev.Kdata, K_extra)
        R = ev.R
        if self.rigid is not None:
            R, K, r_rp = self.rigid.reduce(R, K, x, t, eliminated=self.isfixed)
            react_full[self.rigid.fixed_at(t)] = r_rp
        return R, K, react_full

    def residual(self, ev: Evaluation, x: np.ndarray, t: float):
        """(R, reactions) as linearize gives them, without the tangent (for a state whose
        residual is checked before a Newton step is needed). ev.R is modified."""
        react_full = np.zeros(self.n_dof)
        return self._reduce_residual(ev.R, x, t, react_full), react_full

    def reduced_residual(self, R: np.ndarray, x: np.ndarray, t: float) -> np.ndarray:
        """The residual Newton drives to zero (prescribed DOFs and slaves zeroed), e.g. for a
        line search; R is modified."""
        return self._reduce_residual(R, x, t, None)

    def _reduce_residual(self, R, x, t, react_full):
        if react_full is not None:
            react_full[self.fixed] = R[self.fixed]
        R[self.fixed] = 0.0
        if self.rigid is not None:
            R = self.rigid.reduce_residual(R, x, t)
            fx = self.rigid.fixed_at(t)
            if react_full is not None:
                react_full[fx] = R[fx]
            R[fx] = 0.0
        return R


# ---------------------------------------------------------------- surface loads

def _quad_tables():
    N = np.empty((4, 4))
    dN = np.empty((4, 4, 2))
    for g, (s, t) in enumerate(hex8.QUAD_GAUSS):
        N[g], dN[g] = hex8.quad_shape(s, t)
    return N, dN


_QN, _QDN = _quad_tables()


def _face_weights(X: np.ndarray) -> np.ndarray:
    """Consistent nodal area shares int N_a dA of bilinear faces, (nf, 4)."""
    xs = np.einsum("gb,fbk->fgk", _QDN[:, :, 0], X)
    xt = np.einsum("gb,fbk->fgk", _QDN[:, :, 1], X)
    da = np.linalg.norm(np.cross(xs, xt), axis=2)  # (nf, g)
    return np.einsum("ga,fg->fa", _QN, da)


def _pressure_forces(X: np.ndarray, u: np.ndarray) -> np.ndarray:
    """int N_a n da over each face (current configuration), (nf, 4, 3); pressure 1."""
    x = X + u
    xs = np.einsum("gb,fbk->fgk", _QDN[:, :, 0], x)
    xt = np.einsum("gb,fbk->fgk", _QDN[:, :, 1], x)
    nda = np.cross(xs, xt)  # (nf, g, 3)
    return np.einsum("ga,fgk->fak", _QN, nda)


def _skew(v):
    z = np.zeros(v.shape[:-1])
    return np.stack(
        [np.stack([z, -v[..., 2], v[..., 1]], -1),
         np.stack([v[..., 2], z, -v[..., 0]], -1),
         np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def _pressure_tangent(x: np.ndarray) -> np.ndarray:
    """d/dx_b of int N_a (x_s cross x_t) dst, (nf, 12, 12) for unit pressure."""
    xs = np.einsum("gb,fbk->fgk", _QDN[:, :, 0], x)
    xt = np.einsum("gb,fbk->fgk", _QDN[:, :, 1], x)
    Ss, St = _skew(xs), _skew(xt)  # (nf, g, 3, 3)
    # d(xs x xt) = dN_b,s (-[xt]x) dx_b + dN_b,t [xs]x dx_b
    K = np.einsum("ga,gb,fgij->faibj", _QN, _QDN[:, :, 1], Ss) - np.einsum(
        "ga,gb,fgij->faibj", _QN, _QDN[:, :, 0], St
    )
    return K.reshape(len(x), 12, 12)
