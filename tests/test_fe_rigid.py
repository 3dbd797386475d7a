"""Rigid reference points: rotation kinematics, the reduced tangent vs finite differences,
closed-form moment-rotation, prescribed rigid motion, results output, bad input."""

import numpy as np
import pytest
from scipy.linalg import expm

from msfe.fe import rigid as rg
from msfe.fe import springs as spg
from msfe.fe.mesh import structured_box
from msfe.fe.model import (
    RP_DOFS,
    Block,
    Model,
    ModelError,
    NodalForce,
    Prescribed,
    ReferencePoint,
    RPLoad,
    RPPrescribed,
    Step,
    ramp,
)
from msfe.fe.results import read_results
from msfe.fe.solver import newton_orders, solve
from msfe.fe.system import System
from msfe.verification.cases import v13_springs_rigid as v13

THETAS = [np.array([0.1, -0.2, 0.25]), np.array([1.1, -0.9, 1.7]), np.array([1e-9, 0.0, 2e-9]),
          np.zeros(3), np.array([0.0, 0.0, 1.0])]  # |theta| = 1 is the series/closed-form seam


@pytest.mark.parametrize("th", THETAS)
def test_rotation_matches_matrix_exponential_and_log(th):
    R = rg.rotation(th)
    assert np.abs(R - expm(rg.skew(th))).max() < 1e-14
    assert np.abs(rg.rotation_vector(R) - th).max() < 1e-14


@pytest.mark.parametrize("th", THETAS)
def test_tangent_operator_is_the_spatial_rotation_increment(th):
    # dR R^T = [T dtheta]x, by central differences
    T, R, h = rg.tangent(th), rg.rotation(th), 1e-6
    for j in range(3):
        e = np.eye(3)[j] * h
        W = (rg.rotation(th + e) - rg.rotation(th - e)) / (2 * h) @ R.T
        assert np.abs(W + W.T).max() < 1e-9  # skew
        assert np.abs(np.array([W[2, 1], W[0, 2], W[1, 0]]) - T[:, j]).max() < 1e-9


@pytest.mark.parametrize("th", THETAS)
def test_first_and_second_derivatives_of_the_rigid_map(th):
    rng = np.random.default_rng(3)
    a, f, m = rng.normal(size=(6, 3)), rng.normal(size=(6, 3)), rng.normal(size=3)
    s, h = float(th @ th), 1e-6
    J = rg.vmap_jac(th, a, *rg._pair(s, rg.ROT, 1.0))

    def Ra(t):
        return a @ rg.rotation(t).T

    def grad(t):  # sum_s J_s^T f_s
        return np.einsum("sij,si->j", rg.vmap_jac(t, a, *rg._pair(float(t @ t), rg.ROT, 1.0)), f)

    def TtM(t):
        return rg.tangent(t).T @ m

    E = np.eye(3) * h
    Jfd = np.stack([(Ra(th + E[j]) - Ra(th - E[j])) / (2 * h) for j in range(3)], axis=2)
    assert np.abs(J - Jfd).max() < 1e-8
    # J = -[R a]x T (the rigid-body velocity field)
    assert np.abs(J - np.stack([-rg.skew(v) @ rg.tangent(th) for v in Ra(th)])).max() < 1e-13
    W = np.cross(a, f).sum(axis=0)
    fa = np.einsum("si,sj->ij", f, a)
    H = rg.vmap_hess(th, W, 0.5 * (fa + fa.T) - np.trace(fa) * np.eye(3), *rg._pair(s, rg.ROT, 1.0))
    Hfd = np.stack([(grad(th + E[j]) - grad(th - E[j])) / (2 * h) for j in range(3)], axis=1)
    assert np.abs(H - Hfd).max() < 1e-8
    assert np.abs(H - H.T).max() < 1e-13
    JT = rg.vmap_jac(th, m, *rg._pair(s, rg.TTM, -1.0))[0]
    JTfd = np.stack([(TtM(th + E[j]) - TtM(th - E[j])) / (2 * h) for j in range(3)], axis=1)
    assert np.abs(JT - JTfd).max() < 1e-8


