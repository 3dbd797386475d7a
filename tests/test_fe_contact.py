"""Contact: tangent vs finite differences, sign conventions, search vs brute force, bad input."""

import h5py
import numpy as np
import pytest

from msfe.fe import contact as C
from msfe.fe.linear import pardiso_available
from msfe.fe.mesh import structured_box
from msfe.fe.model import Block, Model, ModelError, Prescribed, Pressure, SolverOptions, Step
from msfe.fe.system import System
from msfe.verification.contact_models import combine


def _two_blocks(interactions, nb=(3, 3, 1), nt=(2, 2, 1), steps=None, pressures=()):
    """A 1 x 1 x 0.5 bottom block and a smaller 0.6 x 0.6 x 0.5 block centred on it."""
    mesh = combine({"bottom": structured_box(*nb, size=(1.0, 1.0, 0.5)),
                    "top": structured_box(*nt, size=(0.6, 0.6, 0.5), origin=(0.2, 0.2, 0.5))})
    return Model(mesh, [Block("b", "bottom", "linear_elastic", {"E": 10.0, "nu": 0.3}),
                        Block("t", "top", "linear_elastic", {"E": 10.0, "nu": 0.3})],
                 prescribed=[Prescribed("bottom.zmin", "uz")], pressures=list(pressures),
                 steps=steps or [Step("s", 1.0, 1.0)], interactions=interactions,
                 options=SolverOptions(max_iter=30))


def _dense(c, n):
    R = np.zeros(n)
    np.add.at(R, c.R_idx, c.R_val)
    K = np.zeros((n, n))
    if c.K_rows is not None:
        np.add.at(K, (c.K_rows, c.K_cols), c.K_vals)
    return R, K


def _fd_error(c, system, x, K, h=1e-7):
    """Largest |K - K_fd| / |K_fd| over the columns of the contact's DOFs (central
    differences of its residual)."""
    n = len(x)
    dofs = np.unique(c.evaluate(system, x, 1.0, True).R_idx)
    Kfd = np.zeros((n, len(dofs)))
    for j, d in enumerate(dofs):
        e = np.zeros(n)
        e[d] = h
        Kfd[:, j] = (_dense(c.evaluate(system, x + e, 1.0, False), n)[0]
                     - _dense(c.evaluate(system, x - e, 1.0, False), n)[0]) / (2 * h)
    return np.abs(K[:, dofs] - Kfd).max() / np.abs(Kfd).max()


def _state_in_contact(system, rng, shift):
    """Top block slid by `shift` (across master facets) and pressed 0.01..0.04 into the bottom."""
    mesh = system.model.mesh
    x = np.zeros(system.pattern.n)
    u = np.zeros((mesh.n_nodes, 3))
    top = mesh.node_sets["top"]
    u[top, 0] = shift[0] + rng.uniform(-0.03, 0.03, len(top))
    u[top, 1] = shift[1] + rng.uniform(-0.03, 0.03, len(top))
    u[top, 2] = -rng.uniform(0.01, 0.04, len(top))
    bot = mesh.node_sets["bottom"]
    u[bot] += rng.uniform(-0.01, 0.01, (len(bot), 3))
    x[: 3 * mesh.n_nodes] = u.ravel()
    return x


def _away_from_edges(c, system, x, margin=1e-3):
    xc = c._coords(system, x)
    facet, xi, _ = c._search(xc)
    return bool((facet >= 0).all() and (np.abs(xi).max() < 1 - margin))


@pytest.mark.parametrize("kw", [{"integration": "node"}, {"integration": "gauss", "n_gauss": 2}])
@pytest.mark.parametrize("shift", [(0.0, 0.0), (0.17, 0.09), (-0.12, 0.15)])
def test_contact_tangent_matches_finite_differences(kw, shift):
    c = C.Contact("c", slave="top.zmin", master="bottom.zmax", augmented=False, **kw)
    system = System(_two_blocks([c]))
    n = system.pattern.n
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = _state_in_contact(system, rng, shift)
        if _away_from_edges(c, system, x):
            break
    else:
        pytest.fail("no random state away from facet edges")
    c.lam = rng.uniform(0.0, 0.2, len(c.lam))  # augmented state: multipliers too
    R, K = _dense(c.evaluate(system, x, 1.0, True), n)
    assert np.abs(R).max() > 0
    assert _fd_error(c, system, x, K) < 1e-6
    assert np.allclose(K, K.T, atol=1e-12 * np.abs(K).max())  # derives from a potential
    # with the facet blend (C22) and points within its band of a facet edge the tangent
    # is unsymmetric, and still exact
    c.blend = 0.1
    xc = c._coords(system, x)
    in_band = (np.abs(c._search(xc)[1]).max(axis=1) > 1 - c.blend).any()
    Rb, Kb = _dense(c.evaluate(system, x, 1.0, True), n)
    assert _fd_error(c, system, x, Kb) < 1e-6
    assert np.allclose(Kb, Kb.T, atol=1e-9 * np.abs(Kb).max()) != in_band


