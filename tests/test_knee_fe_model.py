"""The coarse default knee as an FE Model under the bundled loads: everything sets up."""

import numpy as np
import pytest

from msfe.fe.system import System
from msfe.knee.build import build_knee
from msfe.knee.fe_model import CONTACT_PAIRS, knee_model
from msfe.knee.recipe import load_recipe
from msfe.loadhistory import LoadHistory
from msfe.studies.commands import DEFAULT_STUDY

FE_MODELS = DEFAULT_STUDY.parents[1]


@pytest.fixture(scope="module")
def model():
    knee = build_knee(load_recipe(FE_MODELS / "default_knee_coarse" / "knee.toml"))
    lh = LoadHistory.from_hdf5(FE_MODELS / "gait" / "default_loads.h5")
    return knee, knee_model(knee, lh)[0]


def test_knee_model_sets_up(model):
    knee, m = model
    assert [b.name for b in m.blocks] == list(knee.parts)
    assert {rp.name for rp in m.reference_points} == {"femur", "patella"}
    s = System(m)
    names = [i.name for i in s.interactions]
    assert [p[0] for p in CONTACT_PAIRS] == names[1:]
    lig = s.interactions[0]
    # rest length from the prestrain: L_initial = (1 + prestrain) L0, ACL 3 %, MCL 2 %
    pre = dict(zip([sp.name for sp in lig.springs], lig.L_init / lig.L0 - 1.0, strict=True))
    assert pre["ACL"] == pytest.approx(0.03) and pre["MCL"] == pytest.approx(0.02)
    assert pre["patellar_tendon"] == pytest.approx(0.0)
    # the tibial bone is fixed in all three directions
    tib = knee.mesh.node_sets["tibial_bone"]
    assert np.isin(3 * tib, s.fixed).all() and np.isin(3 * tib + 1, s.fixed).all()


def test_msfe_solve_settings_differ_from_the_exported_model_only_where_stated(model):
    """ramp_prestrain (msfe's own solve) softens the contact penalty to KNEE_PENALTY, stops
    the multiplier updates at KNEE_AL_TOL, and the knee's solver options extrapolate and
    relax the force tolerance after 9 iterations; the plain model (what the exporters write) keeps the
    Contact default, since CalculiX's penalty is not augmented."""
    from msfe.fe.contact import Contact
    from msfe.knee.fe_model import KNEE_AL_TOL, KNEE_OPTIONS, KNEE_PENALTY

    knee, plain = model
    lh = LoadHistory.from_hdf5(FE_MODELS / "gait" / "default_loads.h5")
    own, _ = knee_model(knee, lh, ramp_prestrain=True)
    default = Contact("x", slave="a", master="b").penalty
    assert {i.penalty for i in plain.interactions if isinstance(i, Contact)} == {default}
    assert {i.penalty for i in own.interactions if isinstance(i, Contact)} == {KNEE_PENALTY}
    assert KNEE_PENALTY < default and own.options.extrapolate and KNEE_OPTIONS.extrapolate
    al_default = Contact("x", slave="a", master="b").al_tol
    assert {i.al_tol for i in plain.interactions if isinstance(i, Contact)} == {al_default}
    assert {i.al_tol for i in own.interactions if isinstance(i, Contact)} == {KNEE_AL_TOL}
    assert own.options.rtol_late == 1e-3 and own.options.late_iters == 9
    assert own.options.force_scale == "load"


def test_menisci_and_tibiae_see_the_trochlear_cartilage_too(model):
    """At full extension (the 5 deg start pose turned back by 5 deg), the femur 0.3 mm down
    and slid 3 mm forward, the anterior menisci and tibiae meet the femoral cartilage in
    front of the line where the condylar zones end (theta_notch = 20 deg): 99 % of the
    meniscal and tibial contact nodes within 1 mm of the femoral cartilage find a master
    facet (the rest at the cartilage's outer edges); with the condyles alone as masters
    62 % did, and the trochlea went into the menisci unseen."""
    from scipy.spatial import cKDTree

    from msfe.fe.contact import Contact
    from msfe.fe.rigid import rotation

    knee, m = model
    s = System(m)
    x, _ = s.initial_state()
    mesh = knee.mesh
    fem = np.unique(mesh.elements[mesh.element_sets["femoral_cartilage"]])
    a = mesh.nodes[fem] - np.asarray(knee.reference_points["femur"])
    u = np.array([0.0, -0.3, 3.0]) + a @ rotation([np.deg2rad(5.0), 0.0, 0.0]).T - a
    x[(3 * fem[:, None] + np.arange(3)).ravel()] = u.ravel()
    xc = mesh.nodes + x[: 3 * mesh.n_nodes].reshape(-1, 3)
    F = xc[mesh.face_nodes("femoral_articular")]  # (nf, 4, 3), sampled 6 x 6 per face
    q = np.linspace(-1.0, 1.0, 6)
    S, T = (v.ravel() for v in np.meshgrid(q, q))
    N = 0.25 * np.stack([(1 - S) * (1 - T), (1 + S) * (1 - T), (1 + S) * (1 + T), (1 - S) * (1 + T)], 1)
    tree = cKDTree(np.einsum("qa,fak->fqk", N, F).reshape(-1, 3))
    near, found = 0, 0
    for inter in s.interactions:
        if not (isinstance(inter, Contact) and inter.name[:3] in ("tf_", "fm_")):
            continue
        g, _, _ = inter.nodal(s, x)
        close = tree.query(xc[inter.slave_nodes])[0] < 1.0
        near += int(close.sum())
        found += int(np.isfinite(g[close]).sum())
    assert near > 150 and found / near > 0.97, (found, near)


def test_prescribed_flexion_turns_the_femur_posteriorly(model):
    """The femur's rotation about x is minus the flexion change (a knee flexing by a turns
    the femur by Rx(-a) in the tibial frame: its y axis, toward the hip, tips posteriorly)."""
    knee, m = model
    lh = LoadHistory.from_hdf5(FE_MODELS / "gait" / "default_loads.h5")
    rx = [p for p in next(r for r in m.reference_points if r.name == "femur").prescribed
          if p.dof == "rx"][0]
    t_st = 0.2 + (lh.time - lh.time[0])
    want = -np.deg2rad(lh.flexion - knee.pose["flexion_deg"])
    got = np.array([rx.value * np.interp(t, rx.amplitude.time, rx.amplitude.value) for t in t_st])
    assert np.allclose(got, want, atol=1e-12)
    from msfe.fe.rigid import rotation

    assert (rotation([got[lh.flexion.argmax()], 0, 0]) @ [0, 1, 0])[2] < -0.3  # at 40 deg flexion
