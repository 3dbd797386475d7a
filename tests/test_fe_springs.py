"""Springs: force law and switches, tangent vs finite differences for every end type,
prestrain and closed-form equilibria, output, bad input."""

import numpy as np
import pytest

from msfe.fe import springs as spg
from msfe.fe.mesh import structured_box
from msfe.fe.model import (
    Block,
    Model,
    ModelError,
    Prescribed,
    ReferencePoint,
    RPLoad,
    RPPrescribed,
    Step,
)
from msfe.fe.results import read_results
from msfe.fe.solver import solve
from msfe.fe.system import System
from msfe.verification.cases import v13_springs_rigid as v13


def test_force_law_exact_and_smooth_switch():
    d = np.array([-0.3, -0.05, 0.0, 0.02, 0.3])
    L0, k = np.full(5, 10.0), 2.0
    N, dN = spg.spring_force(d, L0, k, np.zeros(5, bool), np.zeros(5))
    assert np.allclose(N, k * d) and np.allclose(dN, k)
    N, dN = spg.spring_force(d, L0, k, np.ones(5, bool), np.zeros(5))
    assert np.array_equal(N, np.where(d > 0, k * d, 0.0))
    w = 0.01  # strain band -> 0.1 mm
    N, dN = spg.spring_force(d, L0, k, np.ones(5, bool), np.full(5, w))
    ww = w * 10.0
    ref = np.where(d <= -ww / 2, 0.0, np.where(d >= ww / 2, k * d, k * (d + ww / 2) ** 2 / (2 * ww)))
    assert np.allclose(N, ref, rtol=0, atol=1e-15)
    # C1 at the band edges and dN/dl by central differences inside the band
    for edge in (-ww / 2, ww / 2):
        lo, hi = spg.spring_force(np.array([edge - 1e-12, edge + 1e-12]), L0[:2], k,
                                  np.ones(2, bool), np.full(2, w))
        assert abs(lo[1] - lo[0]) < 1e-10 and abs(hi[1] - hi[0]) < 1e-10
    h = 1e-7
    x = np.array([0.01])
    Np = spg.spring_force(x + h, L0[:1], k, np.ones(1, bool), np.full(1, w))[0]
    Nm = spg.spring_force(x - h, L0[:1], k, np.ones(1, bool), np.full(1, w))[0]
    dn = spg.spring_force(x, L0[:1], k, np.ones(1, bool), np.full(1, w))[1]
    assert abs((Np - Nm) / (2 * h) - dn[0]) < 1e-7


def _model(springs):
    mesh = structured_box(1, 1, 1, (1.0, 1.0, 1.0))
    mesh.nodes = np.vstack([mesh.nodes, [[3.0, 0.5, 0.5]]])  # a free node held by springs only
    mesh.node_sets["free"] = np.array([8])
    rp = ReferencePoint("rp", (0.5, 0.5, -1.0), points={"q": (0.2, 0.9, -1.5)},
                        loads=[RPLoad(d) for d in ("ux", "uy", "uz", "rx", "ry", "rz")])
    return Model(mesh, [Block("b", "all", "neo_hookean", {"E": 1.0, "nu": 0.3})],
                 prescribed=[Prescribed("zmin", d) for d in ("ux", "uy", "uz")],
                 reference_points=[rp], interactions=[spg.Springs("s", springs)],
                 steps=[Step("a", 1.0, 1.0)], name="springs")


SPRINGS = [
    spg.Spring(spg.Node(6), spg.Node("free"), 2.0, 0.05, name="node-node"),
    spg.Spring(spg.Node(7), spg.Fixed((1.5, 2.0, 2.5)), 1.5, -0.02, name="node-fixed"),
    spg.Spring(spg.RPPoint("rp", "q"), spg.Node(5), 3.0, 0.03, True, name="point-node"),
    spg.Spring(spg.Fixed((-1.0, 0.0, -1.0)), spg.RPPoint("rp", "q"), 1.0, 0.0, True, 0.02,
               name="fixed-point smooth"),
]


@pytest.mark.parametrize("scale", [0.0, 0.05])
def test_spring_tangent_matches_finite_differences(scale):
    S = System(_model(SPRINGS))
    inter = S.interactions[0]
    rng = np.random.default_rng(1)
    x = scale * rng.normal(size=S.n_dof)
    c = inter.evaluate(S, x, 1.0, True)
    n = S.n_dof
    K = np.zeros((n, n))
    np.add.at(K, (c.K_rows, c.K_cols), c.K_vals)

    def res(xx):
        cc = inter.evaluate(S, xx, 1.0, False)
        R = np.zeros(n)
        np.add.at(R, cc.R_idx, cc.R_val)
        return R

    dofs = np.unique(c.R_idx)
    h = 1e-7
    for j in dofs:
        e = np.zeros(n)
        e[j] = h
        assert np.abs((res(x + e) - res(x - e)) / (2 * h) - K[:, j]).max() < 1e-6, j
    assert np.abs(K - K.T).max() < 1e-14  # conservative: symmetric