def test_points_on_the_same_dofs_share_their_entries():
    """_assemble writes the block of a contact point whose DOFs are those of the point
    before (the Gauss points of one slave face on one facet) into that point's entries:
    the dense residual and tangent equal those of the points assembled one at a time, with
    fewer triplets."""
    c = C.Contact("c", slave="top.zmin", master="bottom.zmax", augmented=False,
                  integration="gauss", n_gauss=2, blend=0.1)
    system = System(_two_blocks([c]))
    n = system.pattern.n
    x = _state_in_contact(system, np.random.default_rng(8), (0.17, 0.09))
    c.lam = np.random.default_rng(9).uniform(0.0, 0.2, len(c.lam))
    R, K = _dense(c.evaluate(system, x, 1.0, True), n)
    xc = c._coords(system, x)
    xs, nrm = c._points(xc)
    facet, xi, _ = c._search(xc)
    lam = c._lam_points()
    Rs, Ks, m = np.zeros(n), np.zeros((n, n)), 0
    for a in range(len(xs)):
        k = slice(a, a + 1)
        ri, rv, rows, cols, vals, _ = C._assemble(
            xs[k], nrm[k], xc, c.pn[k], c.pw[k], c.fm, c._neighbours(), facet[k], xi[k],
            c.parea[k], c.peps[k], lam[k], True, c._g_touch, c._w, c.radius, c.blend,
            c.tol_outside)
        np.add.at(Rs, ri, rv)
        np.add.at(Ks, (rows, cols), vals)
        m += len(rows)
    assert np.abs(R).max() > 0
    assert np.abs(R - Rs).max() <= 1e-14 * np.abs(R).max()
    assert np.abs(K - Ks).max() <= 1e-14 * np.abs(K).max()
    assert len(c.evaluate(system, x, 1.0, True).K_rows) < 0.8 * m  # here 7920 of 11376


def test_point_kernel_hessian_matches_finite_differences():
    """d2g/dq2 of the closest-point gap, curved (twisted) facet, slave point on a face."""
    rng = np.random.default_rng(0)
    P0 = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    P = P0 + rng.uniform(-0.15, 0.15, (4, 3))
    S = P0 + [0.1, 0.2, -0.08] + rng.uniform(-0.05, 0.05, (4, 3))  # slave face below
    ws = 0.25 * (1 + 0.3 * C._SV) * (1 - 0.2 * C._TV)

    def f(q):
        Sq, Pq = q[:12].reshape(4, 3), q[12:].reshape(4, 3)
        xs = ws @ Sq
        s, t, ok = C._project(Pq, xs)
        assert ok
        Re, Ke = np.zeros(24), np.zeros((24, 24))
        g = C._point_block(xs, ws, Pq, s, t, Re, Ke, True, 1.0, 0.0, np.empty((9, 24)))
        return g, Re, Ke

    q = np.concatenate([S.ravel(), P.ravel()])
    g, G, H = f(q)
    assert g < 0
    h = 1e-6
    E = np.eye(24) * h
    Gfd = np.array([(f(q + e)[0] - f(q - e)[0]) / (2 * h) for e in E])
    Hfd = np.array([(f(q + e)[1] - f(q - e)[1]) / (2 * h) for e in E]).T
    assert np.abs(Gfd - G).max() < 1e-8
    assert np.abs(Hfd - H).max() < 1e-7 * np.abs(H).max()


def test_gap_and_pressure_sign_conventions():
    c = C.Contact("c", slave="top.zmin", master="bottom.zmax", augmented=False, penalty_value=50.0)
    system = System(_two_blocks([c]))
    mesh = system.model.mesh
    x = np.zeros(system.pattern.n)
    top = mesh.node_sets["top"]
    x[3 * top + 2] = 0.02  # lifted: open
    g, p = c.point_pressures(system, x, 1.0)
    assert np.allclose(g, 0.02) and np.all(p == 0)
    assert len(c.evaluate(system, x, 1.0, True).R_idx) == 0  # no force for open gaps
    x[3 * top + 2] = -0.01  # pressed in by 0.01 mm
    g, p = c.point_pressures(system, x, 1.0)
    assert np.allclose(g, -0.01) and np.allclose(p, 50.0 * 0.01)
    R, _ = _dense(c.evaluate(system, x, 1.0, False), system.pattern.n)
    slave = c.slave_nodes
    # R = f_int - f_ext: the contact pushes the slave up (+z, master normal), i.e. R_z < 0
    assert np.allclose(R[3 * slave + 2], -0.5 * c.area)
    assert np.isclose(R.sum(), 0.0, atol=1e-12)  # action = reaction
    out = c.output(system, x)
    assert np.allclose(out["force"], [0, 0, 0.5 * 0.36])  # 0.5 MPa on the 0.36 mm^2 slave
    assert np.isclose(out["area"][0], 0.36)


def _brute(xs, nrm, xc, fm, radius, tol_out):
    """Every facet tried for every point, same eligibility and preference as _search."""
    out = []
    for a in range(len(xs)):
        best = (np.inf, np.inf, -1, np.inf)  # (category, key, facet, gap)
        for f in range(len(fm)):
            P = xc[fm[f]]
            s, t, ok = C._project(P, xs[a])
            if not ok:
                continue
            g, n = C._gap(P, xs[a], s, t)
            if abs(g) > radius or n @ nrm[a] >= 0:
                continue
            exc = max(abs(s), abs(t)) - 1
            if exc <= 1e-9:
                cand = (0, abs(g), f, g)
            elif exc <= tol_out:
                cand = (1, exc, f, g)
            else:
                continue
            best = min(best, cand)
        out.append(best)
    return out


