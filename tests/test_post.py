"""Post-processing: principal values, tributary areas, Table 2 arithmetic."""

import h5py
import numpy as np
import pytest

from msfe.post.tables import table2, write_table
from msfe.post.tibial import node_areas, normals, principal


def test_principal_values_of_a_rotated_tensor():
    rng = np.random.default_rng(0)
    Q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    lam = np.array([-2.0, 0.5, 3.0])
    T = Q @ np.diag(lam) @ Q.T
    v = np.array([T[0, 0], T[1, 1], T[2, 2], T[0, 1], T[1, 2], T[0, 2]])
    assert principal(v) == pytest.approx(lam, abs=1e-12)


def test_node_areas_sum_to_the_surface_area_and_normals_are_unit():
    from msfe.fe.mesh import structured_box

    m = structured_box(3, 2, 1, (3.0, 2.0, 1.0))
    ids, a = node_areas(m.nodes, m.face_nodes("zmax"))
    assert a.sum() == pytest.approx(6.0)
    assert len(ids) == 12
    _, n = normals(m.nodes, m.face_nodes("zmax"))
    assert np.allclose(n, [0, 0, 1])


def test_table2_percent_change(tmp_path):
    v = {"normal": {"medial": {"first": 10.0, "second": 12.0}, "lateral": {"first": 5.0, "second": 4.0}},
         "toe_out": {"medial": {"first": 9.0, "second": 12.6}, "lateral": {"first": 5.5, "second": 4.0}}}
    header, rows = table2(v, "normal")
    row = dict(zip(header, rows[1], strict=True))
    assert row["medial first change (%)"] == pytest.approx(-10.0)
    assert row["medial second change (%)"] == pytest.approx(5.0)
    assert row["lateral first change (%)"] == pytest.approx(10.0)
    md, csv_path = write_table(header, rows, tmp_path / "t.md", tmp_path / "t.csv")
    assert "| toe_out | 9.00 |" in md.read_text()
    with pytest.raises(KeyError, match="reference trial"):
        table2(v, "wedge")


@pytest.mark.parametrize("tibia", ["slave", "master"])
def test_tibial_metrics_on_a_uniform_contact_patch(tmp_path, tibia):
    """Two stacked blocks (y up, the lower one playing the tibial cartilage, the slave or
    the master of the contact) under a uniform pressure: every metric has its closed-form
    value."""
    from msfe.fe.contact import Contact
    from msfe.fe.model import Block, Model, Prescribed, Pressure, SolverOptions, Step
    from msfe.fe.solver import solve
    from msfe.post.tibial import Compartment, tibial_metrics
    from msfe.verification.contact_models import stacked_blocks

    P, E, nu, h = 0.1, 10.0, 0.2, 0.5
    mesh = stacked_blocks((4, 4, 2), (3, 5, 2), h=(h, h))
    mesh.nodes = mesh.nodes @ np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # z -> y
    m = Model(mesh, [Block("tib", "bottom", "linear_elastic", {"E": E, "nu": nu}),
                     Block("fem", "top", "linear_elastic", {"E": 5.0, "nu": nu})],
              prescribed=[Prescribed("bottom.zmin", "uy"), Prescribed("bottom.xmin", "ux"),
                          Prescribed("bottom.ymin", "uz"), Prescribed("top.xmin", "ux"),
                          Prescribed("top.ymin", "uz")],
              pressures=[Pressure("top.zmax", P, follower=False)],
              interactions=[Contact("tf", slave="bottom.zmax", master="top.zmin", n_gauss=6)
                            if tibia == "slave" else
                            Contact("tf", slave="top.zmin", master="bottom.zmax", n_gauss=6)],
              steps=[Step("load", 1.0, 1.0)], options=SolverOptions(max_iter=40))
    solve(m, str(tmp_path / "r.h5"))
    c = Compartment("medial", "tib", "bottom.zmax", "bottom.zmin", ["tf"], thickness=h) \
        if tibia == "slave" else \
        Compartment("medial", "tib", "bottom.zmax", "bottom.zmin", [], thickness=h,
                    master_pairs=("tf",))
    met = tibial_metrics(tmp_path / "r.h5", [c])["medial"]
    assert met["reaction_y"][-1] == pytest.approx(P * 1.0, rel=1e-6)  # load through the support
    assert met["mean_pressure"][-1] == pytest.approx(P, rel=0.02)
    # the peak is the largest nodal pressure of the pair; the contact's nodal recovery
    # overshoots by ~2 % at the corner nodes of this coarse patch
    from msfe.fe.results import read_results

    raw = read_results(tmp_path / "r.h5")["interactions"]["tf"]
    assert met["peak_pressure"][-1] == raw["pressure"][-1].max()  # the slave's nodes
    if tibia == "master":  # its map: the master's pressure, the same force
        assert np.allclose(met["pressure_field"][-1], raw["master_pressure"][-1])
        assert np.abs(raw["master_pressure"][-1] / P - 1).max() < 0.03
    assert met["peak_pressure"][-1] == pytest.approx(P, rel=0.03)
    assert met["contact_area"][-1] == pytest.approx(1.0, rel=1e-9)
    # uniaxial stress in the lower block: compression P h / E of its 0.5 mm, lateral nu P / E
    # (as the master, the block takes the 3 x 5 slave's point forces on its 4 x 4 facets,
    # not a uniform traction: its largest compression and strain are 2.5 and 3.1 % above
    # the uniform ones, measured)
    extra = 0.0 if tibia == "slave" else 0.02
    assert met["deformation_pct"][-1] == pytest.approx(100 * P / E, rel=0.02 + extra)
    # max over Gauss points: the same ~2 % corner non-uniformity of the penalty pressure
    assert met["max_principal_strain"][-1] == pytest.approx(nu * P / E, rel=0.03 + extra)
    assert abs(met["max_principal_stress"][-1]) < 0.02 * P
    assert np.isnan(met["max_fibril_strain"]).all()  # an elastic block has no fibrils