def test_prestrain_sets_rest_length_and_initial_force():
    S = System(_model(SPRINGS))
    inter = S.interactions[0]
    L_init = np.linalg.norm(inter.X[:, 3:] - inter.X[:, :3], axis=1)
    pre = np.array([s.prestrain for s in SPRINGS])
    assert np.allclose(inter.L0, L_init / (1 + pre), rtol=1e-15)
    out = inter.output(S, np.zeros(S.n_dof))
    assert np.allclose(out["strain"], pre, rtol=1e-13, atol=1e-15)
    k = np.array([s.k for s in SPRINGS])
    # N = k L_init e / (1 + e); the compressive (e < 0) node-fixed spring is not tension-only
    assert np.allclose(out["force"][:2], (k * L_init * pre / (1 + pre))[:2], rtol=1e-13)
    assert out["force"][2] > 0 and out["force"][3] == pytest.approx(0.5 * 1.0 * 0.02 * L_init[3] / 4)
    # the force on end a: N along the unit vector from a to b
    d = inter.X[:, 3:] - inter.X[:, :3]
    assert np.allclose(out["vector"], out["force"][:, None] * d / L_init[:, None], rtol=1e-13)


def test_chain_and_string_against_closed_forms(tmp_path):
    solve(v13.chain_model(2), str(tmp_path / "c.h5"))
    r = read_results(tmp_path / "c.h5")
    u0, N0, uF, _ = v13.chain_exact()
    assert abs(r["rigid"]["bead"]["u"][0, 0] - u0) < 1e-12
    assert np.abs(r["interactions"]["chain"]["force"][0] - N0).max() < 1e-12
    assert abs(r["rigid"]["bead"]["u"][-1, 0] - uF) < 1e-12
    assert r["interactions"]["chain"]["force"][-1, 1] == 0.0  # exact switch: slack
    solve(v13.string_model(2), str(tmp_path / "s.h5"))
    s = read_results(tmp_path / "s.h5")
    w = s["rigid"]["bead"]["u"][:, 1]
    assert np.abs(w - [v13.string_exact(F) for F in s["time"] * v13.STRING["F"]]).max() < 1e-11


def test_bad_springs_are_named():
    cases = [
        (spg.Spring(spg.Node(6), spg.Node(6), 1.0), "ends coincide"),
        (spg.Spring(spg.Node(6), spg.Node(7), -1.0, name="acl"), r"spring 'acl'.*k = -1.0"),
        (spg.Spring(spg.Node(6), spg.Node(7), 1.0, -1.5), "prestrain"),
        (spg.Spring(spg.Node(6), spg.RPPoint("rp", "nope"), 1.0), r"no point 'nope'"),
        (spg.Spring(spg.Node(6), spg.RPPoint("femur", "q"), 1.0), r"unknown reference point 'femur'"),
        (spg.Spring(spg.Node("zmin"), spg.Node(7), 1.0), r"node set 'zmin' has 4 nodes"),
        (spg.Spring(spg.Node(99), spg.Node(7), 1.0), r"node 99 outside"),
    ]
    for s, msg in cases:
        with pytest.raises(ModelError, match=msg):
            System(_model([s]))


def test_rp_point_end_needs_reference_points():
    m = _model(SPRINGS)
    m.reference_points = []
    with pytest.raises(ModelError, match="no reference points"):
        System(m)


def test_spring_to_attachment_point_moves_the_body(tmp_path):
    """A spring from a fixed anchor to an RP point with everything else prescribed: the
    RP reaction equals the spring force resultant about the RP (closed form, straight line)."""
    mesh = structured_box(1, 1, 1, (1.0, 1.0, 1.0), origin=(50.0, 50.0, 50.0))
    P = np.array([3.0, 4.0, 0.0])
    rp = ReferencePoint("rp", (0.0, 0.0, 0.0), points={"q": tuple(P)},
                        prescribed=[RPPrescribed(d) for d in ("ux", "uy", "uz", "rx", "ry", "rz")])
    m = Model(mesh, [Block("b", "all", "neo_hookean", {"E": 1.0, "nu": 0.3})],
              prescribed=[Prescribed("all", d) for d in ("ux", "uy", "uz")], reference_points=[rp],
              interactions=[spg.Springs("s", [spg.Spring(spg.Fixed((3.0, 4.0, 10.0)), spg.RPPoint("rp", "q"),
                                                         2.0, 0.1)])],
              steps=[Step("a", 1.0, 1.0)])
    solve(m, str(tmp_path / "p.h5"))
    r = read_results(tmp_path / "p.h5")
    N = 2.0 * (10.0 - 10.0 / 1.1)
    f_on_body = np.array([0, 0, N])  # pulled toward the anchor above
    react = r["rigid"]["rp"]["reaction"][-1]
    assert np.allclose(react[:3], -f_on_body, atol=1e-12)
    assert np.allclose(react[3:], -np.cross(P, f_on_body), atol=1e-12)


