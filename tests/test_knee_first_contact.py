"""The coarse default knee's light-contact step (issue 4, "robust first contact").

Fast: the counter-loads of knee_model cancel the ligament prestrain loads exactly at the
open start pose (the System's spring and rigid-body assembly against the closed form
prestrain_loads, docs/theory.md C19). Slow: the whole first step converges without any
tuning, with contact in both tibial compartments and the femur, tibia and menisci in force
balance.
"""

import numpy as np
import pytest

from msfe.fe.system import System
from msfe.knee.build import build_knee
from msfe.knee.fe_model import first_step_only, horn_anchors, knee_model, prestrain_loads
from msfe.knee.recipe import load_recipe
from msfe.loadhistory import LoadHistory
from msfe.studies.commands import DEFAULT_STUDY

FE_MODELS = DEFAULT_STUDY.parents[1]


@pytest.fixture(scope="module")
def knee():
    return build_knee(load_recipe(FE_MODELS / "default_knee_coarse" / "knee.toml"))


@pytest.fixture(scope="module")
def loads():
    return LoadHistory.from_hdf5(FE_MODELS / "gait" / "default_loads.h5")


def test_counter_loads_cancel_the_prestrain(knee, loads):
    model, _ = knee_model(knee, loads, ramp_prestrain=True)
    s = System(model)
    x, hist = s.initial_state()
    ev = s.evaluate(x, x, hist, 1e-3, 0.0, want_K=False)
    R = s.reduced_residual(ev.R, x, 0.0)
    pre = prestrain_loads(knee, {sp.name: {"stiffness": sp.k, "prestrain": sp.prestrain}
                                 for sp in model.interactions[0].springs})
    femur = next(r for r in s.rigid.rps if r.name == "femur")
    # the uncancelled load is large (hundreds of N, N m) ...
    assert np.linalg.norm(pre["femur"][:3]) > 500.0
    assert np.linalg.norm(pre["femur"][3:]) > 5000.0
    # ... and the counter-load cancels it on every load-controlled DOF of the femur
    # (rx, the prescribed flexion, is a reaction)
    free = [0, 1, 2, 4, 5]
    assert np.abs(R[femur.dof0 + np.array(free)]).max() < 1e-9 * np.abs(pre["femur"]).max()
    # nothing else is loaded at t = 0 either
    assert np.linalg.norm(R) < 1e-9 * np.linalg.norm(pre["femur"])


def test_first_step_only_holds_the_patella(knee, loads):
    model, _ = knee_model(knee, loads, ramp_prestrain=True)
    m1 = first_step_only(model)
    assert [st.name for st in m1.steps] == ["contact"]
    pat = next(r for r in m1.reference_points if r.name == "patella")
    assert sorted(p.dof for p in pat.prescribed) == sorted(["ux", "uy", "uz", "rx", "ry", "rz"])
    assert all(p.until is None for p in pat.prescribed) and not pat.loads
    # the full model releases the patella at the end of the first step
    full = next(r for r in model.reference_points if r.name == "patella")
    assert all(p.until == model.steps[0].t_end for p in full.prescribed)
    assert len(full.loads) == 6


def _ligament_forces(knee, res, k):
    """Force (N) of the ligaments on the femur at increment k, from the written spring
    forces and the reference points' written motion."""
    def at(body, P):
        g = res["rigid"][body]
        X0 = np.asarray(knee.reference_points[body], float)
        return X0 + g["u"][k] + g["R"][k] @ (np.asarray(P, float) - X0)

    F = np.zeros(3)
    N = res["interactions"]["ligaments"]["force"][k]
    for i, ends in enumerate(knee.ligaments.values()):
        (ba, pa), (bb, pb) = ends.items()
        xa = at(ba, pa) if ba in ("femur", "patella") else np.asarray(pa, float)
        xb = at(bb, pb) if bb in ("femur", "patella") else np.asarray(pb, float)
        n = (xb - xa) / np.linalg.norm(xb - xa)
        F += N[i] * n * ((ba == "femur") - (bb == "femur"))
    return F


@pytest.mark.slow
def test_light_contact_step_converges(knee, loads, tmp_path):
    from msfe.fe.results import read_results
    from msfe.fe.solver import solve

    model, _ = knee_model(knee, loads, ramp_prestrain=True)
    model = first_step_only(model)
    out = tmp_path / "contact.h5"
    summary = solve(model, str(out))  # default options: no tuning
    res = read_results(out)
    k = -1
    assert res["time"][k] == pytest.approx(model.steps[0].t_end)
    inter = res["interactions"]
    # contact in both tibial compartments (femur or meniscus on the tibial cartilage)
    for side in ("medial", "lateral"):
        f = inter[f"tf_{side}"]["force"][k] - inter[f"mt_{side}"]["force"][k]  # on the tibia
        area = inter[f"tf_{side}"]["area"][k][0] + inter[f"mt_{side}"]["area"][k][0]
        assert f[1] < -20.0 and area > 10.0, side  # the tibia is pushed down (-y)
    # femur: applied load (the light force; the counter-loads have faded) + ligaments +
    # contact on its surfaces; its forces are load-controlled (no reaction)
    fem = res["rigid"]["femur"]
    assert fem["load"][k][:3] == pytest.approx([0.0, -20.0, 0.0], abs=1e-9)
    F_lig = _ligament_forces(knee, res, k)
    F_con = -sum(inter[p]["force"][k] for p in ("tf_medial", "tf_lateral", "fm_medial",
                                                  "fm_lateral", "pf"))
    total = np.linalg.norm(F_lig)
    # the prestrain load (940 N at the open pose, C19) relaxes as the femur settles by the
    # gap and the cartilage compression (~0.5 mm at a few hundred N/mm), carried by contact
    assert total > 300.0
    assert np.linalg.norm(fem["load"][k][:3] + F_lig + F_con) < 0.02 * total
    # tibia: its bone reactions balance the contact forces on its two cartilage layers
    R_tib = res["reaction"][k][res["node_sets"]["tibial_bone"], :3].sum(axis=0)
    # (the tibia is the master of the meniscotibial pairs: it takes minus their force)
    F_tib = sum(inter[p]["force"][k] for p in ("tf_medial", "tf_lateral")) - \
        sum(inter[p]["force"][k] for p in ("mt_medial", "mt_lateral"))
    assert np.linalg.norm(R_tib + F_tib) < 0.01 * np.linalg.norm(F_tib)
    # menisci: femoral contact + tibial contact (the meniscus is the slave of both) + horns
    N = inter["ligaments"]["force"][k]
    x = res["mesh"]["nodes"] + res["u"][k]
    for side in ("medial", "lateral"):
        i = len(knee.ligaments)  # the horn springs follow the ligaments, node by node
        F = inter[f"fm_{side}"]["force"][k] + inter[f"mt_{side}"]["force"][k]
        scale = np.linalg.norm(inter[f"fm_{side}"]["force"][k]) + 1.0
        for hname, h in knee.meniscal_horns.items():
            for nid in knee.mesh.node_sets[h["node_set"]]:
                for P in horn_anchors(knee.mesh.nodes[nid], h["tibia"]):  # 3 per node
                    if side in hname:
                        d = P - x[nid]
                        F += N[i] * d / np.linalg.norm(d)
                    i += 1
        assert np.linalg.norm(F) < 0.02 * scale, side
    assert summary.increments < 400