def test_series_and_closed_form_coefficients_agree_at_the_seam():
    for kind in "abg":
        lo, hi = rg.coef(kind, 1.0 - 1e-12), rg.coef(kind, 1.0 + 1e-12)
        assert np.allclose(lo, hi, rtol=1e-10, atol=1e-13), kind


def _mixed_model():
    """u-p cube: bottom tied to a femur-like RP (rx prescribed; ux..uz, ry, rz loaded),
    an attachment point with a spring, a node spring, a Dirichlet top, a nodal force."""
    mesh = structured_box(2, 2, 2, (1.0, 1.0, 1.0))
    rp = ReferencePoint(
        "femur", (0.5, 0.5, -0.2), tie=["zmin"], points={"p1": (2.0, 0.3, -0.5)},
        loads=[RPLoad("ux", 0.1), RPLoad("uy", 0.3), RPLoad("uz", -0.2), RPLoad("ry", 0.4),
               RPLoad("rz", -0.3)],
        prescribed=[RPPrescribed("rx", 0.3)])
    springs = spg.Springs("lig", [
        spg.Spring(spg.RPPoint("femur", "p1"), spg.Fixed((3.0, 0.0, 0.0)), 2.0, 0.05),
        spg.Spring(spg.Node(26), spg.Fixed((1.5, 1.5, 2.0)), 1.5, 0.1)])
    blocks = [Block("b", "all", "neo_hookean", {"E": 1.0, "nu": 0.3},
                    permeability={"law": "constant", "k0": 1e-3})]
    return Model(mesh, blocks, reference_points=[rp], prescribed=[Prescribed("zmax", "uz", 0.05)],
                 nodal_forces=[NodalForce("xmax", "uy", 0.05)], interactions=[springs],
                 steps=[Step("a", 1.0, 1.0)], name="fd")


def _two_body_model():
    """Tibia (bottom, prescribed) and femur (top, mixed) RPs on one u-p cube, a ligament
    between their attachment points and one from a femoral point to a node."""
    mesh = structured_box(2, 2, 2, (1.0, 1.0, 1.0))
    tvals = (0.01, 0.0, 0.0, 0.05, -0.02, 0.0)
    tib = ReferencePoint("tibia", (0.5, 0.5, -0.5), tie=["zmin"], points={"t": (1.2, 0.0, -0.3)},
                         prescribed=[RPPrescribed(d, v) for d, v in zip(RP_DOFS, tvals, strict=True)])
    fem = ReferencePoint("femur", (0.4, 0.6, 1.5), tie=["zmax"],
                         points={"f": (1.3, 0.2, 1.4), "g": (-0.5, 0.5, 1.2)},
                         loads=[RPLoad("ux", 0.1), RPLoad("uy", 0.3), RPLoad("uz", -0.2), RPLoad("ry", 0.4),
                                RPLoad("rz", -0.3)],
                         prescribed=[RPPrescribed("rx", -0.4)])
    springs = spg.Springs("lig", [
        spg.Spring(spg.RPPoint("tibia", "t"), spg.RPPoint("femur", "f"), 2.0, 0.03),
        spg.Spring(spg.RPPoint("femur", "g"), spg.Node(4), 1.0, 0.02, True)])
    blocks = [Block("b", "all", "neo_hookean", {"E": 1.0, "nu": 0.3},
                    permeability={"law": "constant", "k0": 1e-3})]
    return Model(mesh, blocks, reference_points=[tib, fem], interactions=[springs],
                 steps=[Step("a", 1.0, 1.0)], name="two_bodies")