def test_search_matches_brute_force():
    rng = np.random.default_rng(7)
    m = structured_box(12, 9, 1, size=(3.0, 2.0, 0.5))
    X = m.nodes.copy()
    X[:, 2] += 0.15 * np.sin(1.3 * X[:, 0]) * np.cos(1.7 * X[:, 1]) * (X[:, 2] > 0.25)
    X[:, :2] += rng.uniform(-0.03, 0.03, (len(X), 2))
    fm = np.ascontiguousarray(m.elements[m.surfaces["zmax"][:, 0][:, None],
                                         C_faces(m.surfaces["zmax"][:, 1])])
    xs = np.column_stack([rng.uniform(-0.2, 3.2, 400), rng.uniform(-0.2, 2.2, 400),
                          0.5 + rng.uniform(-0.35, 0.35, 400)])
    nrm = np.tile([0.0, 0.0, -1.0], (400, 1))
    radius, tol_out = 0.2, 0.05
    facet, xi, gap = C._search(xs, nrm, X, fm, radius, tol_out)
    ref = _brute(xs, nrm, X, fm, radius, tol_out)
    found = np.array([r[2] for r in ref])
    assert 50 < (found >= 0).sum() < 400  # the test samples hits and misses
    assert np.array_equal(facet >= 0, found >= 0)
    ok = found >= 0
    assert np.allclose(gap[ok], [r[3] for r, k in zip(ref, ok, strict=True) if k], atol=1e-12)
    # the last search's facets tried first (a warm start with box-distance pruning) change
    # nothing: from the answer itself, from a wrong facet everywhere and from none
    for prev in (facet, (facet + 5) % len(fm), np.full(len(xs), -1)):
        f2, xi2, g2 = C._search(xs, nrm, X, fm, radius, tol_out, prev)
        assert np.array_equal(f2, facet)
        assert np.allclose(xi2, xi, atol=1e-12) and np.array_equal(np.isinf(g2), np.isinf(gap))
        assert np.allclose(g2[ok], gap[ok], atol=1e-12)


def C_faces(local):
    from msfe.fe import hex8

    return hex8.FACES[local]


def test_penalty_and_augmented_lagrangian_on_rigid_plane(tmp_path):
    """Block on a rigid flat under uniform pressure: exact uniform contact pressure;
    penetration P / eps in pure penalty, driven to ~0 by the augmented-Lagrangian updates."""
    from msfe.fe.results import read_results
    from msfe.fe.solver import solve

    for aug in (False, True):
        mesh = structured_box(3, 2, 2, size=(1.0, 1.0, 0.5))
        plane = C.RigidPlane((0, 0, 0), (0, 0, 1))
        c = C.Contact("flat", slave="zmin", master=plane, augmented=aug, al_tol=1e-6)
        model = Model(mesh, [Block("b", "all", "linear_elastic", {"E": 10.0, "nu": 0.3})],
                      prescribed=[Prescribed("xmin", "ux"), Prescribed("ymin", "uy")],
                      pressures=[Pressure("zmax", 0.8, follower=False)],
                      steps=[Step("s", 1.0, 1.0)], options=SolverOptions(max_iter=40),
                      interactions=[c])
        system = System(model)
        solve(model, str(tmp_path / f"r{aug}.h5"), system=system)
        x = read_results(tmp_path / f"r{aug}.h5")["u"][-1].ravel()
        g, p = c.point_pressures(system, x, 1.0)
        assert np.allclose(p, 0.8, rtol=1e-6)
        if aug:
            assert np.abs(g).max() < 1e-5 * 0.8 / c.peps.min()
        else:
            assert np.allclose(g, -0.8 / c.peps, rtol=1e-6)


def test_tied_contact_tangent_and_zero_force_at_rest():
    c = C.Contact("tie", slave="top.zmin", master="bottom.zmax", tied=True)
    system = System(_two_blocks([c]))
    n = system.pattern.n
    x = np.zeros(n)
    R, _ = _dense(c.evaluate(system, x, 1.0, True), n)
    assert np.abs(R).max() < 1e-12
    rng = np.random.default_rng(2)
    x[: 3 * system.model.mesh.n_nodes] = rng.uniform(-0.02, 0.02, 3 * system.model.mesh.n_nodes)
    R, K = _dense(c.evaluate(system, x, 1.0, True), n)
    e = rng.standard_normal(n) * 1e-6
    R2, _ = _dense(c.evaluate(system, x + e, 1.0, False), n)
    assert np.allclose(R2 - R, K @ e, atol=1e-12 * np.abs(R).max() + 1e-14)  # linear in x


def test_restart_state_round_trip():
    c = C.Contact("c", slave="top.zmin", master="bottom.zmax")
    System(_two_blocks([c]))
    c.lam[:] = np.arange(len(c.lam))
    st = c.get_state()
    c.lam[:] = 0
    c.set_state(st)
    assert np.array_equal(c.lam, np.arange(len(c.lam)))


# ---------------------------------------------------------------- bad input

def test_same_surface_refused():
    with pytest.raises(ModelError, match="same surface 'top.zmin'"):
        System(_two_blocks([C.Contact("c", slave="top.zmin", master="top.zmin")]))


def test_unknown_surface_refused():
    with pytest.raises(ModelError, match="unknown surface 'top.bottom'"):
        System(_two_blocks([C.Contact("c", slave="top.bottom", master="bottom.zmax")]))


def test_shared_nodes_refused():
    m = structured_box(2, 2, 2)
    m.surfaces["lower_top"] = m.surfaces["zmax"]
    with pytest.raises(ModelError, match="share .* node"):
        System(Model(m, [Block("b", "all", "linear_elastic", {"E": 1.0, "nu": 0.3})],
                     steps=[Step("s", 1.0, 1.0)],
                     interactions=[C.Contact("c", slave="zmax", master="xmax")]))


