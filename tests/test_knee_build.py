"""Parametric knee builder: meshes against the exact integrals of the recipe shapes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from msfe.fe import hex8
from msfe.fe.mesh import boundary_faces, element_jacobians
from msfe.fe.mesh_h5 import read_mesh_h5, write_mesh_h5
from msfe.knee import geometry as geo
from msfe.knee.build import MAX_ASPECT, PARTS, build_knee
from msfe.knee.recipe import RecipeError, load_recipe, validate

ROOT = Path(__file__).resolve().parents[1] / "fe_models"
FINE = ROOT / "default_knee" / "knee.toml"
COARSE = ROOT / "default_knee_coarse" / "knee.toml"


@pytest.fixture(scope="module")
def coarse():
    return build_knee(load_recipe(COARSE))


@pytest.fixture(scope="module")
def fine():
    return build_knee(load_recipe(FINE))


def part_volumes(k):
    J = element_jacobians(k.mesh.nodes, k.mesh.elements)[:, :8].sum(axis=1)  # 2x2x2 weights 1
    return {p: float(J[k.mesh.element_sets[p]].sum()) for p in k.parts}


def surface_area(mesh, name):
    """Bilinear quad areas by 2x2 Gauss on the faces."""
    P = mesh.nodes[mesh.face_nodes(name)]
    area = 0.0
    for s, t in hex8.QUAD_GAUSS:
        _, dN = hex8.quad_shape(s, t)
        a = np.einsum("fai,a->fi", P, dN[:, 0])
        b = np.einsum("fai,a->fi", P, dN[:, 1])
        area += np.linalg.norm(np.cross(a, b), axis=1).sum()
    return float(area)


def face_normals(mesh, name):
    P = mesh.nodes[mesh.face_nodes(name)]
    n = np.cross(P[:, 2] - P[:, 0], P[:, 3] - P[:, 1])
    return n / np.linalg.norm(n, axis=1)[:, None]


ARTICULAR = {
    "femoral_cartilage": ["femoral_articular"],
    "tibial_cartilage_medial": ["tibial_articular_medial"],
    "tibial_cartilage_lateral": ["tibial_articular_lateral"],
    "patellar_cartilage": ["patellar_articular"],
    "meniscus_medial": ["meniscus_medial_femoral"],
    "meniscus_lateral": ["meniscus_lateral_femoral"],
}


# ---------------------------------------------------------------- counts and quality


def test_fine_counts_close_to_paper(fine):
    c = fine.counts()
    tib = c["tibial_cartilage_medial"] + c["tibial_cartilage_lateral"]
    men = c["meniscus_medial"] + c["meniscus_lateral"]
    # Halonen et al. 2017: femoral ~7.2k, tibial ~7.8k, patellar ~3.1k, menisci ~13.4k
    assert abs(c["femoral_cartilage"] / 7200 - 1) < 0.05
    assert abs(tib / 7800 - 1) < 0.05
    assert abs(c["patellar_cartilage"] / 3100 - 1) < 0.05
    assert abs(men / 13400 - 1) < 0.05
    assert 29000 < fine.mesh.n_elements < 33000


def test_coarse_is_small(coarse):
    assert 1500 < coarse.mesh.n_elements < 4000
    assert set(coarse.mesh.element_sets) >= set(PARTS)


@pytest.mark.parametrize("which", ["coarse", "fine"])
def test_quality(which, request):
    k = request.getfixturevalue(which)
    J = element_jacobians(k.mesh.nodes, k.mesh.elements)
    assert J.min() > 0
    assert k.quality.ok
    assert k.quality.max_aspect_ratio <= MAX_ASPECT
    assert k.quality.min_jacobian_ratio > 0.3


# ---------------------------------------------------------------- volumes and areas


def test_fine_volumes_within_1_percent(fine):
    vol = part_volumes(fine)
    for p in PARTS:
        ref = fine.reference[p]["volume"]
        assert abs(vol[p] / ref - 1) < 0.01, (p, vol[p], ref)


def test_fine_articular_areas_within_1_percent(fine):
    for p, names in ARTICULAR.items():
        a = sum(surface_area(fine.mesh, n) for n in names)
        ref = fine.reference[p]["area"]
        assert abs(a / ref - 1) < 0.01, (p, a, ref)


def test_coarse_volumes_converge_toward_reference(coarse, fine):
    vc, vf = part_volumes(coarse), part_volumes(fine)
    for p in PARTS:
        ec = abs(vc[p] / coarse.reference[p]["volume"] - 1)
        ef = abs(vf[p] / fine.reference[p]["volume"] - 1)
        assert ec < 0.025 and ef < ec, (p, ec, ef)


def test_reference_integrals_match_closed_forms():
    # flat plateau of uniform thickness: area pi a b, volume pi a b t
    pl = geo.Plateau(0, 0, 20.0, 15.0, -25, 0.0, 0.0, 0.0, 2.0, 0.0)
    assert pl.reference_area() == pytest.approx(np.pi * 300, rel=1e-9)
    # tilted plateau: area / cos(slope)
    pl2 = geo.Plateau(0, 0, 20.0, 15.0, -25, 10.0, 0.0, 0.0, 2.0, 0.0)
    assert pl2.reference_area() == pytest.approx(np.pi * 300 / np.cos(np.deg2rad(10)), rel=1e-8)
    # femur without frontal curvature or groove: a cylindrical shell minus the notch
    f = geo.Femur(20.0, 2.0, 1e12, 20.0, 10.0, -1.5, 0.3, 2.0, 0.1, 0.0, 5.0)
    d_th, d_th_n = 3.5, 0.3 + 1.5
    area_param = 60 * d_th - 20 * d_th_n  # (x extent) * (angle) minus the notch
    assert f.reference_volume() == pytest.approx(0.5 * (22**2 - 20**2) * area_param, rel=1e-9)
    assert f.reference_area() == pytest.approx(22.0 * area_param, rel=1e-8)
    # meniscus far below a femur: Pappus, flat bottom, linear wedge
    men = geo.Meniscus(pl, f, 0.0, 0.0, 10.0, 20.0, np.pi, np.deg2rad(60), 1.0, 5.0, 0.0,
                       dy=1e3)
    span = 2 * np.pi - np.deg2rad(60)
    # top - bottom = h(r) = 1 + 0.4 (r - 10); int h r dr over 10..20
    exact = span * ((1 - 4) * (20**2 - 10**2) / 2 + 0.4 * (20**3 - 10**3) / 3)
    assert men.reference_volume() == pytest.approx(exact, rel=1e-9)


# ---------------------------------------------------------------- surfaces and sets


@pytest.mark.parametrize("which", ["coarse", "fine"])
def test_part_boundaries_closed_and_outward(which, request):
    k = request.getfixturevalue(which)
    m = k.mesh
    vol = part_volumes(k)
    for p in PARTS:
        el = m.elements[m.element_sets[p]]
        bf = boundary_faces(el)
        fn = el[bf[:, 0][:, None], hex8.FACES[bf[:, 1]]]
        # every directed edge of the boundary appears once, its reverse once: closed, consistent
        e = np.stack([fn, np.roll(fn, -1, axis=1)], axis=2).reshape(-1, 2)
        fwd = {tuple(x) for x in e}
        assert len(fwd) == len(e)
        assert all((b, a) in fwd for a, b in fwd)
        # divergence theorem: (1/3) sum x.n dA over the boundary = the volume (outward normals)
        P = m.nodes[fn]
        flux = 0.0
        for s, t in hex8.QUAD_GAUSS:
            N, dN = hex8.quad_shape(s, t)
            x = np.einsum("fai,a->fi", P, N)
            nA = np.cross(np.einsum("fai,a->fi", P, dN[:, 0]), np.einsum("fai,a->fi", P, dN[:, 1]))
            flux += np.einsum("fi,fi->", x, nA) / 3
        assert flux == pytest.approx(vol[p], rel=1e-9)


def test_surfaces_belong_to_their_parts_and_compartments_are_disjoint(fine):
    m = fine.mesh
    for p, names in ARTICULAR.items():
        for n in names:
            assert np.isin(m.surfaces[n][:, 0], m.element_sets[p]).all()
    zones = [m.surfaces[f"femoral_articular_{z}"] for z in ("medial", "lateral", "trochlea")]
    keys = [set(map(tuple, z)) for z in zones]
    assert sum(len(k) for k in keys) == len(m.surfaces["femoral_articular"])
    assert not (keys[0] & keys[1] or keys[0] & keys[2] or keys[1] & keys[2])
    fm = m.nodes[m.face_nodes("femoral_articular_medial")].mean(axis=(0, 1))
    fl = m.nodes[m.face_nodes("femoral_articular_lateral")].mean(axis=(0, 1))
    assert fm[0] > 10 and fl[0] < -10  # x runs lateral -> medial
    assert not np.intersect1d(m.node_sets["tibia_medial"], m.node_sets["tibia_lateral"]).size
    assert (m.nodes[m.node_sets["tibia_medial"], 0] > 0).all()
    assert (m.nodes[m.node_sets["tibia_lateral"], 0] < 0).all()
    all_e = np.concatenate([m.element_sets[p] for p in PARTS])
    assert np.array_equal(np.sort(all_e), np.arange(m.n_elements))
    # bone-interface node sets are the bone-face nodes
    for s, surf in (("femoral_bone", "femoral_bone"), ("patellar_bone", "patellar_bone")):
        assert np.array_equal(np.sort(m.node_sets[s]), m.surface_node_set(surf))


def test_articular_faces_point_away_from_bone(fine):
    m = fine.mesh
    n = face_normals(m, "tibial_articular_medial")
    assert (n[:, 1] > 0.8).all()  # tibial articular surface faces the femur (+y)
    n = face_normals(m, "femoral_articular_medial")
    c = m.nodes[m.face_nodes("femoral_articular_medial")].mean(axis=1) - fine.reference_points["femur"]
    c[:, 0] = 0
    assert (np.einsum("ij,ij->i", n, c) > 0).all()  # condylar surface faces away from the axis
    n = face_normals(m, "patellar_articular")
    assert np.mean(n[:, 2]) < -0.8  # patella faces posteriorly, toward the trochlea


# ---------------------------------------------------------------- node fields


def test_node_fields(fine):
    m = fine.mesh
    f = m.node_fields
    assert set(f) >= {"depth", "normal", "split_line", "circumferential"}
    for p, names in ARTICULAR.items():
        art, bone = names[0], names[0].replace("articular", "bone")
        if p.startswith("meniscus"):
            bone = names[0].replace("femoral", "tibial")
        assert np.allclose(f["depth"][m.surface_node_set(art)], 0.0)
        assert np.allclose(f["depth"][m.surface_node_set(bone)], 1.0)
        # the node normal agrees with the outward normal of the articular faces
        fn = m.face_nodes(art)
        nn = f["normal"][fn].mean(axis=1)
        assert (np.einsum("ij,ij->i", nn, face_normals(m, art)) > 0.95).all(), p
    assert np.allclose(np.linalg.norm(f["normal"], axis=1), 1.0)
    assert np.allclose(np.linalg.norm(f["split_line"], axis=1), 1.0)
    assert np.abs(np.einsum("ij,ij->i", f["split_line"], f["normal"])).max() < 1e-12
    tib = m.node_sets["tibia_medial"]
    assert np.abs(f["split_line"][tib, 2]).min() > 0.95  # antero-posterior on the tibia
    assert np.abs(f["split_line"][tib, 0]).max() < 0.05
    from msfe.knee.build import shapes

    sh = shapes(load_recipe(FINE))
    for side in ("medial", "lateral"):
        men = m.node_sets[f"meniscus_{side}"]
        c = f["circumferential"][men]
        assert np.allclose(np.linalg.norm(c, axis=1), 1.0)
        ms = sh[f"meniscus_{side}"]
        rad = m.nodes[men] - np.array([ms.cx, 0.0, ms.cz])
        rad[:, 1] = 0
        assert np.abs(np.einsum("ij,ij->i", c, rad)).max() < 1e-9  # hoop: normal to the radius
        assert np.abs(c[:, 1]).max() < 1e-12
    assert np.allclose(f["circumferential"][m.node_sets["femoral_cartilage"]], 0.0)
    assert ((f["depth"] >= 0) & (f["depth"] <= 1)).all()


# ---------------------------------------------------------------- pose, frames, ligaments


def test_start_pose_gap_and_flexion(fine):
    rec = load_recipe(FINE)
    gap, flex = rec["pose.gap"], geo.flexion_angle(rec["pose.flexion_deg"])
    o, R = fine.frames["femur"]
    assert np.allclose(R, geo.rot_x(flex))
    # knee flexion turns the femur's y (toward the hip) posteriorly in the tibial frame
    assert R[2, 1] < 0 and flex < 0
    assert np.allclose(fine.reference_points["femur"], o)
    assert np.allclose(fine.reference_points["patella"], o)
    from msfe.knee.build import shapes

    fem = shapes(rec)["femur"]
    m = fine.mesh
    for side in ("medial", "lateral"):
        X = m.nodes[m.node_sets[f"tibial_articular_{side}"]]
        clear = fem.lower_surface_y(X[:, 0], X[:, 2], flex, o[1]) - X[:, 1]
        assert clear.min() == pytest.approx(gap, abs=0.01)  # both compartments at the gap
    # independent of the analytic surface: nearest femoral articular node above the tibia
    from scipy.spatial import cKDTree

    F = m.nodes[m.node_sets["femoral_articular"]]
    for s in ("tibial_articular_medial", "tibial_articular_lateral", "meniscus_medial_femoral",
              "patellar_articular"):
        d, _ = cKDTree(F).query(m.nodes[m.surface_node_set(s)])
        # the menisci sit the gap off the femur along its radius, which on the steep outer
        # flank of the condyles (frontal slope up to ~30 deg) is ~0.87 gap along the normal
        lo = 0.85 if s.startswith("meniscus") else 0.95
        assert gap * lo < d.min() < gap + 1.0, s


def test_ligaments_move_with_their_bones(fine):
    rec = load_recipe(FINE)
    o, R = fine.frames["femur"]
    assert set(fine.ligaments) == {"ACL", "PCL", "MCL", "LCL", "MPFL", "LPFL", "patellar_tendon"}
    for name, ends in rec["ligaments"].items():
        for body, p in ends.items():
            got = fine.ligaments[name][body]
            want = p if body == "tibia" else R @ p + o
            assert np.allclose(got, want)
    assert fine.ties == {"femoral_bone": "femur", "patellar_bone": "patella", "tibial_bone": "fixed"}


def test_meniscal_horns(fine):
    m = fine.mesh
    assert len(fine.meniscal_horns) == 4
    for name, h in fine.meniscal_horns.items():
        ids = m.node_sets[h["node_set"]]
        assert len(ids) > 0
        d = np.linalg.norm(h["tibia"] - m.nodes[ids].mean(axis=0), axis=1 if False else 0)
        assert 2.0 < d < 10.0, name
    a = m.nodes[m.node_sets["meniscus_medial_horn_anterior"]][:, 2].mean()
    p = m.nodes[m.node_sets["meniscus_medial_horn_posterior"]][:, 2].mean()
    assert a > p


def test_fea_frame_from_landmarks():
    rng = np.random.default_rng(3)
    q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    t = rng.normal(size=3) * 100
    med, lat, hip = q @ [41.5, 0, 0] + t, q @ [-41.5, 0, 0] + t, q @ [5.0, 430, 0] + t
    o, R = geo.fea_frame(med, lat, hip)
    assert np.allclose(o, t, atol=1e-10)
    assert np.allclose(R, q, atol=1e-12)
    with pytest.raises(ValueError, match="epicondylar axis"):
        geo.fea_frame([1, 0, 0], [-1, 0, 0], [5, 0, 0])


# ---------------------------------------------------------------- recipes and I/O


def _raw():
    import tomllib

    return tomllib.loads(FINE.read_text())


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda r: r["femur"].pop("radius"), r"\[femur\] missing key 'radius'"),
        (lambda r: r["femur"].update(thickness=80.0), r"femur.thickness\] = 80.0 is outside"),
        (lambda r: r["tibia"]["medial"].update(layers=2.5), r"tibia.medial.layers\] must be an integer"),
        (lambda r: r["patella"].update(colour="red"), r"\[patella\] unknown key"),
        (lambda r: r["tibia"]["lateral"].update(split_line=[0, 0]), r"split_line\] must be a list of 3"),
        (lambda r: r["model"].update(side="left"), r"mirror explicitly"),
        (lambda r: r.pop("pose"), r"missing section \[pose\]"),
        (lambda r: r["ligaments"].update(ACL={"femur": [0, 0, 0], "hip": [1, 2, 3]}), "unknown body"),
        (lambda r: r["meniscus"]["medial"].update(outer_radius=5.0), "outer_radius must exceed"),
        (lambda r: r["tibia"]["medial"].update(split_line="flexion_arc"), "must be a vector"),
    ],
)
def test_recipe_errors_name_file_and_key(edit, match):
    raw = _raw()
    edit(raw)
    with pytest.raises(RecipeError, match=match) as exc:
        validate(raw, "my/knee.toml")
    assert "my/knee.toml" in str(exc.value)


def test_meniscus_too_close_to_femur_is_refused():
    rec = load_recipe(COARSE)
    rec["meniscus.medial.inner_radius"] = 3.0  # reaches into the contact region
    with pytest.raises(RecipeError, match=r"\[meniscus.medial\] height .* below min_height"):
        build_knee(rec, reference=False)


def test_missing_recipe_file(tmp_path):
    with pytest.raises(RecipeError, match="no such recipe file"):
        load_recipe(tmp_path / "nope.toml")
    (tmp_path / "knee.toml").write_text("[model\n")
    with pytest.raises(RecipeError, match="not valid TOML"):
        load_recipe(tmp_path)


def test_mesh_h5_round_trip(coarse, tmp_path):
    m = coarse.mesh
    write_mesh_h5(m, tmp_path / "k.h5")
    r = read_mesh_h5(tmp_path / "k.h5")
    assert np.array_equal(r.nodes, m.nodes) and np.array_equal(r.elements, m.elements)
    for attr in ("node_sets", "element_sets", "surfaces", "node_fields"):
        a, b = getattr(m, attr), getattr(r, attr)
        assert set(a) == set(b)
        assert all(np.array_equal(a[k], b[k]) for k in a)
    # into a group of an existing file, next to other data
    write_mesh_h5(m, tmp_path / "k.h5", group="model/mesh", mode="a")
    assert read_mesh_h5(tmp_path / "k.h5", group="model/mesh").n_elements == m.n_elements


def test_mesh_h5_errors(tmp_path):
    import h5py

    from msfe.fe.mesh import MeshError

    with h5py.File(tmp_path / "x.h5", "w") as f:
        f["a"] = 1
    with pytest.raises(MeshError, match="not an msfe mesh"):
        read_mesh_h5(tmp_path / "x.h5")
    with pytest.raises(MeshError, match="no such file"):
        read_mesh_h5(tmp_path / "y.h5")


def test_meniscal_edge_relief_follows_its_formula():
    """c(x) = clip(d + w, 0, w)^2 / (2 rho) below the condyle's edges (theory part G 2.4):
    0 well inside the condyle, w^2 / (2 rho) at and beyond the edge, and the meniscus top
    lowered by exactly c where the femur caps it."""
    from dataclasses import replace

    from msfe.knee.build import shapes

    rec = load_recipe(COARSE)
    men = replace(shapes(rec)["meniscus_medial"], horn_taper=0.0)  # the relief alone
    on = replace(men, relief_w=3.0, relief_rho=5.0)
    xc, hw, ho = men.femur.xc, men.femur.hw, men.femur.hw_o
    x = np.array([xc, xc + ho - 4.0, xc + ho - 1.5, xc + ho, xc + ho + 2.0, -(xc - hw) - 1.0])
    ref = np.array([0.0, 0.0, 1.5**2 / 10, 0.9, 0.9, 2.0**2 / 10])
    assert np.allclose(on.edge_relief(x), ref, rtol=0, atol=1e-12)
    assert np.all(men.edge_relief(x) == 0.0)  # w = 0: off, the recipe default
    # over the meniscus: the top is lowered by the relief where the femur caps the wedge
    R, PH = np.meshgrid(np.linspace(men.r_in, men.r_out, 9), np.linspace(*men.phi_range, 40))
    xm, zm = men.xz(R, PH)
    bot = men.bottom_y(xm, zm)
    h = men.wedge_height(xm, zm, R)
    fem = men.femur.lower_surface_y(xm, zm, men.flex, men.dy, offset=men.gap)
    assert np.allclose(men.top_y(xm, zm, R), bot + np.minimum(h, fem - bot), atol=1e-12)
    lowered = men.top_y(xm, zm, R) - on.top_y(xm, zm, R)
    ref = np.minimum(h, fem - bot) - np.minimum(h, fem - on.edge_relief(xm) - bot)
    assert np.allclose(lowered, ref, atol=1e-12) and lowered.max() > 0.5


def test_meniscal_horns_taper_to_their_tip_ratio():
    """The wedge height's horn factor 1 - (1 - ratio) S(1 - delta / taper), S(t) = 3t^2 - 2t^3
    (theory part G 2.4): the bundled knee's 25 deg / 0.6 give 0.6 at both tips (also a hair
    into the opening), 0.8 half-way, 1 from 25 deg on; off (taper 0) is 1 everywhere."""
    from dataclasses import replace

    from msfe.knee.build import shapes

    rec = load_recipe(COARSE)
    for side in ("medial", "lateral"):
        men = shapes(rec)[f"meniscus_{side}"]
        assert np.isclose(men.horn_taper, np.deg2rad(25.0)) and men.horn_ratio == 0.6
        a, b = men.phi_range
        d = np.deg2rad([-1e-9, 0.0, 12.5, 25.0, 60.0])
        ref = [0.6, 0.6, 0.8, 1.0, 1.0]
        for phi in (a + d, b - d):
            x, z = men.xz(0.5 * (men.r_in + men.r_out), phi)
            assert np.allclose(men.horn_factor(x, z), ref, rtol=0, atol=1e-12)
            assert np.all(replace(men, horn_taper=0.0).horn_factor(x, z) == 1.0)
        # the factor scales the linear wedge h(r)
        r = np.linspace(men.r_in, men.r_out, 5)
        x, z = men.xz(r, a)
        h = men.h_in + (men.h_out - men.h_in) * (r - men.r_in) / (men.r_out - men.r_in)
        assert np.allclose(men.wedge_height(x, z, r), 0.6 * h, rtol=0, atol=1e-12)


def test_condyle_outer_half_width_sets_the_cartilage_edges(coarse):
    """femur.condyle_outer_half_width: the condylar cartilage spans xc - hw .. xc + hw_o on
    each side (21 and 12 mm about xc = 22 in the default knee), the notch keeps 2 (xc - hw)."""
    rec = load_recipe(COARSE)
    xc, hw, ho = (rec[f"femur.{k}"] for k in ("condyle_centre_x", "condyle_half_width",
                                               "condyle_outer_half_width"))
    m = coarse.mesh
    for side, sgn in (("medial", 1.0), ("lateral", -1.0)):
        x = sgn * m.nodes[m.surface_node_set(f"femoral_articular_{side}"), 0]
        assert abs(x.max() - (xc + ho)) < 1e-9
    # below the trochlea the notch is free of cartilage
    F = m.nodes[m.node_sets["femoral_articular"]]
    distal = F[F[:, 1] < -20.0]  # distal condyles only (the trochlea starts at 20 deg)
    assert len(distal) > 10 and np.abs(distal[:, 0]).min() >= xc - hw - 1e-9
    assert ho > hw