@pytest.mark.parametrize("build", [_mixed_model, _two_body_model])
def test_reduced_tangent_matches_finite_differences_of_the_reduced_residual(build):
    S = System(build())
    x, h = S.initial_state()
    rng = np.random.default_rng(0)
    x[:] = 0.03 * rng.normal(size=len(x))
    r0 = S.rigid.rps[-1].dof0
    x[r0 + 3:r0 + 6] = [0.3, -0.5, 0.7]  # a finite, non-coaxial rotation
    S.prescribe(x, 1.0)
    xn = np.zeros_like(x)
    assert not S.symmetric  # a dead moment makes the tangent unsymmetric

    def reduced(xx):
        xx = xx.copy()
        ev = S.evaluate(xx, xn, h, 0.1, 1.0)
        return S.linearize(ev, xx, 1.0)[:2]

    R0, K = reduced(x)
    K = K.toarray()
    ind = np.setdiff1d(np.nonzero(~S.rigid.is_slave)[0], S.fixed_at(1.0))
    assert np.all(R0[S.rigid.is_slave] == 0) and np.all(K[S.rigid.is_slave][:, S.rigid.is_slave]
                                                        == np.eye(S.rigid.is_slave.sum()))
    eps, err = 1e-6, 0.0
    for j in ind:
        xp, xm = x.copy(), x.copy()
        xp[j] += eps
        xm[j] -= eps
        d = (reduced(xp)[0] - reduced(xm)[0]) / (2 * eps)
        err = max(err, np.abs(d[ind] - K[ind, j]).max())
    assert err < 1e-8 * np.abs(K[np.ix_(ind, ind)]).max(), err


def test_mixed_control_model_solves_with_quadratic_newton(tmp_path):
    m = _mixed_model()
    m.steps = [Step("a", 1.0, 0.25)]
    m.options = v13.TIGHT
    summary = solve(m, str(tmp_path / "mixed.h5"))
    r = read_results(tmp_path / "mixed.h5")
    g = r["rigid"]["femur"]
    n = len(r["time"])
    assert r["time"][-1] == 1.0 and g["theta"].shape == (n, 3) and g["R"].shape == (n, 3, 3)
    assert abs(g["theta"][-1, 0] - 0.3) < 1e-15  # the prescribed component
    # load-controlled DOFs carry no reaction; the prescribed one does
    assert np.all(g["reaction"][:, [0, 1, 2, 4, 5]] == 0) and abs(g["reaction"][-1, 3]) > 1e-3
    assert np.allclose(g["load"][-1], [0.1, 0.3, -0.2, 0.0, 0.4, -0.3])
    orders = _orders(summary.logs)
    assert len(orders) >= 2 and np.median(orders) > 1.8, orders


def _orders(logs, floor=1e-13):
    """Order of the last triple of force residuals above an absolute floor (newton_orders
    measures relative to the first residual, which is ~0 when only the pressure field is
    still evolving)."""
    out = []
    for lg in logs:
        r = np.array([a for a, _ in lg.residuals])
        r = r[r > floor]
        if lg.converged and len(r) >= 3 and r[-1] < r[-2] < r[-3]:
            out.append(np.log(r[-1] / r[-2]) / np.log(r[-2] / r[-3]))
    return np.array(out)


def test_global_balance_of_the_rigid_body(tmp_path):
    """Torsion on springs about a skew axis: spring forces on the body balance the applied
    moment (an independent sum over the spring output, not the solver's residual)."""
    m = v13.torsion_model(v13.torsion_axis(), n_inc=2)
    solve(m, str(tmp_path / "t.h5"))
    r = read_results(tmp_path / "t.h5")
    th = r["rigid"]["body"]["theta"][-1]
    n = v13.torsion_axis()
    assert abs(th @ n - v13.torsion_exact(v13.TORSION["M"])) < 1e-12
    R = r["rigid"]["body"]["R"][-1]
    sp_ = m.interactions[0].springs
    N = r["interactions"]["torsion"]["force"][-1]
    M = np.zeros(3)
    F = np.zeros(3)
    for s, Ni in zip(sp_, N, strict=True):
        P = R @ m.reference_points[0].points[s.b.point]
        d = P - np.asarray(s.a.xyz)
        f = -Ni * d / np.linalg.norm(d)  # force of the spring on the body
        F += f
        M += np.cross(P, f)
    assert np.abs(F).max() < 1e-9
    assert np.abs(M + v13.TORSION["M"] * n).max() < 1e-9 * v13.TORSION["M"]


def test_prescribed_rigid_motion_leaves_a_tied_block_unstrained(tmp_path):
    summary = solve(v13.rigid_motion_model(2, 10), str(tmp_path / "r.h5"))
    r = read_results(tmp_path / "r.h5")
    X = r["mesh"]["nodes"]
    x_ex = v13.RIGID_REF + v13.RIGID_U + (X - v13.RIGID_REF) @ rg.rotation(v13.RIGID_THETA).T
    assert np.abs(X + r["u"][-1] - x_ex).max() < 1e-10
    assert np.abs(r["blocks"]["cube"]["stress"]).max() < 1e-10
    assert np.abs(r["rigid"]["base"]["theta"][-1] - v13.RIGID_THETA).max() < 1e-15
    assert np.median(newton_orders(summary.logs)) > 1.8