def test_inconsistent_normals_within_a_surface_refused():
    m = structured_box(2, 1, 2)  # elements: (i, k) -> id = 2 i + k
    # top face of the lower element at i = 0 (+z) next to the bottom face of the upper
    # element at i = 1 (-z): one plane, opposite normals
    m.surfaces["mixed"] = np.array([[0, 1], [3, 0]])
    top = structured_box(2, 1, 1, origin=(0, 0, 1.2))
    mesh = combine({"a": m, "b": top})
    model = Model(mesh, [Block("b", "a", "linear_elastic", {"E": 1.0, "nu": 0.3}),
                         Block("t", "b", "linear_elastic", {"E": 1.0, "nu": 0.3})],
                  steps=[Step("s", 1.0, 1.0)],
                  interactions=[C.Contact("c", slave="a.mixed", master="b.zmin")])
    with pytest.raises(ModelError, match="a.mixed.*inconsistent normals"):
        System(model)


def test_surfaces_facing_the_same_way_refused():
    c = C.Contact("c", slave="top.zmax", master="bottom.zmax", search_radius=1.0)
    with pytest.raises(ModelError, match="point the same way"):
        System(_two_blocks([c]))


def test_bad_parameters_refused():
    with pytest.raises(ModelError, match="RigidPlane normal"):
        System(_two_blocks([C.Contact("c", slave="top.zmax", master=C.RigidPlane((0, 0, 0), (0, 0, 0)))]))
    with pytest.raises(ModelError, match="integration"):
        System(_two_blocks([C.Contact("c", slave="top.zmin", master="bottom.zmax", integration="mortar")]))
    with pytest.raises(ModelError, match="penalty_value"):
        System(_two_blocks([C.Contact("c", slave="top.zmin", master="bottom.zmax", penalty_value=-1.0)]))


# ---------------------------------------------------------------- solver-level behaviour

def _stack(parts, gaps):
    """Blocks stacked along z (each 1 x 1 x 0.5, meshes n x n x 1) with the given gaps."""
    meshes, z = {}, 0.0
    for (name, n), gap in zip(parts, [0.0, *gaps], strict=True):
        z += gap
        meshes[name] = structured_box(n, n, 1, size=(1.0, 1.0, 0.5), origin=(0.0, 0.0, z))
        z += 0.5
    return combine(meshes)


def test_first_contact_from_a_gap_in_one_increment(tmp_path):
    """Top face pushed down 0.05 mm across a 0.02 mm gap in one increment, no tuning:
    uniaxial stress sigma = E * 0.03 / 1.0 in both blocks (equal meshes, exact)."""
    from msfe.fe.results import read_results
    from msfe.fe.solver import solve

    mesh = _stack([("bottom", 3), ("top", 3)], [0.02])
    c = C.Contact("c", slave="top.zmin", master="bottom.zmax")
    bc = [Prescribed("bottom.zmin", "uz"), Prescribed("top.zmax", "uz", -0.05)]
    bc += [Prescribed(f"{b}.{s}", d) for b in ("bottom", "top") for s, d in (("xmin", "ux"), ("ymin", "uy"))]
    model = Model(mesh, [Block("b", "bottom", "linear_elastic", {"E": 10.0, "nu": 0.3}),
                         Block("t", "top", "linear_elastic", {"E": 10.0, "nu": 0.3})],
                  prescribed=bc, steps=[Step("close", 1.0, 1.0)], interactions=[c])
    s = solve(model, str(tmp_path / "gap.h5"))
    assert s.cutbacks == 0 and s.increments == 1
    r = read_results(tmp_path / "gap.h5")
    p = r["interactions"]["c"]["pressure"][-1]
    # the multipliers carry the force; the remaining penetration is below 1 % of it
    assert np.allclose(p, 10.0 * 0.03, rtol=0.01)
    assert np.abs(r["interactions"]["c"]["gap"][-1]).max() < 0.01 * 0.03


def test_several_pairs_in_one_model(tmp_path):
    """Three stacked blocks, two contact pairs (one with non-matching meshes), on a rigid
    flat (a third pair): uniform pressure through every pair."""
    from msfe.fe.results import read_results
    from msfe.fe.solver import solve

    mesh = _stack([("a", 2), ("b", 3), ("c", 4)], [0.0, 0.0])
    pairs = [C.Contact("flat", slave="a.zmin", master=C.RigidPlane((0, 0, 0), (0, 0, 1))),
             C.Contact("ab", slave="b.zmin", master="a.zmax", integration="gauss", n_gauss=4),
             C.Contact("bc", slave="c.zmin", master="b.zmax", integration="gauss", n_gauss=4)]
    bc = [Prescribed(f"{b}.{s}", d) for b in "abc" for s, d in (("xmin", "ux"), ("ymin", "uy"))]
    model = Model(mesh, [Block(b, b, "linear_elastic", {"E": 10.0, "nu": 0.3}) for b in "abc"],
                  prescribed=bc, pressures=[Pressure("c.zmax", 0.2, follower=False)],
                  steps=[Step("s", 1.0, 1.0)], interactions=pairs,
                  options=SolverOptions(max_iter=40))
    solve(model, str(tmp_path / "pairs.h5"))
    r = read_results(tmp_path / "pairs.h5")
    for name in ("flat", "ab", "bc"):
        out = r["interactions"][name]
        # 2 %: the patch-test accuracy of 4 x 4 Gauss points is V11's business (1 % there);
        # here the middle block takes non-matching loads on both faces (measured 1.1 %)
        assert np.abs(out["pressure"][-1] / 0.2 - 1).max() < 0.02, name
        if name != "flat":  # the master's side of the same contact (C23)
            assert np.abs(out["master_pressure"][-1] / 0.2 - 1).max() < 0.02, name
        assert np.isclose(out["force"][-1][2], 0.2, rtol=1e-6), name
        assert np.isclose(out["area"][-1][0], 1.0), name