def test_add_keep_pattern_sums_on_the_union_and_keeps_explicit_zeros():
    import scipy.sparse as sps

    from msfe.fe.assembly import add_keep_pattern

    rng = np.random.default_rng(0)
    A = sps.random(30, 30, 0.2, random_state=1, format="csr")
    A.data[:5] = 0.0  # explicit zeros (an element entry that happens to vanish)
    B = sps.csr_matrix((rng.normal(size=40), (rng.integers(0, 30, 40), rng.integers(0, 30, 40))),
                       shape=(30, 30))  # with duplicates
    A0 = A.copy()
    C = add_keep_pattern(A, B)
    assert np.abs(C.toarray() - (A.toarray() + B.toarray())).max() < 1e-15
    union = {(i, j) for i, j in zip(*A.nonzero(), strict=True)} | set(zip(*B.tocoo().coords, strict=True))
    union |= {(i, j) for i in range(30) for j in A.indices[A.indptr[i]:A.indptr[i + 1]]}
    assert C.nnz == len(union)
    assert np.array_equal(A.indices, A0.indices) and np.array_equal(A.data, A0.data)
    # with a keep mask: A's entries in dropped rows or columns are left out, B's all kept
    keep = rng.random(30) > 0.3
    Cm = add_keep_pattern(A, B, keep)
    Am = A.toarray() * keep[:, None] * keep[None, :]
    assert np.abs(Cm.toarray() - (Am + B.toarray())).max() < 1e-15
    kept = {(i, j) for i in range(30) for j in A.indices[A.indptr[i]:A.indptr[i + 1]]
            if keep[i] and keep[j]}
    assert Cm.nnz == len(kept | set(zip(*B.tocoo().coords, strict=True)))
    assert Cm.has_canonical_format


def test_add_coo_keep_pattern_matches_a_dense_sum_with_duplicates_and_long_rows():
    """The COO path (contact and rigid-reduction blocks): the dense A + B with B's
    duplicates summed, on the union of the patterns with explicit zeros kept, as
    add_keep_pattern does from a scipy COO -> CSR; rows of B longer than a few dozen
    entries (a reference point's row) and empty ones; 32-bit indices out."""
    import scipy.sparse as sps

    from msfe.fe.assembly import add_coo_keep_pattern, add_keep_pattern

    rng = np.random.default_rng(3)
    n = 200
    A = sps.random(n, n, 0.05, random_state=2, format="csr")
    A.data[:7] = 0.0
    rows = np.concatenate([rng.integers(0, n, 3000), np.full(900, 17)])  # row 17: long
    cols = np.concatenate([rng.integers(0, n, 3000), rng.integers(0, n, 900)])
    rows[:50] = 5  # row 5 repeats one column: one entry, the sum of 50
    cols[:50] = 9
    rows = np.where(rows == 100, 101, rows)  # row 100 of B stays empty
    vals = rng.normal(size=len(rows))
    vals[60] = 0.0  # an explicit zero of B is kept too
    B = sps.coo_matrix((vals, (rows, cols)), shape=(n, n))
    for keep in (None, rng.random(n) > 0.3):
        C = add_coo_keep_pattern(A, rows, cols, vals, keep=keep)
        Am = A.toarray() if keep is None else A.toarray() * keep[:, None] * keep[None, :]
        assert np.abs(C.toarray() - (Am + B.toarray())).max() < 1e-13
        ref = add_keep_pattern(A, B.tocsr(), keep)
        assert np.array_equal(C.indptr, ref.indptr) and np.array_equal(C.indices, ref.indices)
        assert C.has_canonical_format and C.indices.dtype == np.int32
        assert np.all(np.diff(C.indices[C.indptr[17]:C.indptr[18]]) > 0)
        assert np.isclose(C[5, 9], vals[:50].sum() + Am[5, 9])
        assert C.indptr[101] == C.indptr[100] + (np.count_nonzero(keep[100] * keep[A.indices[
            A.indptr[100]:A.indptr[101]]]) if keep is not None else A.indptr[101] - A.indptr[100])