def test_table2_failed_trials_are_na(tmp_path):
    v = {"normal": {"medial": {"first": 10.0, "second": 12.0}, "lateral": {"first": 5.0, "second": None}},
         "wedge": None}
    header, rows = table2(v, "normal")
    row = dict(zip(header, rows[1], strict=True))
    assert np.isnan(row["medial first peak (MPa)"]) and np.isnan(row["medial first change (%)"])
    ref = dict(zip(header, rows[0], strict=True))
    assert np.isnan(ref["lateral second peak (MPa)"]) and ref["medial second change (%)"] == 0.0
    md, csv_path = write_table(header, rows, tmp_path / "t.md", tmp_path / "t.csv")
    assert "| wedge | n/a | n/a |" in md.read_text()
    assert csv_path.read_text().splitlines()[2].startswith("wedge,,,")


def _ramped_blocks(path, P=0.1, E=10.0, nu=0.2, h=0.5, knee_names=False):
    """The stacked blocks of the uniform-patch test under a pressure ramped 0 -> P over
    t = 0..1 in four increments (linear elastic: every response is P t times the unit one).
    knee_names: the lower block, its top surface, bottom nodes and the pair named as the
    knee's medial tibial cartilage (msfe.knee.build, knee.fe_model.CONTACT_PAIRS)."""
    from msfe.fe.contact import Contact
    from msfe.fe.model import Block, Model, Prescribed, Pressure, SolverOptions, Step, ramp
    from msfe.fe.solver import solve
    from msfe.verification.contact_models import stacked_blocks

    mesh = stacked_blocks((4, 4, 2), (3, 5, 2), h=(h, h))
    mesh.nodes = mesh.nodes @ np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # z -> y
    tib, pair, slave, bone = "tib", "tf", "bottom.zmax", "bottom.zmin"
    if knee_names:
        tib, pair, slave, bone = ("tibial_cartilage_medial", "tf_medial",
                                  "tibial_articular_medial", "tibial_bone_medial")
        mesh.surfaces[slave] = mesh.surfaces["bottom.zmax"]
        mesh.node_sets[bone] = mesh.node_sets["bottom.zmin"]
    m = Model(mesh, [Block(tib, "bottom", "linear_elastic", {"E": E, "nu": nu}),
                     Block("fem", "top", "linear_elastic", {"E": 5.0, "nu": nu})],
              prescribed=[Prescribed(bone, "uy"), Prescribed("bottom.xmin", "ux"),
                          Prescribed("bottom.ymin", "uz"), Prescribed("top.xmin", "ux"),
                          Prescribed("top.ymin", "uz")],
              pressures=[Pressure("top.zmax", P, amplitude=ramp(0.0, 1.0), follower=False)],
              interactions=[Contact(pair, slave=slave, master="top.zmin", n_gauss=6)],
              steps=[Step("load", 1.0, 0.25, dt_max=0.25)],
              options=SolverOptions(max_iter=40, grow=1.0))
    solve(m, str(path))


