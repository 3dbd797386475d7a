"""A knee model from STL surfaces and landmarks (msfe.knee.stl_knee), checked by a round
trip: the coarse parametric knee's six parts written as closed STL surfaces in a made-up
scan frame (rotated and moved), with its landmarks, meshed again by the STL route and
compared with the parametric knee: geometry, frames, attachments and the FE solution of
the light-contact and first-frame steps."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from msfe.knee.stl import StlError

ROOT = Path(__file__).resolve().parents[1]
RECIPE = ROOT / "fe_models" / "default_knee_coarse" / "knee.toml"
LOADS = ROOT / "fe_models" / "gait" / "default_loads.h5"
A = np.deg2rad(20.0)
# scan frame: X_scan = RS X + TS (the parametric geometry frame turned and moved)
RS = np.array([[np.cos(A), 0, np.sin(A)], [0, 1, 0], [-np.sin(A), 0, np.cos(A)]]) @ \
    np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
TS = np.array([12.0, -40.0, 300.0])


def _scan(p):
    return RS @ np.asarray(p, float) + TS


def write_round_trip(out: Path, knee_table: bool = True) -> Path:
    """The coarse parametric knee (recipe start pose, 5 deg) as STL surfaces + spec in the
    scan frame; without its [knee] table if asked."""
    import tomllib

    import trimesh

    from msfe.knee.stl_knee import write_stl_spec

    spec = write_stl_spec(RECIPE, out, transform=(RS, TS))
    for p in out.glob("*.stl"):
        assert trimesh.load(str(p), force="mesh").is_watertight, p
    if not knee_table:
        text = spec.read_text()
        spec.write_text(text[:text.index("[knee]")])
        assert "knee" not in tomllib.loads(spec.read_text())
    return spec


@pytest.fixture(scope="module")
def spec(tmp_path_factory):
    return write_round_trip(tmp_path_factory.mktemp("stl_knee"))


@pytest.fixture(scope="module")
def parametric():
    from msfe.knee.fe_model import knee_from_file

    return knee_from_file(RECIPE)


def test_round_trip_geometry_frames_and_attachments(spec, parametric):
    """Everything lands where the parametric knee has it: the tibial FEA frame of the
    scan is the parametric one moved down by the femur's start lift (both frames' origin
    is the epicondyle midpoint at the imaged pose), the ligament and horn points to 1e-6 mm
    after that shift, the parts' extents within 0.6 mm, volumes within 5 % (measured -1.0 %
    femur to -3.7 % patella: the STL route trims the rim where it is thinner than t_min on
    its 2.6-3.4 mm grid), and the start gap is met."""
    from msfe.fe.mesh import element_jacobians
    from msfe.knee.stl_knee import knee_from_spec

    k = knee_from_spec(spec)
    p = parametric
    shift = p.frames["femur"][0]  # (0, femur_dy, 0) of the parametric build
    assert k.pose["flexion_deg"] == 5.0 and k.pose["gap"] == 0.3
    # the scan's femur already sits at the parametric start gap (plus the menisci's hair)
    assert abs(k.pose["femur_dy"]) < 0.05
    lift = k.reference_points["femur"]
    assert np.allclose(k.reference_points["patella"], lift)
    for name, ends in p.ligaments.items():
        for b, pt in ends.items():
            mine = k.ligaments[name][b] + shift - (lift if b in ("femur", "patella") else 0)
            assert np.allclose(mine, pt, atol=1e-6), (name, b)
    assert np.allclose(k.load_points["patella"] + shift - lift, p.load_points["patella"], atol=1e-6)
    for h, v in p.meniscal_horns.items():
        assert np.allclose(k.meniscal_horns[h]["tibia"] + shift, v["tibia"], atol=1e-6)
        assert len(k.mesh.node_sets[h]) >= 10
    Jk = element_jacobians(k.mesh.nodes, k.mesh.elements)[:, :8].sum(axis=1)
    Jp = element_jacobians(p.mesh.nodes, p.mesh.elements)[:, :8].sum(axis=1)
    for part in p.parts:
        mv = lift if part in ("femoral_cartilage", "patellar_cartilage") else 0.0
        if part.startswith("meniscus"):
            mv = k.pose[f"{part}_lift"] * np.array([0, 1.0, 0])
        X = k.mesh.nodes[k.mesh.node_sets[part]] + shift - mv
        Y = p.mesh.nodes[p.mesh.node_sets[part]]
        assert np.abs(X.min(0) - Y.min(0)).max() < 0.6, part
        assert np.abs(X.max(0) - Y.max(0)).max() < 0.6, part
        vk, vp = Jk[k.mesh.element_sets[part]].sum(), Jp[p.mesh.element_sets[part]].sum()
        print(part, f"volume {vk / vp - 1:+.2%}")
        assert vk == pytest.approx(vp, rel=0.05), part
    # the tibial frame in the scan: axes RS, origin the femur's start position
    o, Rt = k.frames["tibial_fea_in_geometry"]
    assert np.allclose(Rt, RS, atol=1e-9)
    assert np.allclose(o, _scan(shift), atol=1e-9)
    for s in ("tibial_bone", "femoral_bone", "patellar_bone"):
        assert len(k.mesh.node_sets[s])
    assert 0 < len(k.mesh.surfaces["femoral_articular_trochlea"]) < len(k.mesh.surfaces["femoral_articular"])


def test_the_femur_turns_to_the_requested_flexion(spec):
    """At 25 deg the femur and patella are the parametric knee's at 25 deg relative to the
    femoral origin (the rotation's sense and centre), the tibia and menisci unmoved."""
    from msfe.knee.fe_model import knee_from_file
    from msfe.knee.stl_knee import knee_from_spec

    k5, k25 = knee_from_spec(spec), knee_from_spec(spec, 25.0)
    p25 = knee_from_file(RECIPE, 25.0)
    assert k25.pose["flexion_deg"] == 25.0 and k25.pose["imaged_flexion_deg"] == 5.0
    for part in ("femoral_cartilage", "patellar_cartilage"):
        X = k25.mesh.nodes[k25.mesh.node_sets[part]] - k25.reference_points["femur"]
        Y = p25.mesh.nodes[p25.mesh.node_sets[part]] - p25.reference_points["femur"]
        assert np.abs(X.min(0) - Y.min(0)).max() < 0.6, part
        assert np.abs(X.max(0) - Y.max(0)).max() < 0.6, part
    tib = k5.mesh.node_sets["tibial_cartilage_medial"]
    assert np.array_equal(k5.mesh.nodes[tib], k25.mesh.nodes[tib])
    # the gap is met again at the new pose
    assert k25.pose["gap"] == 0.3 and k25.pose["femur_dy"] != k5.pose["femur_dy"]


def test_round_trip_knee_carries_the_first_frame_as_the_parametric_one(spec):
    """The light-contact and first-frame steps on both knees (the study's set-up): at the
    first stance frame the tibial reaction of each plateau, its contact area and peak
    pressure agree within 10 % and 12 % (the STL route remeshes: femur 3.4 mm, menisci 1 mm
    facets, against the parametric mesh's own; measured: reactions +6-8 %, peaks -4 / -8 %,
    areas -6 / -14 %; with the tapered horns (session 22) reactions +3.4 / +1.3 %, peaks
    -1.5 / -10.0 %, areas -0.2 / -9.8 %: a peak is one node's value, the most sensitive of
    the three to the remeshing; the menisci, slaves of the meniscotibial pairs, count their nodes with
    p > 0.01 MPa, and the edge ring of their footprint is one facet wide, 1 mm in the STL
    route against ~2 mm; the parametric lateral area also moves by 4 % with the Newton
    rule that accepts the state (282 mm^2 with late_on_stall, 293 without), so the areas
    are held to 15 %; with the tibia as their slave (before session 19) they agreed to 1 %)."""
    from msfe.fe.solver import solve
    from msfe.knee.fe_model import CONTACT_PAIRS, DAMPING, knee_at_first_frame, knee_model
    from msfe.post.stance import tibial_compartments
    from msfe.post.tibial import tibial_metrics
    from msfe.studies.trial import cut_stance, read_loads

    full = read_loads(LOADS)
    lh = cut_stance(full, 2)
    out = {}
    for which, src in (("parametric", RECIPE), ("stl", spec)):
        knee = knee_at_first_frame(src, full)
        model, _ = knee_model(knee, lh, ramp_prestrain=True, damping=DAMPING)
        model = dataclasses.replace(model, steps=model.steps[:2])
        res = spec.parent / f"{which}.h5"
        solve(model, str(res))
        m = tibial_metrics(res, tibial_compartments(knee.thickness, CONTACT_PAIRS))
        out[which] = {s: {k: float(m[s][k][-1]) for k in ("peak_pressure", "contact_area",
                                                          "reaction_y")}
                      for s in ("medial", "lateral")}
    print(out)
    for side in ("medial", "lateral"):
        for key in ("peak_pressure", "contact_area", "reaction_y"):
            tol = {"contact_area": 0.15, "peak_pressure": 0.12}.get(key, 0.10)
            assert out["stl"][side][key] == pytest.approx(out["parametric"][side][key], rel=tol), \
                (side, key)


def test_an_incomplete_spec_is_refused_with_the_fix(tmp_path):
    from msfe.knee.stl_knee import check_knee_table, knee_from_spec

    spec = write_round_trip(tmp_path / "a", knee_table=False)
    with pytest.raises(StlError, match=r"needs a \[knee\] table with the ligament"):
        knee_from_spec(spec)
    import tomllib

    d = tomllib.loads((ROOT / "fe_models" / "knee_healthy_smith2019" / "stl.toml").read_text())
    with pytest.raises(StlError, match=r"no \['femoral_cartilage'\]"):
        check_knee_table("smith", d)
    d = tomllib.loads(write_round_trip(tmp_path / "b").read_text())
    del d["knee"]["meniscal_horns"]["meniscus_lateral"]
    with pytest.raises(StlError, match=r"meniscal_horns.meniscus_lateral\] needs anterior"):
        check_knee_table("x", d)
    d["knee"]["meniscal_horns"]["meniscus_lateral"] = {"anterior": [0, 0, 0], "posterior": [0, 0]}
    with pytest.raises(StlError, match=r"posterior = \[0, 0\]: give a point"):
        check_knee_table("x", d)
    d["knee"]["ligaments"]["ACL"] = {"femur": [0.0, 0, 0], "fibula": [1.0, 0, 0]}
    with pytest.raises(StlError, match="ACL"):
        check_knee_table("x", d)
    d["knee"]["colour"] = "red"
    with pytest.raises(StlError, match=r"unknown key\(s\) \['colour'\]"):
        check_knee_table("x", d)


def test_a_cohort_takes_an_stl_knee_subject(tmp_path, parametric):
    """A cohort with a parametric and an STL subject: load_study accepts the complete spec,
    the knee stage builds and writes both, and the STL subject's two-point medial force
    uses its own tibial contact points (the parametric ones, moved by the start lift,
    within 0.5 mm)."""
    from msfe.studies.study import load_study, run_study

    spec = write_round_trip(tmp_path / "k")
    f = tmp_path / "study.toml"
    f.write_text(f'[study]\nname = "s"\nreference = "normal"\nout = "out"\n'
                 f'[[subjects]]\nname = "p"\nknee = "{RECIPE}"\n'
                 f'[[subjects.trials]]\nname = "normal"\nloads = "{LOADS}"\n'
                 f'[[subjects]]\nname = "s"\nknee = "{spec}"\n'
                 f'[[subjects.trials]]\nname = "normal"\nloads = "{LOADS}"\n'
                 '[options]\nfe = false\n')
    summary = run_study(load_study(f), progress=lambda s: None)
    kp, ks = summary["subjects"]["p"]["knee"], summary["subjects"]["s"]["knee"]
    assert ks["name"] == "default_knee_coarse_stl" and ks["elements"] > 3000
    assert Path(ks["files"]["h5"]).exists()
    shift = parametric.frames["femur"][0]
    for side in ("medial", "lateral"):
        d = np.asarray(ks["contact_points"][side]) + shift - np.asarray(kp["contact_points"][side])
        assert np.abs(d).max() < 0.5, side
    fs = summary["subjects"]["s"]["trials"]["normal"]["medial_force_loads"]["peak_N"]
    fp = summary["subjects"]["p"]["trials"]["normal"]["medial_force_loads"]["peak_N"]
    assert fs == pytest.approx(fp, rel=0.02)


def test_mesh_and_export_commands_take_an_stl_knee(spec, tmp_path, capsys):
    """`msfe mesh RECIPE --stl` writes the parts and a complete spec (in the knee's own
    frame), `msfe mesh --from-stl` the knee with its landmarks when the spec has [knee];
    `msfe export` writes its Abaqus deck with the seven ligaments and seven contact pairs,
    and its CalculiX deck with each meniscus's hoop orthotropy about its own axis."""
    import h5py

    from msfe.cli import main

    assert main(["mesh", str(RECIPE), "--out", str(tmp_path / "r"), "--stl"]) == 0
    assert (tmp_path / "r" / "stl" / "knee_stl.toml").exists()
    assert len(list((tmp_path / "r" / "stl").glob("*.stl"))) == 6
    assert main(["mesh", "--out", str(tmp_path / "x"), "--stl", "--from-stl", str(spec)]) == 2
    assert main(["mesh", "--from-stl", str(tmp_path / "r" / "stl" / "knee_stl.toml"),
                 "--out", str(tmp_path / "m")]) == 0
    assert "knee model default_knee_coarse_stl ([knee] table)" in capsys.readouterr().out
    with h5py.File(tmp_path / "m" / "knee.h5") as f:
        assert sorted(f["knee/ligaments"]) == ["ACL", "LCL", "LPFL", "MCL", "MPFL", "PCL",
                                               "patellar_tendon"]
        assert len(f["knee/meniscal_horns"]) == 4
    deck = tmp_path / "knee.inp"
    assert main(["export", str(spec), "--loads", str(LOADS), "--format", "abaqus",
                 "--out", str(deck)]) == 0
    text = deck.read_text()
    for lig in ("ACL", "PCL", "MCL", "LCL", "MPFL", "LPFL", "patellar_tendon"):
        assert f"ELSET=SPR_ligaments_{lig}\n" in text
    assert text.count("*CONTACT PAIR") == 7
    # the CalculiX flavour's hoop-orthotropic menisci: the cylindrical orientation's axis is
    # the normal of each meniscus's fitted plane (the STL route's strip lies in it; tilted
    # ~5-10 deg here by the plateau's slope), found again from the circumferential field
    from msfe.knee.stl import build_from_spec
    from msfe.knee.stl_knee import knee_from_spec

    assert main(["export", str(spec), "--loads", str(LOADS), "--format", "abaqus",
                 "--flavour", "calculix", "--out", str(tmp_path / "c.inp")]) == 0
    lines = (tmp_path / "c.inp").read_text().splitlines()
    R_tib = knee_from_spec(spec).frames["tibial_fea_in_geometry"][1]
    parts = build_from_spec(spec).parts
    for side in ("medial", "lateral"):
        i = lines.index(f"*ORIENTATION, NAME=HOOP_meniscus_{side}, SYSTEM=CYLINDRICAL")
        ab = np.array([float(v) for v in lines[i + 1].split(",")])
        d = ab[3:] - ab[:3]
        n = R_tib.T @ parts[f"meniscus_{side}"].projection.n
        assert abs(abs(d @ n) - 1.0) < 1e-9, side
        assert np.degrees(np.arccos(abs(n[1]))) > 2.0  # tilted: not the vertical axis
