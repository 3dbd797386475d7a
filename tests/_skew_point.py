"""A test material (tests/test_fe_tangent.py): small-strain isotropic elasticity whose
tangent gets an unsymmetric term c[0, 4] += params[2] at the Gauss points whose history
flag h_old[0] is set, to exercise the element's switch from the symmetric half sum to the
full one."""

import numba as nb

from msfe.fe.materials.isotropic import isotropic_tangent


@nb.njit(cache=True)
def point(F, params, aux, h_old, h_new, dt, sig, c):
    lam = params[0]
    mu = params[1]
    for m in range(6):
        sig[m] = 0.0
    isotropic_tangent(c, lam, mu)
    if h_old[0] != 0.0:
        c[0, 4] += params[2]
    h_new[0] = h_old[0]
