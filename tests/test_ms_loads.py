"""Femoral/patellar loads: closed form (V14), Newton-Euler cross-check on gait2392."""

from pathlib import Path

import numpy as np
import pytest

from msfe.loadhistory import LoadHistory
from msfe.ms import frames as fr
from msfe.ms import loads as ld
from msfe.ms.commands import DEFAULT_LOADS, bundled_gait2392
from msfe.ms.io import opensim as osm
from msfe.verification.cases import v14_ms_freebody as v14


@pytest.fixture(scope="module")
def gait2392():
    files = bundled_gait2392()
    lh, d = ld.opensim_loads(**files)
    return lh, d, files


def test_v14_closed_form(tmp_path):
    res = v14.run(False, tmp_path)
    assert res.passed, [(c.quantity, c.error) for c in res.checks]
    assert all(c.error < 1e-12 for c in res.checks)
    assert (tmp_path / "figure.png").exists()


def test_v14_detects_a_wrong_term():
    Fe, Me = v14.expected(v14.synthetic(n=21))
    for key, factor in (("alpha", -1.0), ("omega", 1.1), ("aG", 0.0)):
        d = v14.synthetic(n=21)
        d[key] = factor * d[key]   # a wrong inertial term must show up
        F, M = v14.femoral_load_msfe(d)
        assert max(v14._rel(M, Me), v14._rel(F, Fe)) > 1e-6, key


def test_path_forces_skip_inactive_points():
    # straight path a -> b -> c with b inactive: the force at a points to c
    P = np.array([[[0.0, 0, 0], [0, 5, 0], [3, 4, 0]]])
    act = np.array([[True, False, True]])
    F = ld.path_forces_on_body(P, act, ["femur", "femur", "tibia"], np.array([10.0]), "femur")
    np.testing.assert_allclose(F[0, 0], [6.0, 8.0, 0.0])
    np.testing.assert_allclose(F[0, 1:], 0.0)
    F = ld.path_forces_on_body(P, act, ["femur", "femur", "tibia"], np.array([10.0]), "tibia")
    np.testing.assert_allclose(F[0, 2], [-6.0, -8.0, 0.0])


def test_body_motion_against_analytic():
    t = np.linspace(0, 1, 1001)
    th = 0.5 * np.sin(2 * np.pi * t)
    thd, thdd = np.pi * np.cos(2 * np.pi * t), -2 * np.pi**2 * np.sin(2 * np.pi * t)
    ax = np.array([0.0, 0.6, 0.8])
    R = fr.axis_rotation(ax, th)
    o = np.column_stack([t**3, 2 * t**2, -t])    # polynomial: reproduced exactly
    T = fr.compose(R, o)
    com = np.array([0.0, -200.0, 0.0])
    mo = ld.body_motion(t, T, com, t[5:-5])
    tt = t[5:-5]
    # analytic a_G = o'' + alpha x (R c) + w x (w x R c)
    w = thd[5:-5, None] * ax
    al = thdd[5:-5, None] * ax
    Rc = np.einsum("nij,j->ni", R[5:-5], com)
    aG = np.column_stack([6 * tt, 4 + 0 * tt, 0 * tt]) + np.cross(al, Rc) + np.cross(w, np.cross(w, Rc))
    np.testing.assert_allclose(mo["omega"], w, atol=1e-8 * np.abs(w).max())
    np.testing.assert_allclose(mo["alpha"], al, atol=1e-5 * np.abs(al).max())
    np.testing.assert_allclose(mo["acc"], aG, atol=1e-5 * np.abs(aG).max())


def test_newton_euler_cross_check_gait2392(gait2392):
    """Femoral free body (msfe) = - knee reaction on the femur (OpenSim JointReaction)."""
    lh, d, _ = gait2392
    Fk, Mk = d["knee_on_femur"]
    # the two routes differ only by the femur's accelerations (msfe: quintic splines of the
    # body pose; OpenSim: of the coordinates), whose inertial load is at most ~120 N here
    assert np.abs(lh.F_femur + Fk).max() < 1e-3 * np.abs(Fk).max()
    assert np.abs(lh.M_femur + Mk).max() < 5e-3 * np.abs(Mk).max()
    # and without the inertial term the check fails clearly: the terms matter
    Fg = d["free_body"].parts["gravity_inertia"][0]
    assert np.abs(Fg).max() > 100 * np.abs(lh.F_femur + Fk).max()


def test_peak_axial_against_joint_reaction(gait2392):
    lh, d, files = gait2392
    Fk, _ = d["knee_on_femur"]
    axial_jr = Fk[:, 1]          # knee reaction on the femur pushes toward the hip
    peak_msfe, peak_jr = lh.axial_force().max(), axial_jr.max()
    assert peak_msfe == pytest.approx(peak_jr, rel=1e-3)
    # magnitude of the reported knee reaction, from the file itself, in body weights
    jr = osm.read_sto(files["reactions"])
    F, _, _ = osm.read_joint_reaction(jr, "knee_r", "femur_r", "femur_r")
    bw = lh.body_weight
    assert np.linalg.norm(F, axis=1).max() / bw == pytest.approx(
        np.linalg.norm(lh.F_femur, axis=1).max() / bw, rel=2e-3)
    assert 3.0 < peak_msfe / bw < 4.5    # plausible: the paper's ~3.6 BW
    pk = lh.force_peaks()
    assert 10 < pk["first"][1] < 35 and 65 < pk["second"][1] < 90


