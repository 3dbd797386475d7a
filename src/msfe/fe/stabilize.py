"""Viscous stabilisation of load-controlled reference-point DOFs.

A rigid body driven by forces and moments (the femur, the patella) is held only by what
it touches: before first contact, along a frictionless sliding direction or about an
axis the ligaments barely resist, its stiffness is (near) zero and Newton's matrix is
singular or ill-conditioned. RPDamping adds a dashpot to each load-controlled DOF,

    f_d = c (q - q_n) / dt,   dR/dq = c / dt        (q: the DOF, q_n: its last converged value)

the quasi-static form of Abaqus's *STATIC, STABILIZE and of FEBio's rigid-body damping
(docs/theory.md part F, C21). For rotations q is the rotation vector, so (q - q_n)/dt is
the angular velocity to first order in the increment's rotation. The damping force is
written every increment (/interactions/<name>/force, N and N mm) so the share of the
applied load it took is on record; it vanishes wherever the body comes to rest.
Prescribed DOFs are not damped (their motion is given).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from msfe.fe.interactions import Contribution
from msfe.fe.model import RP_DOFS, ModelError


@dataclass
class RPDamping:
    name: str
    rp: str
    c: tuple = (0.0,) * 6  # ux, uy, uz in N s/mm; rx, ry, rz in N mm s/rad
    _xn: np.ndarray = field(default=None, init=False, repr=False)
    _tn: float = field(default=0.0, init=False, repr=False)
    _force: np.ndarray = field(default=None, init=False, repr=False)

    def setup(self, system):
        what = f"damping {self.name!r}"
        if system.rigid is None:
            raise ModelError(f"{what}: the model has no reference points")
        self._r = system.rigid.rp(self.rp)
        self._c = self.coefficients()
        self._dofs = self._r.dof0 + np.arange(6)
        self._xn = np.zeros(6)
        self._tn = 0.0
        self._force = np.zeros(6)

    def coefficients(self) -> np.ndarray:
        """c as 6 checked floats (ModelError naming the damping otherwise)."""
        c = np.asarray(self.c, dtype=float).ravel()
        if c.shape != (6,) or not np.all(np.isfinite(c)) or np.any(c < 0):
            raise ModelError(f"damping {self.name!r}: c must be 6 non-negative coefficients for "
                             f"{list(RP_DOFS)} (N s/mm, N mm s/rad), got {self.c}")
        return c

    def _rate(self, x, t):
        dt = t - self._tn
        if dt <= 0.0:
            return None, None
        free = np.array([not ctl.prescribed_at(t) for ctl in self._r.controls]) & (self._c > 0)
        return free, dt

    def evaluate(self, system, x, t, want_K) -> Contribution:
        free, dt = self._rate(x, t)
        if free is None or not free.any():
            return Contribution.empty()
        d = self._dofs[free]
        c = self._c[free]
        R = c * (x[d] - self._xn[free]) / dt
        if not want_K:
            return Contribution(d, R)
        return Contribution(d, R, d, d, c / dt)

    def commit(self, system, x, t):
        free, dt = self._rate(x, t)
        q = x[self._dofs]
        self._force = np.zeros(6)
        if free is not None:
            self._force[free] = self._c[free] * (q[free] - self._xn[free]) / dt
        self._xn = q.copy()
        self._tn = float(t)

    def output(self, system, x) -> dict:
        return {"force": self._force.copy()}

    def get_state(self) -> dict:
        return {"xn": self._xn.copy(), "tn": np.array([self._tn]), "force": self._force.copy()}

    def set_state(self, state: dict):
        self._xn = np.asarray(state["xn"], dtype=float).copy()
        self._tn = float(np.asarray(state["tn"]).ravel()[0])
        self._force = np.asarray(state["force"], dtype=float).copy()