def test_stance_metrics_and_figures_on_a_ramped_patch(tmp_path):
    """Stance = model time 0.25 .. 1 (frames at 0.25, 0.5, 0.75, 1.0 s of a LoadHistory
    starting at 2.0 s); the axial force peaks fall on frames 1 and 2."""
    from msfe.loadhistory import LoadHistory
    from msfe.post.figures import metric_curves, pressure_maps
    from msfe.post.stance import stance_metrics
    from msfe.post.tibial import Compartment, tibial_metrics

    P = 0.1
    _ramped_blocks(tmp_path / "r.h5", P=P)
    n = 4
    axial = np.array([100.0, 300.0, 400.0, 200.0])
    z = np.zeros((n, 3))
    F = z.copy()
    F[:, 1] = -axial
    lh = LoadHistory(time=2.0 + 0.25 * np.arange(n), stance=np.linspace(0, 100, n),
                     flexion=np.zeros(n), F_femur=F, M_femur=z, F_patella=z, M_patella=z)
    c = Compartment("medial", "tib", "bottom.zmax", "bottom.zmin", ["tf"], thickness=0.5)
    m = stance_metrics(tmp_path / "r.h5", [c], lh, t_stance0=0.25)
    assert m["time"] == pytest.approx([0.25, 0.5, 0.75, 1.0])
    assert m["stance_pct"] == pytest.approx([0.0, 100 / 3, 200 / 3, 100.0])
    raw = tibial_metrics(tmp_path / "r.h5", [c])["medial"]
    first, second = m["at_peaks"]["first"], m["at_peaks"]["second"]
    assert first["frame"] == 1 and second["frame"] == 2 and first["axial_N"] == 300.0
    assert first["time"] == pytest.approx(0.5) and second["time"] == pytest.approx(0.75)
    assert first["medial"]["peak_pressure"] == raw["peak_pressure"][1]
    # linear response: mean contact pressure P t, plateau reaction P t times the 1 mm^2 area
    assert first["medial"]["mean_pressure"] == pytest.approx(P * 0.5, rel=0.02)
    assert second["medial"]["reaction_y"] == pytest.approx(P * 0.75, rel=1e-6)
    assert m["peak_over_stance"]["medial"]["reaction_y"] == pytest.approx(P, rel=1e-6)
    # FE medial force: peak P, impulse the integral of P t over 0.25 .. 1 (trapezoid exact)
    assert m["fe_medial_force"]["peak_N"] == pytest.approx(P, rel=1e-6)
    assert m["fe_medial_force"]["impulse_Ns"] == pytest.approx(P * (1 - 0.25**2) / 2, rel=1e-6)
    with h5py.File(tmp_path / "r.h5") as f:
        nodes = f["mesh/nodes"][()]
    assert pressure_maps(nodes, m, tmp_path / "maps.png").stat().st_size > 10_000
    assert metric_curves(m, tmp_path / "curves.png").stat().st_size > 10_000
    # a run that stops before the second peak: that peak is not reported
    m2 = stance_metrics(tmp_path / "r.h5", [c], lh, t_stance0=0.75)
    assert m2["at_peaks"]["first"]["time"] == pytest.approx(1.0)
    assert m2["at_peaks"]["second"] is None


FIBRILS = {"E_m": 0.5, "nu_m": 0.3, "E0": 2.0, "E_eps": 300.0, "eta": 900.0, "D": 3.0}


def _one_frpve_element(depth, prescribed, n_inc=4):
    from msfe.fe.mesh import structured_box
    from msfe.fe.model import Block, Model, SolverOptions, Step

    mesh = structured_box(1, 1, 1)
    depth = np.broadcast_to(np.asarray(depth, dtype=float), (8,)).copy()
    mesh.node_fields.update(depth=depth, normal=np.tile([0.0, 0.0, 1.0], (8, 1)),
                            split_line=np.tile([1.0, 0.0, 0.0], (8, 1)))
    return Model(mesh, [Block("tib", "all", "frpve", FIBRILS)], prescribed=prescribed,
                 steps=[Step("stretch", 1.0, 1.0 / n_inc)],
                 options=SolverOptions(rtol=1e-12, atol_u=1e-13))