def test_resume_restores_reference_point_state(tmp_path):
    """A run resumed from its file with the last increment discarded (as after a kill
    mid-write) ends with the same RP motion as an uninterrupted one."""
    m = v13.chain_model(2)
    solve(m, str(tmp_path / "full.h5"))
    m1 = v13.chain_model(2)
    path = tmp_path / "part.h5"
    solve(m1, str(path))
    import h5py

    with h5py.File(path, "a") as f:  # 3 increments written; slot 0 holds increment 2
        assert f.attrs["n_committed"] == 3
        f.attrs["n_committed"] = 2
    solve(v13.chain_model(2), str(path), resume=True)
    a, b = read_results(tmp_path / "full.h5"), read_results(path)
    assert np.array_equal(a["time"], b["time"])
    assert np.abs(a["rigid"]["bead"]["u"] - b["rigid"]["bead"]["u"]).max() < 1e-14


# ---------------------------------------------------------------- bad input
def _base(**kw):
    mesh = structured_box(1, 1, 2, (1.0, 1.0, 2.0))
    mesh.node_sets["mid"] = np.array([1, 4])
    args = dict(name="rp", position=(0.5, 0.5, 0.0), tie=["zmin"],
                loads=[RPLoad(d) for d in ("ux", "uy", "uz", "rx", "ry", "rz")])
    args.update(kw)
    rps = [ReferencePoint(**args)]
    return mesh, rps


def _system(mesh, rps, prescribed=()):
    return System(Model(mesh, [Block("b", "all", "neo_hookean", {"E": 1.0, "nu": 0.3})],
                        prescribed=list(prescribed), reference_points=rps, steps=[Step("s", 1.0, 1.0)]))


def test_tie_set_sharing_nodes_with_a_dirichlet_set_is_refused():
    mesh, rps = _base()
    with pytest.raises(ModelError, match=r"tie set 'zmin'.*Dirichlet set 'zmin' \(uz\)"):
        _system(mesh, rps, [Prescribed("zmin", "uz")])


def test_dof_with_neither_load_nor_prescription_is_refused():
    mesh, rps = _base(loads=[RPLoad(d) for d in ("ux", "uy", "uz", "rx")])
    with pytest.raises(ModelError, match=r"reference point 'rp': DOF 'ry' has neither a load nor"):
        _system(mesh, rps)


def test_dof_with_load_and_prescription_is_over_constrained():
    mesh, rps = _base(prescribed=[RPPrescribed("rx", 0.1)])
    with pytest.raises(ModelError, match=r"reference point 'rp'.*'rx'.*over-constrained"):
        _system(mesh, rps)


def test_node_tied_to_two_reference_points_is_over_constrained():
    mesh, rps = _base(tie=["zmin", "mid"])
    other = ReferencePoint("tibia", (0, 0, 2.0), tie=["zmax", "mid"],
                           loads=[RPLoad(d) for d in ("ux", "uy", "uz", "rx", "ry", "rz")])
    with pytest.raises(ModelError, match=r"'tibia'.*tie set 'mid'.*reference point 'rp'.*over-constrained"):
        _system(mesh, rps + [other])


def test_loaded_reference_point_with_nothing_attached_is_refused():
    mesh, rps = _base(tie=[])
    with pytest.raises(ModelError, match=r"reference point 'rp'.*nothing is tied or attached"):
        _system(mesh, rps)


def test_unknown_dof_and_unknown_tie_set_are_named():
    mesh, rps = _base(loads=[RPLoad("uq")])
    with pytest.raises(ModelError, match=r"unknown DOF 'uq'"):
        _system(mesh, rps)
    mesh, rps = _base(tie=["femur_bone"])
    with pytest.raises(ModelError, match=r"tie set 'femur_bone'.*unknown node set"):
        _system(mesh, rps)