@pytest.mark.parametrize("nb,nt,tol", [(2, 2, 1e-6), (2, 5, 5e-3)])
def test_tie_carries_tension_after_augmentation(tmp_path, nb, nt, tol):
    """Two blocks tied and pulled apart by 0.01 mm over 1 mm: uniaxial stress E * 0.01.

    The tie's AL updates remove the penalty compliance: exact on matching meshes. On
    non-matching ones the master receives the slave forces at the slave nodes only (as in
    node-to-surface contact), so the slave should be the finer side: 0.1 % measured with
    a 5 x 5 slave on a 2 x 2 master (0.5 % allowed)."""
    from msfe.fe.results import read_results
    from msfe.fe.solver import solve

    mesh = _stack([("bottom", nb), ("top", nt)], [0.0])
    c = C.Contact("tie", slave="top.zmin", master="bottom.zmax", tied=True, al_tol=1e-6)
    bc = [Prescribed("bottom.zmin", "uz"), Prescribed("top.zmax", "uz", 0.01)]
    bc += [Prescribed(f"{b}.{s}", d) for b in ("bottom", "top") for s, d in (("xmin", "ux"), ("ymin", "uy"))]
    model = Model(mesh, [Block("b", "bottom", "linear_elastic", {"E": 10.0, "nu": 0.0}),
                         Block("t", "top", "linear_elastic", {"E": 10.0, "nu": 0.0})],
                  prescribed=bc, steps=[Step("pull", 1.0, 1.0)], interactions=[c],
                  options=SolverOptions(max_iter=40))
    solve(model, str(tmp_path / "tie.h5"))
    r = read_results(tmp_path / "tie.h5")
    F = r["reaction"][-1][mesh.node_sets["top.zmax"], 2].sum()
    assert abs(F / (10.0 * 0.01 * 1.0) - 1) < tol
    assert np.isclose(-r["interactions"]["tie"]["force"][-1][2], F, rtol=1e-5)


def test_area_threshold_and_pressure_rows_untouched():
    """Contact area counts slave area with p > 0.01 MPa only; a u-p model's pressure rows
    get nothing from contact (impermeable surfaces)."""
    mesh = combine({"bottom": structured_box(3, 3, 1, size=(1.0, 1.0, 0.5)),
                    "top": structured_box(2, 2, 1, size=(0.6, 0.6, 0.5), origin=(0.2, 0.2, 0.5))})
    c = C.Contact("c", slave="top.zmin", master="bottom.zmax", penalty_value=1.0)
    model = Model(mesh, [Block("b", "bottom", "linear_elastic", {"E": 10.0, "nu": 0.3},
                               permeability={"law": "constant", "k0": 1e-3}),
                         Block("t", "top", "linear_elastic", {"E": 10.0, "nu": 0.3},
                               permeability={"law": "constant", "k0": 1e-3})],
                  prescribed=[Prescribed("bottom.zmin", "uz")], steps=[Step("s", 1.0, 1.0)],
                  interactions=[c])
    system = System(model)
    x = np.zeros(system.n_dof)
    top = mesh.node_sets["top"]
    x[3 * top + 2] = -0.005  # p = 0.005 MPa: in contact, below the area threshold
    out = c.output(system, x)
    assert np.allclose(out["pressure"], 0.005) and out["area"][0] == 0.0
    x[3 * top + 2] = -0.02
    out = c.output(system, x)
    assert np.allclose(out["pressure"], 0.02) and np.isclose(out["area"][0], 0.36)
    # the master's nodal pressures carry the slave's force (0.02 MPa on 0.36 mm^2): the
    # 0.6 x 0.6 footprint covers the middle facet and part of each outer one, so the four
    # inner master nodes take more than the corners
    pm = out["master_pressure"]
    assert np.isclose(pm @ c.master_area, 0.02 * 0.36, rtol=1e-12) and np.all(pm > 0)
    xm = mesh.nodes[c.master_nodes]
    inner = (np.abs(xm[:, :2] - 0.5) < 0.2).all(axis=1)
    corner = (np.abs(xm[:, :2] - 0.5) > 0.49).all(axis=1)
    assert inner.sum() == 4 and corner.sum() == 4 and pm[inner].min() > 2 * pm[corner].max()
    con = c.evaluate(system, x, 1.0, True)
    nu = 3 * mesh.n_nodes
    assert len(con.R_idx) and con.R_idx.max() < nu and con.K_rows.max() < nu and con.K_cols.max() < nu


# the top block's slave faces are 0.3 wide: its 2x2 Gauss points sit 0.0634 inside its edge
@pytest.mark.parametrize("kw,shift", [({"integration": "node"}, 0.204),
                                      ({"integration": "gauss", "n_gauss": 2}, 0.2674)])