def test_flexion_and_frames_gait2392(gait2392):
    lh, d, files = gait2392
    kin = osm.read_sto(files["kinematics"]).at(lh.time)
    np.testing.assert_allclose(lh.flexion, -kin.col("knee_angle_r"), atol=1e-9)
    # tibial FEA frame coincides with the femoral one at zero knee angle; origin in tibia
    P = lh.femur_pose
    np.testing.assert_allclose(np.swapaxes(P[:, :3, :3], 1, 2) @ P[:, :3, :3],
                               np.broadcast_to(np.eye(3), P[:, :3, :3].shape), atol=1e-12)
    # the femoral reference point stays within a few mm of the tibial origin (knee translations)
    assert np.abs(P[:, :3, 3]).max() < 30.0


def test_patella_from_quadriceps(gait2392):
    lh, d, files = gait2392
    assert "no patella" in lh.provenance["patella"]
    assert sorted(d["quadriceps"]) == ["rect_fem_r", "vas_int_r", "vas_lat_r", "vas_med_r"]
    so = osm.read_sto(files["forces"])
    total = sum(so.col(k) for k in d["quadriceps"])
    mag = np.linalg.norm(lh.F_patella, axis=1)
    assert np.all(mag <= total + 1e-9)          # vector sum of pulls <= sum of magnitudes
    assert np.all(mag >= 0.9 * total)           # nearly parallel lines of action
    assert np.all(lh.F_patella[:, 1] > 0)       # pulled toward the hip


def test_default_loads_bundled_match_regeneration(gait2392):
    lh, _, _ = gait2392
    ref = LoadHistory.from_hdf5(DEFAULT_LOADS)
    # the bundled file was made with other numpy/scipy builds: regenerated with numpy 2.4.6 /
    # scipy 1.17.1 it differs by up to 1.3e-10 relative (7.9e-9 N), so 1e-9 (a wrong
    # regeneration differs by whole newtons)
    for k in ("time", "F_femur", "M_femur", "F_patella", "M_patella", "flexion", "stance"):
        np.testing.assert_allclose(getattr(ref, k), getattr(lh, k), rtol=1e-9, atol=1e-6)
    csv = LoadHistory.from_csv(Path(DEFAULT_LOADS).with_suffix(".csv"))
    np.testing.assert_array_equal(csv.F_femur, ref.F_femur)


def test_bad_inputs(tmp_path):
    files = bundled_gait2392()
    so = osm.read_sto(files["forces"])
    keep = [i for i, c in enumerate(so.columns) if c != "vas_med_r"]
    bad = osm.Table("bad_force.sto", [so.columns[i] for i in keep], so.time, so.data[:, keep])
    with pytest.raises(KeyError, match="bad_force.sto.*vas_med_r"):
        ld.opensim_loads(files["model"], files["kinematics"], bad, files["reactions"])
    with pytest.raises(ValueError, match="do not overlap"):
        ld.opensim_loads(files["model"], files["kinematics"], files["forces"], files["reactions"],
                         times=np.array([2.5, 2.6]))
    with pytest.raises(ValueError, match="side"):
        ld.opensim_loads(files["model"], files["kinematics"], files["forces"], files["reactions"],
                         side="both")


def test_cli_loads_make_and_plot(tmp_path, capsys):
    from msfe.cli import main

    out = tmp_path / "loads.h5"
    assert main(["loads", "make", "-o", str(out)]) == 0
    regenerated = LoadHistory.from_hdf5(out)
    bundled = LoadHistory.from_hdf5(DEFAULT_LOADS)
    np.testing.assert_allclose(regenerated.F_femur, bundled.F_femur, rtol=1e-9, atol=1e-6)
    assert main(["loads", "plot", str(out.with_suffix(".csv")), "-o", str(tmp_path / "p.png")]) == 0
    assert (tmp_path / "p.png").stat().st_size > 10_000
    assert "BW" in capsys.readouterr().out


def test_patella_body_route():
    """A model with a patella body: the patellar load is the muscles' pull at the patella."""
    files = bundled_gait2392()
    m = osm.read_osim(files["model"])
    m.bodies["patella_r"] = osm.Body("patella_r", 0.0, np.zeros(3), np.zeros((3, 3)))
    m.joints["pf_r"] = osm.Joint("pf_r", "tibia_r", "patella_r",
                                 fr.compose(np.eye(3), np.array([60.0, -20.0, 5.0])), np.eye(4), [], [])
    m.muscles["vas_lat_r"][-1] = osm.PathPoint("vl_patella", "patella_r", "fixed", np.zeros(3))
    lh, d = ld.opensim_loads(m, files["kinematics"], files["forces"], files["reactions"])
    assert d["muscles_on_patella"] == ["vas_lat_r"] and "patella body" in lh.provenance["patella"]
    q = osm.coordinates_from_table(m, osm.read_sto(files["kinematics"]).at(lh.time))
    P, act, _ = osm.path_points_in_ground(m, "vas_lat_r", q, d["poses"])
    # closed form: previous active point of the last one, unit vector, tension, arm
    prev = np.array([max(i for i in range(4) if act[f, i]) for f in range(lh.n)])
    Pp = P[:, -1]
    u = P[np.arange(lh.n), prev] - Pp
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    F = osm.read_sto(files["forces"]).col("vas_lat_r")[:, None] * u
    r = d["T_femFEA"][:, :3, 3]
    Rt = np.swapaxes(d["T_tibFEA"][:, :3, :3], 1, 2)
    np.testing.assert_allclose(lh.F_patella, np.einsum("nij,nj->ni", Rt, F), atol=1e-9)
    np.testing.assert_allclose(lh.M_patella, np.einsum("nij,nj->ni", Rt, np.cross(Pp - r, F)), atol=1e-6)