def test_pore_pressure_may_be_prescribed_on_tied_nodes():
    mesh, rps = _base()
    m = Model(mesh, [Block("b", "all", "neo_hookean", {"E": 1.0, "nu": 0.3},
                           permeability={"law": "constant", "k0": 1e-3})],
              prescribed=[Prescribed("zmin", "p")], reference_points=rps, steps=[Step("s", 1.0, 1.0)])
    S = System(m)
    p_dofs = S.dofmap.p_index[mesh.node_sets["zmin"]]
    assert not S.rigid.is_slave[p_dofs].any()


def test_failure_diagnosis_names_reference_point_dofs():
    from msfe.fe.solver import _dof_names

    S = System(_two_body_model())
    fem = S.rigid.rp("femur")
    g = S.rigid.point("femur", "g")[0]
    names = _dof_names(S, [fem.dof0 + 4, int(g[1]), 5])
    assert names == "reference point femur ry, reference point femur point g, node 1 uz"


def test_force_norm_counts_a_moment_over_the_body_radius():
    # the four tied corners of the base lie sqrt(1/2) mm from the point, the attachment
    # point (2, 0.5, 0) 1.5 mm: RMS radius sqrt((4 / 2 + 2.25) / 5)
    from msfe.fe.solver import _norms

    mesh, rps = _base(points={"a": (2.0, 0.5, 0.0)})
    S = _system(mesh, rps)
    rpd = S.rigid.rp("rp")
    L = np.sqrt((4 * 0.5 + 1.5 ** 2) / 5)
    assert rpd.length == pytest.approx(L, rel=1e-14)
    R = np.zeros(S.n_dof)
    R[rpd.dof0 + 5] = 3.0  # N mm about z
    R[rpd.dof0 + 1] = 4.0 / L  # N along y
    assert _norms(S, R)[0] == pytest.approx(5.0 / L, rel=1e-14)
    mesh, rps = _base(tie=[], points={"a": (0.5, 0.5, 0.0)})  # all at the point: 1 mm
    assert _system(mesh, rps).rigid.rp("rp").length == 1.0


def test_reference_point_amplitude_must_cover_the_analysis():
    from msfe.fe.model import Amplitude

    short = Amplitude([0.0, 0.5], [0.0, 1.0], "flexion")
    mesh, rps = _base(loads=[RPLoad(d) for d in ("ux", "uy", "uz", "ry", "rz")],
                      prescribed=[RPPrescribed("rx", 0.3, short)])
    with pytest.raises(ModelError, match=r"reference point 'rp'.*'flexion' of DOF 'rx' covers t = 0.0..0.5"):
        _system(mesh, rps)


def test_prescription_released_at_a_step_boundary_hands_over_to_the_load(tmp_path):
    """Chain bead: ux held at 0 through step 1 (reaction = spring-force imbalance), then
    released to the axial load of step 2 (the closed-form slack-spring position)."""
    m = v13.chain_model(4)
    bead = m.reference_points[0]
    bead.prescribed.append(RPPrescribed("ux", 0.0, until=1.0))
    solve(m, str(tmp_path / "rel.h5"))
    r = read_results(tmp_path / "rel.h5")
    c = v13.CHAIN
    _, _, uF, (L01, L02) = v13.chain_exact()
    g = r["rigid"]["bead"]
    assert r["time"][0] == 1.0 and g["u"][0, 0] == 0.0
    assert abs(g["reaction"][0, 0] - (c["k1"] * (c["a"] - L01) - c["k2"] * (c["a"] - L02))) < 1e-12
    assert g["load"][0, 0] == 0.0  # the load is inactive while prescribed
    assert np.all(g["reaction"][1:, 0] == 0.0)  # released
    assert abs(g["u"][-1, 0] - uF) < 1e-12 and g["load"][-1, 0] == c["F"]


def test_release_without_a_load_to_take_over_is_refused():
    mesh, rps = _base(loads=[RPLoad(d) for d in ("ux", "uy", "uz", "rx", "ry")],
                      prescribed=[RPPrescribed("rz", 0.0, until=0.5)])
    with pytest.raises(ModelError, match=r"DOF 'rz' is released at t = 0.5 s but has no RPLoad"):
        _system(mesh, rps)