def test_tangent_at_the_master_rim_includes_the_fade(kw, shift):
    """Slave points pressed in just beyond the master's rim (0 < exc < tol_outside) carry
    the faded force phi(exc) p A (C20); the tangent must carry d phi / dq (unsymmetric)."""
    c = C.Contact("c", slave="top.zmin", master="bottom.zmax", augmented=False, **kw)
    system = System(_two_blocks([c]))
    assert not c.symmetric and not system.symmetric
    n = system.pattern.n
    mesh = system.model.mesh
    rng = np.random.default_rng(5)
    top = mesh.node_sets["top"]
    # the top block's outer contact points at x = 1 + 0.004 +- 0.001: beyond the bottom's
    # rim (x = 1) by exc = 0.004 / (1/6) = 0.024 of a facet half-width, inside tol_outside
    u = np.zeros((mesh.n_nodes, 3))
    u[top, 0] = shift + rng.uniform(-0.001, 0.001, len(top))
    u[top, 1] = rng.uniform(-0.01, 0.01, len(top))
    u[top, 2] = -rng.uniform(0.01, 0.03, len(top))
    x = np.zeros(n)
    x[: 3 * mesh.n_nodes] = u.ravel()
    xc = c._coords(system, x)
    facet, xi, g = c._search(xc)
    exc = np.abs(xi).max(axis=1) - 1.0
    assert ((facet >= 0) & (exc > 0) & (exc < c.tol_outside) & (g < 0)).sum() >= 2
    R, K = _dense(c.evaluate(system, x, 1.0, True), n)
    assert _fd_error(c, system, x, K) < 1e-6
    assert not np.allclose(K, K.T, atol=1e-6 * np.abs(K).max())  # the fade term is unsymmetric


def test_projection_onto_a_warped_facet_is_found_from_the_centre():
    """A lateral-meniscus facet of the paper-sized knee (warped) and a tibial contact point
    0.079 mm from it: the Hessian of the squared distance is indefinite at the facet centre
    (curvature term d . x_st), and full Newton steps wandered for 25 iterations without
    converging, so the search rejected the facet, and accepted it 1e-6 of a Newton step
    later (a 13 N jump in the residual). With Gauss-Newton steps where the Hessian is
    indefinite the projection converges to the closest point of a brute-force
    minimisation over the bilinear patch."""
    from scipy.optimize import minimize

    from msfe.fe.contact import _facet_at, _project

    P = np.array([[0.19460477603974624, -0.7342321795614914, 1.0480401485320558],
                  [0.19282897000931598, 0.14449643132605772, 0.2986568419423624],
                  [-0.19559524087090807, 0.14427493574461892, -0.1427726026996189],
                  [0.19198586215834723, 0.18148159750999682, -0.15181786459875235]])
    x = np.zeros(3)
    f = _facet_at(P, 0.0, 0.0)  # position, x_s, x_t, x_st at the centre
    d = x - f[0]
    H = np.array([[f[1] @ f[1], f[1] @ f[2] - d @ f[3]], [f[1] @ f[2] - d @ f[3], f[2] @ f[2]]])
    assert np.linalg.det(H) < 0  # indefinite: the case the Gauss-Newton steps are for
    s, t, ok = _project(P, x)
    assert ok

    def dist2(q):
        return float(np.sum((_facet_at(P, q[0], q[1])[0] - x) ** 2))

    best = min((minimize(dist2, q0, method="Nelder-Mead",
                         options={"xatol": 1e-12, "fatol": 1e-16, "maxiter": 4000})
                for q0 in [(a, b) for a in (-0.5, 0.0, 0.5) for b in (-0.5, 0.0, 0.5)]),
               key=lambda r: r.fun)
    assert np.allclose([s, t], best.x, atol=1e-6)
    assert abs(np.sqrt(dist2((s, t))) - 0.0790) < 5e-4


def _convex_master(blend):
    """_two_blocks with the bottom's top surface bent into a dome (z -= r^2 / 2 at the top,
    r from the centre): neighbouring master facets meet at kinks of 5-10 deg."""
    c = C.Contact("c", slave="top.zmin", master="bottom.zmax", augmented=False, blend=blend)
    m = _two_blocks([c])
    X = m.mesh.nodes
    bot = m.mesh.node_sets["bottom"]
    X[bot, 2] -= 0.5 * ((X[bot, 0] - 0.5) ** 2 + (X[bot, 1] - 0.5) ** 2) * (X[bot, 2] / 0.5)
    return c, System(m)


def _slid(system, sx, sy, dz):
    mesh = system.model.mesh
    u = np.zeros((mesh.n_nodes, 3))
    top = mesh.node_sets["top"]
    u[top, 0], u[top, 1], u[top, 2] = sx, sy, dz
    x = np.zeros(system.pattern.n)
    x[: 3 * mesh.n_nodes] = u.ravel()
    return x


def test_facet_blend_makes_the_residual_continuous_across_master_edges():
    """A slave sliding over a kinked master (theory C22): without the blend each Gauss
    point switches facet at an edge and its force turns at once, so the largest change of
    the residual between path samples stays ~5e-3 however fine the sampling; with it the
    largest change halves when the sampling step halves (the residual is continuous)."""
    def largest_step(blend, n):
        c, system = _convex_master(blend)
        R = np.array([_dense(c.evaluate(system, _slid(system, s, 0.37 * s, -0.03), 1.0, False),
                             system.pattern.n)[0] for s in np.linspace(-0.1, 0.1, n)])
        return np.abs(np.diff(R, axis=0)).max()

    j200, j400 = largest_step(0.0, 200), largest_step(0.0, 400)
    b200, b400 = largest_step(0.1, 200), largest_step(0.1, 400)
    assert j400 > 0.9 * j200 > 0  # a jump: does not shrink with the step
    assert b400 == pytest.approx(0.5 * b200, rel=0.1)  # continuous: shrinks with it
    assert b400 < 0.3 * j400


