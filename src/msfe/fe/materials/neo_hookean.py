"""Compressible neo-Hookean: W = mu/2 (I1 - 3) - mu ln J + lambda/2 (ln J)^2.

Cauchy stress sigma = mu/J (b - I) + lambda ln J / J I; spatial tangent
c = lambda/J I (x) I + 2 (mu - lambda ln J)/J II (Bonet & Wood 2008, eqs 6.28, 6.40),
the form FEBio calls "neo-Hookean".
"""

import numba as nb
import numpy as np

from msfe.fe.materials import Material, check_E_nu, lame, register, require
from msfe.fe.materials.isotropic import isotropic_tangent


@nb.njit(cache=True)
def point(F, params, aux, h_old, h_new, dt, sig, c):
    lam = params[0]
    mu = params[1]
    J = (
        F[0, 0] * (F[1, 1] * F[2, 2] - F[1, 2] * F[2, 1])
        - F[0, 1] * (F[1, 0] * F[2, 2] - F[1, 2] * F[2, 0])
        + F[0, 2] * (F[1, 0] * F[2, 1] - F[1, 1] * F[2, 0])
    )
    lnJ = np.log(J)
    # b = F F^T, its six entries as scalars (an array would be allocated at every point)
    b00 = F[0, 0] * F[0, 0] + F[0, 1] * F[0, 1] + F[0, 2] * F[0, 2]
    b11 = F[1, 0] * F[1, 0] + F[1, 1] * F[1, 1] + F[1, 2] * F[1, 2]
    b22 = F[2, 0] * F[2, 0] + F[2, 1] * F[2, 1] + F[2, 2] * F[2, 2]
    b01 = F[0, 0] * F[1, 0] + F[0, 1] * F[1, 1] + F[0, 2] * F[1, 2]
    b12 = F[1, 0] * F[2, 0] + F[1, 1] * F[2, 1] + F[1, 2] * F[2, 2]
    b02 = F[0, 0] * F[2, 0] + F[0, 1] * F[2, 1] + F[0, 2] * F[2, 2]
    a = mu / J
    s0 = (lam * lnJ - mu) / J
    sig[0] = a * b00 + s0
    sig[1] = a * b11 + s0
    sig[2] = a * b22 + s0
    sig[3] = a * b01
    sig[4] = a * b12
    sig[5] = a * b02
    l1 = lam / J
    m1 = (mu - lam * lnJ) / J
    isotropic_tangent(c, l1, m1)


def check(params: dict, where: str) -> np.ndarray:
    p = require(params, ("E", "nu"), where)
    check_E_nu(p["E"], p["nu"], where)
    return np.array(lame(p["E"], p["nu"]))


MATERIAL = register(
    Material(
        name="neo_hookean",
        param_names=("E", "nu"),
        check=check,
        point=point,
        doc="Compressible neo-Hookean (E [MPa], nu), Bonet & Wood form.",
    )
)