def test_reduced_matrix_pattern_is_the_same_at_every_state():
    """A fixed pattern lets Pardiso reuse its analysis: zero and finite rotations, two
    different states, one pattern."""
    S = System(_two_body_model())
    x, h = S.initial_state()
    pats = []
    for scale in (0.0, 0.02):
        xx = scale * np.random.default_rng(2).normal(size=len(x))
        S.prescribe(xx, 1.0)
        ev = S.evaluate(xx, xx, h, 0.1, 1.0)
        K = S.linearize(ev, xx, 1.0)[1]
        K.sort_indices()
        pats.append((K.indptr.copy(), K.indices.copy()))
    assert np.array_equal(pats[0][0], pats[1][0]) and np.array_equal(pats[0][1], pats[1][1])


def _handover_model(dof, value, load, k=4.0):
    """An RP with one attachment point q = (0, 0, 10) held by two springs to fixed anchors
    (along y from q, and along x from q): `dof` prescribed to `value` until t = 1 s with a
    handover of 1 s into the constant `load`; every other DOF prescribed at zero."""
    mesh = structured_box(1, 1, 1, (1.0, 1.0, 1.0), origin=(50.0, 50.0, 50.0))
    q = (0.0, 0.0, 10.0)
    others = [RPPrescribed(d) for d in ("ux", "uy", "uz", "rx", "ry", "rz") if d != dof]
    rp = ReferencePoint("rp", (0.0, 0.0, 0.0), points={"q": q},
                        loads=[RPLoad(dof, load)],
                        prescribed=others + [RPPrescribed(dof, value, ramp(0.0, 1.0),
                                                          until=1.0, handover=1.0)])
    sp = spg.Springs("s", [spg.Spring(spg.Fixed((0.0, -20.0, 10.0)), spg.RPPoint("rp", "q"), k),
                           spg.Spring(spg.Fixed((-20.0, 0.0, 10.0)), spg.RPPoint("rp", "q"), k)])
    return Model(mesh, [Block("b", "all", "neo_hookean", {"E": 1.0, "nu": 0.3})],
                 prescribed=[Prescribed("all", d) for d in ("ux", "uy", "uz")],
                 reference_points=[rp], interactions=[sp],
                 steps=[Step("hold", 1.0, 0.25), Step("free", 3.0, 0.25, dt_max=0.25)])


@pytest.mark.parametrize("dof,value,load,i", [("uy", 0.5, 1.0, 1), ("rx", 0.02, 30.0, 3)])
def test_release_with_handover_starts_from_the_reaction(tmp_path, dof, value, load, i):
    """E9: after the release the load starts at the load equivalent to the hold's reaction
    (so the body does not move at the release) and reaches the given load after the
    handover, linearly in between."""
    solve(_handover_model(dof, value, load), str(tmp_path / "h.h5"))
    r = read_results(tmp_path / "h.h5")
    t = r["time"]
    g = r["rigid"]["rp"]
    q = g["u"][:, i] if i < 3 else g["theta"][:, i - 3]
    held = np.isclose(t, 1.0)
    react = g["reaction"][held][0][i]
    if i >= 3:  # the spatial moment equivalent to the generalised reaction
        react = g["reaction_moment"][held][0][i - 3]
    after = t > 1.0 + 1e-9
    s = np.clip(t[after] - 1.0, 0.0, 1.0)
    expect = load + (react - load) * (1.0 - s)
    assert np.allclose(g["load"][after][:, i], expect, rtol=0, atol=1e-9 * abs(react))
    # continuous motion through the release: the first free increment moves by what the
    # load changed over it, not by a jump from an unbalanced release
    k_eff = abs(react / value)
    step = abs(q[after][0] - value)
    assert step < 1.5 * abs(expect[0] - react) / k_eff + 1e-9
    assert abs(react) > 0.1 * abs(load)  # a real reaction, far from the final load
    assert not np.isclose(react, load, rtol=0.05)


def test_handover_needs_a_release_time():
    m = _handover_model("uy", 0.5, 1.0)
    rp = m.reference_points[0]
    rp.prescribed[-1] = RPPrescribed("uy", 0.5, ramp(0.0, 1.0), handover=1.0)
    rp.loads = []
    with pytest.raises(ModelError, match="handover = 1.0 needs a release time"):
        System(m)