@pytest.mark.parametrize("shift", [0.13, 0.0703])  # Gauss points near edges; near a vertex
def test_blended_contact_tangent_matches_finite_differences(shift):
    c, system = _convex_master(0.1)
    rng = np.random.default_rng(1)
    x = _slid(system, shift, shift + 0.001, 0.0)
    top = system.model.mesh.node_sets["top"]
    x[3 * top + 2] = -0.03 + rng.uniform(-0.01, 0.01, len(top))
    c.lam = rng.uniform(0.0, 0.2, len(c.lam))
    xi = c._search(c._coords(system, x))[1]
    assert (np.abs(xi).max(axis=1) > 1 - c.blend).sum() >= 2
    if shift < 0.1:
        assert (np.abs(xi).min(axis=1) > 1 - c.blend).any()  # blended over 3-4 facets
    R, K = _dense(c.evaluate(system, x, 1.0, True), system.pattern.n)
    assert _fd_error(c, system, x, K) < 1e-6


def test_blend_outside_its_range_is_refused():
    for b in (0.01, 1.0, -0.1):
        c = C.Contact("c", slave="top.zmin", master="bottom.zmax", blend=b)
        with pytest.raises(ModelError, match="blend must be 0"):
            System(_two_blocks([c]))


def block_on_rigid_flat(**options):
    """A neo-Hookean block pressed onto a rigid flat by a dead pressure, augmented-Lagrangian
    contact to al_tol 1e-7 (finite strain, so each Newton solve takes several iterations);
    options: SolverOptions fields beyond the tight tolerances. Returns (model, contact)."""
    mesh = structured_box(2, 2, 2, size=(1.0, 1.0, 0.5))
    c = C.Contact("flat", slave="zmin", master=C.RigidPlane((0, 0, 0), (0, 0, 1)),
                  augmented=True, al_tol=1e-7, penalty=1.0)
    model = Model(mesh, [Block("b", "all", "neo_hookean", {"E": 1.0, "nu": 0.3})],
                  prescribed=[Prescribed("xmin", "ux"), Prescribed("ymin", "uy")],
                  pressures=[Pressure("zmax", 0.3, follower=False)],
                  steps=[Step("s", 1.0, 0.5)],
                  options=SolverOptions(rtol=1e-11, etol=None, dtol=None, max_iter=30, **options),
                  interactions=[c])
    return model, c


def test_early_multiplier_updates_reach_the_same_state_in_fewer_solves(tmp_path):
    """SolverOptions.augment_at: the augmented-Lagrangian updates start once the residual
    is below augment_at x the tolerance instead of at it. A neo-Hookean block pressed onto
    a rigid flat (finite strain, so each Newton solve takes several iterations) ends at
    the same state, multipliers converged to al_tol and the residual at the tolerance,
    in fewer Newton solves."""
    from dataclasses import replace

    from msfe.fe.results import read_results
    from msfe.fe.solver import solve

    runs = {}
    for at in (1.0, 1e4):
        model, c = block_on_rigid_flat(augment_at=at)
        system = System(model)
        s = solve(model, str(tmp_path / f"r{at}.h5"), system=system)
        x = read_results(tmp_path / f"r{at}.h5")["u"][-1].ravel()
        g, p = c.point_pressures(system, x, 1.0)
        runs[at] = (s, x, p, c)
        assert s.cutbacks == 0
        for lg in s.logs:
            assert lg.residuals[-1][0] <= lg.tol[0]
        assert c.augment_log[-1][0] <= 1e-7  # the accepted multipliers needed no update
    (s1, x1, p1, _), (s2, x2, p2, _) = runs[1.0], runs[1e4]
    assert p1.max() > 0.25 and np.abs(p2 - p1).max() < 1e-6 * p1.max()
    assert np.abs(x2 - x1).max() < 1e-7
    assert s2.iterations < s1.iterations
    bad = replace(model, options=replace(model.options, augment_at=0.5))
    with pytest.raises(ModelError, match="augment_at must be >= 1"):
        solve(bad, str(tmp_path / "bad.h5"))


def test_modified_newton_step_after_a_multiplier_update(tmp_path, monkeypatch):
    """SolverOptions.reuse_after_update: the first step after a multiplier update reuses
    the last factorisation (the multipliers barely change the tangent). The block on the
    rigid flat ends at the same converged state with fewer factorisations."""
    from msfe.fe import linear
    from msfe.fe.results import read_results
    from msfe.fe.solver import solve

    calls = {"solve": 0, "resolve": 0}
    orig_solve, orig_resolve = linear.LinearSolver.solve, linear.LinearSolver.resolve

    def spy_solve(self, K, b, *rest):
        calls["solve"] += 1
        return orig_solve(self, K, b, *rest)

    def spy_resolve(self, b, *rest):
        calls["resolve"] += 1
        return orig_resolve(self, b, *rest)

    monkeypatch.setattr(linear.LinearSolver, "solve", spy_solve)
    monkeypatch.setattr(linear.LinearSolver, "resolve", spy_resolve)
    runs = {}
    for reuse in (False, True):
        model, c = block_on_rigid_flat(linear_solver="pardiso", reuse_after_update=reuse)
        calls.update(solve=0, resolve=0)
        s = solve(model, str(tmp_path / f"r{reuse}.h5"))
        runs[reuse] = (s, read_results(tmp_path / f"r{reuse}.h5")["u"][-1].ravel(), dict(calls))
        assert s.cutbacks == 0
        for lg in s.logs:
            assert lg.residuals[-1][0] <= lg.tol[0]
        assert c.augment_log[-1][0] <= 1e-7
    (_, x0, n0), (s1, x1, n1) = runs[False], runs[True]
    assert np.abs(x1 - x0).max() < 1e-7
    assert n0["resolve"] == 0 and n1["resolve"] > 0
    assert n1["solve"] < n0["solve"]  # fewer factorisations
    assert s1.iterations == n1["solve"] + n1["resolve"]  # each reuse counts as an iteration


