"""Linear spring elements (ligaments): along the current line between their two ends.

An end is a mesh node (Node), an attachment point carried by a reference point
(RPPoint, msfe.fe.rigid: its 3 DOFs are slaves of the rigid body, eliminated there), or
a fixed point in space (Fixed). With l the current length and L0 the rest length,
  L0 = L_initial / (1 + prestrain),   N = k (l - L0)   (tension positive),
  f_b = N n = -f_a,  n = (x_b - x_a) / l,
  K_bb = dN/dl n n^T + N / l (I - n n^T),  K_aa = K_bb,  K_ab = K_ba = -K_bb.
tension_only: exact switch N = k max(l - L0, 0) (kink at l = L0; Newton handles it as a
change of active set), or with smooth = w > 0 a C1 quadratic blend over the strain band
|l - L0| < w L0 / 2 (docs/theory.md part E). All springs of one Springs
interaction are evaluated at once (numpy over springs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from msfe.fe.interactions import Contribution
from msfe.fe.model import ModelError


@dataclass
class Node:
    node: int | str  # node id, or the name of a node set holding exactly one node


@dataclass
class RPPoint:
    rp: str
    point: str


@dataclass
class Fixed:
    xyz: tuple[float, float, float]


@dataclass
class Spring:
    a: Node | RPPoint | Fixed
    b: Node | RPPoint | Fixed
    k: float  # N/mm
    prestrain: float = 0.0  # (L_initial - L0) / L0
    tension_only: bool = False
    smooth: float = 0.0  # width of the C1 switch in strain units (tension_only only); 0: exact
    name: str = ""


def spring_force(delta, L0, k, tension_only, smooth):
    """N and dN/dl for elongation delta = l - L0 (arrays over springs)."""
    N = k * delta
    dN = k * np.ones_like(delta)
    w = smooth * L0
    to = np.asarray(tension_only, dtype=bool)
    exact = to & (w <= 0)
    slack = exact & (delta <= 0)
    N = np.where(slack, 0.0, N)
    dN = np.where(slack, 0.0, dN)
    sm = to & (w > 0)
    if sm.any():
        ws = np.where(sm, w, 1.0)
        below = sm & (delta <= -ws / 2)
        band = sm & (np.abs(delta) < ws / 2)
        N = np.where(below, 0.0, np.where(band, k * (delta + ws / 2) ** 2 / (2 * ws), N))
        dN = np.where(below, 0.0, np.where(band, k * (delta + ws / 2) / ws, dN))
    return N, dN


class Springs:
    """A group of springs as one interaction (msfe.fe.interactions seam)."""

    def __init__(self, name: str, springs: list[Spring]):
        self.name = name
        self.springs = list(springs)

    def _end(self, system, e, where):
        m = system.model
        if isinstance(e, Node):
            if isinstance(e.node, str):
                ids = m.nodes_of(e.node, where)
                if len(ids) != 1:
                    raise ModelError(f"{where}: node set {e.node!r} has {len(ids)} nodes; a spring "
                                     "end needs exactly one")
                nid = int(ids[0])
            else:
                nid = int(e.node)
                if not 0 <= nid < m.mesh.n_nodes:
                    raise ModelError(f"{where}: node {nid} outside 0..{m.mesh.n_nodes - 1}")
            return 3 * nid + np.arange(3), m.mesh.nodes[nid].copy()
        if isinstance(e, RPPoint):
            if system.rigid is None:
                raise ModelError(f"{where}: end on reference point {e.rp!r} but the model has "
                                 "no reference points")
            try:
                return system.rigid.point(e.rp, e.point)
            except ModelError as exc:
                raise ModelError(f"{where}: {exc}") from exc
        if isinstance(e, Fixed):
            P = np.asarray(e.xyz, dtype=float).ravel()
            if P.shape != (3,) or not np.all(np.isfinite(P)):
                raise ModelError(f"{where}: fixed end needs 3 finite coordinates")
            return np.full(3, -1, dtype=np.int64), P
        raise ModelError(f"{where}: an end must be springs.Node, RPPoint or Fixed, got {e!r}")

    def setup(self, system):
        if not self.springs:
            raise ModelError(f"springs {self.name!r}: no springs given")
        da, db, Xa, Xb = [], [], [], []
        for i, s in enumerate(self.springs):
            where = f"springs {self.name!r}: spring {s.name or i!r}"
            if not (np.isfinite(s.k) and s.k > 0):
                raise ModelError(f"{where}: stiffness k = {s.k} must be > 0 (N/mm)")
            if not (np.isfinite(s.prestrain) and s.prestrain > -1):
                raise ModelError(f"{where}: prestrain = {s.prestrain} must be > -1")
            if s.smooth < 0:
                raise ModelError(f"{where}: smooth = {s.smooth} must be >= 0")
            a, pa = self._end(system, s.a, where + " end a")
            b, pb = self._end(system, s.b, where + " end b")
            if np.linalg.norm(pb - pa) <= 0:
                raise ModelError(f"{where}: the two ends coincide (zero initial length)")
            da.append(a)
            db.append(b)
            Xa.append(pa)
            Xb.append(pb)
        self.dofs = np.hstack([np.array(da), np.array(db)]).astype(np.int64)  # (ns, 6), -1 fixed
        self.X = np.hstack([np.array(Xa), np.array(Xb)])  # (ns, 6)
        self.L_init = np.linalg.norm(self.X[:, 3:] - self.X[:, :3], axis=1)
        self.k = np.array([s.k for s in self.springs], dtype=float)
        self.L0 = self.L_init / (1.0 + np.array([s.prestrain for s in self.springs]))
        self.tension_only = np.array([s.tension_only for s in self.springs])
        self.smooth = np.array([s.smooth for s in self.springs], dtype=float)

    def _kinematics(self, x):
        d = np.where(self.dofs >= 0, x[np.maximum(self.dofs, 0)], 0.0)
        pos = self.X + d
        v = pos[:, 3:] - pos[:, :3]
        length = np.linalg.norm(v, axis=1)
        return v, length

    def evaluate(self, system, x, t, want_K) -> Contribution:
        v, length = self._kinematics(x)
        if np.any(length <= 0):
            raise FloatingPointError(f"springs {self.name!r}: a spring has collapsed to zero length")
        n = v / length[:, None]
        N, dN = spring_force(length - self.L0, self.L0, self.k, self.tension_only, self.smooth)
        f = N[:, None] * n
        Rl = np.hstack([-f, f])  # (ns, 6)
        live = self.dofs >= 0
        R_idx, R_val = self.dofs[live], Rl[live]
        if not want_K:
            return Contribution(R_idx, R_val)
        nn = np.einsum("si,sj->sij", n, n)
        Kb = dN[:, None, None] * nn + (N / length)[:, None, None] * (np.eye(3) - nn)
        K = np.block([[Kb, -Kb], [-Kb, Kb]])  # (ns, 6, 6)
        rows = np.repeat(self.dofs[:, :, None], 6, axis=2)
        cols = np.repeat(self.dofs[:, None, :], 6, axis=1)
        keep = (rows >= 0) & (cols >= 0)
        return Contribution(R_idx, R_val, rows[keep], cols[keep], K[keep])

    def output(self, system, x) -> dict:
        """force N (N, tension positive), length l (mm), strain (l - L0) / L0, and
        vector = N n (n from end a to end b): the force the spring exerts on its end a
        (on end b it is -vector), e.g. what a fixed end passes to the ground."""
        v, length = self._kinematics(x)
        N, _ = spring_force(length - self.L0, self.L0, self.k, self.tension_only, self.smooth)
        return {"force": N, "length": length, "strain": (length - self.L0) / self.L0,
                "vector": N[:, None] * v / length[:, None]}
