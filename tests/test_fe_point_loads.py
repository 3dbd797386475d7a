"""Dead forces at reference-point attachment points (model.RPPointLoad): the moment turns
with the body. A body hinged at its reference point (rz free, every other DOF
prescribed) carries a dead force -F y at a point hanging L below it and a dead moment M
about z: equilibrium M = F L sin(theta), so theta = asin(M / (F L)), against the closed
form; the reduced tangent against finite differences; bad input."""

import numpy as np
import pytest

from msfe.fe.mesh import structured_box
from msfe.fe.model import (
    Amplitude,
    Block,
    Model,
    ModelError,
    Prescribed,
    ReferencePoint,
    RPLoad,
    RPPointLoad,
    RPPrescribed,
    Step,
)
from msfe.fe.results import read_results
from msfe.fe.solver import solve
from msfe.fe.system import System

F, L, M = 10.0, 20.0, 160.0  # N, mm, N mm: M / (F L) = 0.8


def _model(point_loads=None, M_amp=None, free=("rz",)):
    mesh = structured_box(1, 1, 1, (1.0, 1.0, 1.0), origin=(50.0, 50.0, 50.0))
    pres = [RPPrescribed(d) for d in ("ux", "uy", "uz", "rx", "ry", "rz") if d not in free]
    ramp = Amplitude(np.array([0.0, 1.0]), np.array([0.0, 1.0]), "ramp")
    pls = point_loads if point_loads is not None else [RPPointLoad("bob", "uy", -F)]
    rp = ReferencePoint("rp", (0.0, 0.0, 0.0), points={"bob": (0.0, -L, 0.0)},
                        loads=[RPLoad("rz", M, M_amp or ramp)]
                        + [RPLoad(d, 0.0) for d in free if d != "rz"], prescribed=pres,
                        point_loads=pls)
    return Model(mesh, [Block("b", "all", "neo_hookean", {"E": 1.0, "nu": 0.3})],
                 prescribed=[Prescribed("all", d) for d in ("ux", "uy", "uz")],
                 reference_points=[rp], steps=[Step("a", 1.0, 0.125, dt_max=0.125)])


def test_hanging_body_turns_to_the_closed_form_angle(tmp_path):
    # the force norm counts the moment residual over the body's radius (20 mm, the bob's
    # distance), so the default rtol 1e-8 stops one quadratic iteration before 1e-9 rad
    from dataclasses import replace

    from msfe.fe.model import SolverOptions

    solve(replace(_model(), options=SolverOptions(rtol=1e-12)), str(tmp_path / "p.h5"))
    r = read_results(tmp_path / "p.h5")
    th = r["rigid"]["rp"]["theta"][:, 2]
    t = r["time"]
    assert np.allclose(th, np.arcsin(M * t / (F * L)), rtol=0, atol=1e-9)
    assert abs(th[-1] - np.arcsin(0.8)) < 1e-9


def test_reduced_tangent_matches_finite_differences():
    # a general force, the three rotations free (out of equilibrium: only the tangent is
    # checked): K_r against central differences of the reduced residual
    pls = [RPPointLoad("bob", d, v) for d, v in (("ux", 3.0), ("uy", -F), ("uz", 4.0))]
    m = _model(pls, free=("rx", "ry", "rz"))
    sysm = System(m)
    x, hist = sysm.initial_state()
    rng = np.random.default_rng(3)
    q = sysm.rigid.rps[0].dof0 + np.arange(6)
    x[q[3:]] = rng.normal(0.0, 0.4, 3)
    t, dt = 0.7, 0.1

    def reduced(xx, want_K):
        xx = xx.copy()
        ev = sysm.evaluate(xx, xx, hist, dt, t, want_K)
        if want_K:
            R, K, _ = sysm.linearize(ev, xx, t)
            return R, K
        return sysm.reduced_residual(ev.R, xx, t)

    _, K = reduced(x, True)
    K = K.toarray()
    h = 1e-6
    for j in q[3:]:
        e = np.zeros_like(x)
        e[j] = h
        col = (reduced(x + e, False) - reduced(x - e, False)) / (2 * h)
        assert np.abs(col[q[3:]]).max() > 1.0  # the geometric term is exercised
        assert np.allclose(K[q[3:], j], col[q[3:]], rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("pl, msg", [
    (RPPointLoad("nope", "uy", 1.0), r"no attachment point 'nope'"),
    (RPPointLoad("bob", "rz", 1.0), r"must be ux, uy or uz"),
    (RPPointLoad("bob", "uy", float("nan")), r"must be finite"),
    (RPPointLoad("bob", "uy", 1.0, Amplitude(np.array([0.0, 0.5]), np.array([0.0, 1.0]), "short")),
     r"amplitude 'short' covers"),
])
def test_bad_point_loads_are_named(pl, msg):
    with pytest.raises(ModelError, match=msg):
        System(_model([pl]))