def test_lagged_multiplier_updates(tmp_path):
    """SolverOptions.lagged_augment: each increment converges with the multipliers it
    starts with (one Newton solve) and they are updated once after it, so the penetration
    lags by an increment. The block pressed onto the rigid flat: every written contact force
    balances the applied load (the written pressures are the ones in equilibrium with x);
    while the load is held, the lagged updates are Uzawa iterations and converge to the
    state of the multipliers converged within each increment; a resume from any written
    increment ends at the same state."""
    from dataclasses import replace

    from msfe.fe.model import Amplitude
    from msfe.fe.results import read_results
    from msfe.fe.solver import solve

    def model_with(**options):
        # the top pressed down 0.05 mm over t = 0..1 s, then held: the contact pressure
        # depends on the penetration (with a dead pressure load it would not)
        model, c = block_on_rigid_flat(**options)
        ramp = Amplitude([0.0, 1.0, 3.0], [0.0, 1.0, 1.0])
        model = replace(model, pressures=[],
                        prescribed=model.prescribed + [Prescribed("zmax", "uz", -0.05, ramp)],
                        steps=[Step("load", 1.0, 0.25), Step("hold", 3.0, 0.2)])
        return model, c

    ref, c_ref = model_with()
    s_ref = solve(ref, str(tmp_path / "ref.h5"))
    x_ref = read_results(tmp_path / "ref.h5")["u"][-1].ravel()
    lag, c_lag = model_with(lagged_augment=True)
    s_lag = solve(lag, str(tmp_path / "lag.h5"))
    r = read_results(tmp_path / "lag.h5")
    assert s_lag.cutbacks == 0 and s_lag.iterations < s_ref.iterations
    assert c_lag.n_augment == 1  # one update after the last increment, none within
    with h5py.File(tmp_path / "lag.h5", "r") as f:
        fz = f["interactions/flat/force"][:, 2]
    top = np.abs(r["reaction"][:, :, 2].sum(axis=1))  # the force the top is pressed with
    assert fz.min() > 0.01 and np.abs(fz - top).max() < 1e-9
    # the lag closes while the top is held: the displacement error falls by the Uzawa
    # factor k / (k + eps) ~ 0.3 per increment, to below 1e-6 of the compression
    err = np.array([np.abs(u.ravel() - x_ref).max() for u in r["u"]])[r["time"] > 1.0]
    comp = np.abs(x_ref).max()
    assert err[0] > 1e-2 * comp and err[-1] < 1e-6 * comp
    assert np.all(err[1:] < 0.4 * err[:-1])
    # a run stopped at its 5th increment (4 written), resumed in a new model
    def stop(line):
        if " inc 5 " in line:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        solve(model_with(lagged_augment=True)[0], str(tmp_path / "cut.h5"), progress=stop)
    assert len(read_results(tmp_path / "cut.h5")["time"]) == 4
    solve(model_with(lagged_augment=True)[0], str(tmp_path / "cut.h5"), resume=True)
    b = read_results(tmp_path / "cut.h5")
    assert np.array_equal(b["time"], r["time"])
    assert np.abs(b["u"] - r["u"]).max() <= 1e-12 * comp


@pytest.mark.skipif(not pardiso_available(), reason="pypardiso not installed")
def test_krylov_linear_solves_reach_the_same_state(tmp_path, monkeypatch):
    """SolverOptions.krylov: Newton's tangents solved by GMRES on the last Pardiso
    factorisation (msfe.fe.linear) give the same converged states as factorising every
    tangent, with most tangents never factorised, and Newton still converging
    quadratically (each solve to 1e-8 of its right-hand side)."""
    import msfe.fe.linear as L
    from msfe.fe.results import read_results
    from msfe.fe.solver import solve

    monkeypatch.setattr(L, "KRYLOV_SHARE", 1e9)  # attempt whatever this machine's timing
    runs = {}
    for kry in (False, True):
        model, _ = block_on_rigid_flat(linear_solver="pardiso", krylov=kry)
        s = solve(model, str(tmp_path / f"k{kry}.h5"))
        runs[kry] = (s, read_results(tmp_path / f"k{kry}.h5")["u"])
    (s0, u0), (s1, u1) = runs[False], runs[True]
    assert u1.shape == u0.shape
    assert np.abs(u1 - u0).max() < 1e-8 * np.abs(u0).max()
    assert s1.linear["krylov_solves"] >= s1.iterations // 2
    assert s1.linear["factorisations"] < s0.linear["factorisations"] == s0.iterations
    # quadratic convergence kept: the residual falls to its tolerance in as many
    # iterations (within one per solve) as with exact solves
    assert s1.iterations <= s0.iterations + s0.increments