@pytest.mark.parametrize("depth", [0.0, 0.25])
def test_surface_fibril_strain_of_a_drained_uniaxial_stretch(tmp_path, depth):
    """One FRPVE hex8 on rollers stretched 10 % along the split line (x), solved: at depth 0
    both primary fibrils lie along x, so their log strain is ln(lambda_x); at depth 0.25
    (arcade, theta = 45 deg between z_superficial 0.1 and z_deep 0.4) a = (+-sin t, 0, cos t)
    and eps = ln sqrt(lambda_x^2 sin^2 t + lambda_z^2 cos^2 t) with the solved lambda_z."""
    from msfe.fe.model import Prescribed, ramp
    from msfe.fe.results import read_results
    from msfe.fe.solver import solve
    from msfe.post.tibial import Compartment, tibial_metrics

    m = _one_frpve_element(depth, [Prescribed("xmin", "ux"), Prescribed("ymin", "uy"),
                                   Prescribed("zmin", "uz"),
                                   Prescribed("xmax", "ux", 0.1, ramp(0.0, 1.0))])
    solve(m, str(tmp_path / "r.h5"), progress=lambda s: None)
    met = tibial_metrics(tmp_path / "r.h5", [Compartment("medial", "tib", "zmax", "zmin", [],
                                                         thickness=1.0)])["medial"]
    r = read_results(tmp_path / "r.h5")
    corner = int(np.flatnonzero((np.abs(m.mesh.nodes - 1.0) < 1e-12).all(axis=1))[0])
    lx, lz = 1.0 + r["u"][:, corner, 0], 1.0 + r["u"][:, corner, 2]
    np.testing.assert_allclose(lx, 1.0 + 0.1 * r["time"], rtol=1e-12)
    th = 0.5 * np.pi * (0.4 - depth) / (0.4 - 0.1) if depth > 0.1 else 0.5 * np.pi
    ref = 0.5 * np.log((lx * np.sin(th)) ** 2 + (lz * np.cos(th)) ** 2)
    if depth == 0.0:
        np.testing.assert_allclose(ref, np.log(lx), rtol=1e-12)
    else:
        assert np.all(lz < 1.0) and np.all(ref < np.log(lx) - 0.02)  # the arcade is tilted
    # the strain is stored in float32: ~1e-7 relative
    np.testing.assert_allclose(met["max_fibril_strain"], ref, rtol=2e-6, atol=1e-8)
    # over a stance that starts at the first increment (t = 0.25): frames 1, 2 are the peaks
    from msfe.loadhistory import LoadHistory
    from msfe.post.stance import stance_metrics

    z = np.zeros((4, 3))
    F = z.copy()
    F[:, 1] = -np.array([100.0, 300.0, 400.0, 200.0])
    lh = LoadHistory(time=0.25 * np.arange(4), stance=np.linspace(0, 100, 4), flexion=z[:, 0],
                     F_femur=F, M_femur=z, F_patella=z, M_patella=z)
    st = stance_metrics(tmp_path / "r.h5", [Compartment("medial", "tib", "zmax", "zmin", [],
                                                        thickness=1.0)], lh, t_stance0=0.25)
    np.testing.assert_allclose(st["medial"]["max_fibril_strain"], ref, rtol=2e-6, atol=1e-8)
    assert st["at_peaks"]["second"]["medial"]["max_fibril_strain"] == pytest.approx(
        ref[2], rel=2e-6)
    assert st["peak_over_stance"]["medial"]["max_fibril_strain"] == pytest.approx(
        ref.max(), rel=2e-6)


def test_surface_fibril_strain_reads_the_gauss_points_next_to_the_surface(tmp_path):
    """Every node prescribed, u_x = 0.1 x (1 - z): the fibrils along x (depth 0) stretch by
    lambda = 1 + 0.1 (1 - z) at a Gauss point at height z, most at the bottom; the metric
    takes the Gauss points next to the top face (z = 1/2 + 1/(2 sqrt 3)) only."""
    from msfe.fe.model import Prescribed, ramp
    from msfe.fe.solver import solve
    from msfe.post.tibial import Compartment, tibial_metrics

    probe = _one_frpve_element(0.0, [])
    X = probe.mesh.nodes
    ux = 0.1 * X[:, 0] * (1.0 - X[:, 2])
    pres = [Prescribed([i], "ux", float(ux[i]), ramp(0.0, 1.0)) for i in range(8)]
    pres += [Prescribed(list(range(8)), d) for d in ("uy", "uz")]
    m = _one_frpve_element(0.0, pres, n_inc=2)
    solve(m, str(tmp_path / "r.h5"), progress=lambda s: None)
    comps = [Compartment(side, "tib", surf, "zmin", [], thickness=1.0)
             for side, surf in (("top", "zmax"), ("bottom", "zmin"))]
    met = tibial_metrics(tmp_path / "r.h5", comps)
    zg = 0.5 / np.sqrt(3.0)
    t = met["time"]
    np.testing.assert_allclose(met["top"]["max_fibril_strain"], np.log(1 + 0.1 * t * (0.5 - zg)),
                               rtol=2e-6)
    np.testing.assert_allclose(met["bottom"]["max_fibril_strain"],
                               np.log(1 + 0.1 * t * (0.5 + zg)), rtol=2e-6)


def test_fibril_log_strain_of_a_rotated_stretch():
    """ln sqrt(1 + 2 a.E.a) against |F a| of an explicit F (shear components included)."""
    from msfe.post.tibial import fibril_log_strain

    rng = np.random.default_rng(3)
    F = np.eye(3) + 0.2 * rng.standard_normal((3, 3))
    E = 0.5 * (F.T @ F - np.eye(3))
    a = rng.standard_normal((5, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    ev = np.array([E[0, 0], E[1, 1], E[2, 2], E[0, 1], E[1, 2], E[0, 2]])
    np.testing.assert_allclose(fibril_log_strain(ev, a), np.log(np.linalg.norm(a @ F.T, axis=1)),
                               rtol=1e-12)
