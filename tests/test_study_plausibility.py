"""The default (coarse) study over the whole stance against the paper's normal-gait anchors
(Halonen et al. 2017): peak tibial contact pressure 12-15 MPa (13.0 MPa medial), cartilage
deformation 6-16 % of thickness, tibial load consistent with the LoadHistory. Our knee is
idealised and its material set the stated elastic one (no FRPVE values, docs/theory.md
part H), so the bands are wider than the paper's where the note explains why:
- the coarse knee's cartilage deforms by 23-33 % of its mean thickness: the elastic set's
  confined modulus E (1 - nu) / ((1 + nu)(1 - 2 nu)) = 57 MPa gives ~25 % at 14 MPa, where
  the paper's FRPVE cartilage, fluid-pressurised at gait rates, deforms 6-16 %;
- the applied loads, the tibial bone reaction, the ligament and horn springs' fixed ends
  and the dashpots balance to 1e-3 of the peak load (equilibrium of the whole model).
Runs the full coarse stance (~7 min on 2 cores)."""

import json

import h5py
import numpy as np
import pytest

from msfe.cli import main
from msfe.loadhistory import LoadHistory
from msfe.studies.commands import DEFAULT_STUDY

COARSE = DEFAULT_STUDY.parents[1] / "default_knee_coarse" / "study.toml"


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("coarse_study")
    assert main(["run", str(COARSE), "--out", str(out), "--jobs", "1", "--quiet"]) == 0
    return out


@pytest.mark.slow
def test_full_stance_pressures_and_load_sharing_are_plausible(study):
    from msfe.fe.springs import Fixed
    from msfe.knee.fe_model import knee_at_first_frame, knee_model

    s = json.loads((study / "summary.json").read_text())
    fe = s["trials"]["normal"]["fe"]
    assert fe["status"] == "done" and fe["frames_simulated"] == fe["frames_total"] == 80
    m = json.loads((study / "normal" / "metrics.json").read_text())["metrics"]
    over = m["peak_over_stance"]
    print("over stance:", {k: (round(v["peak_pressure"], 2), round(v["deformation_pct"], 1))
                           for k, v in over.items()},
          "at the peaks:", {k: (round(v["medial"]["peak_pressure"], 2),
                                round(v["lateral"]["peak_pressure"], 2))
                            for k, v in m["at_peaks"].items()})
    # the paper's 12-15 MPa (13.0 medial) with +-20 % for the idealised knee
    assert 10.0 < over["medial"]["peak_pressure"] < 18.0
    assert 8.0 < over["lateral"]["peak_pressure"] < 18.0
    # the paper's 6-16 %: the stated elastic set is softer (module docstring)
    assert 10.0 < max(over[k]["deformation_pct"] for k in ("medial", "lateral")) < 40.0
    # the femur's dashpots carry < 10 % of its antero-posterior load at both peaks (3.4 %,
    # 7.0 % measured; the internal-external moment's 23 % at the first peak is reported)
    st = m["stabilisation"]
    print("stabilisation shares:", st)
    assert st["AP"]["first"] < 0.10 and st["AP"]["second"] < 0.10
    # the tibial cartilage carries 90-120 % of the axial load at the two axial peaks: the
    # ligaments and the patellar tendon pull the femur onto the tibia, the quadriceps pull
    # lifts it, the horn springs take a share (measured 112 % / 107 % with the tapered
    # horns, 106 % / 98 % before); the shares are accounted for below
    for pk in m["at_peaks"].values():
        tib = pk["medial"]["reaction_y"] + pk["lateral"]["reaction_y"]
        assert 0.90 < tib / pk["axial_N"] < 1.20, (tib, pk["axial_N"])

    # equilibrium of the whole model: applied loads + tibial bone reaction + what the
    # springs' fixed ends pass on + dashpots = 0 (each spring's fixed end is its end b, on
    # which the ground pushes with +vector)
    with h5py.File(study / "normal" / "results.h5") as f:
        t = f["time"][()]
        bone = f["mesh/node_sets/tibial_bone"][()]
        R_tib = f["reaction"][:, bone, :3].sum(axis=1)
        vec = f["interactions/ligaments/vector"][()]
        damp = (f["interactions/femur_damping/force"][:, :3]
                + f["interactions/patella_damping/force"][:, :3])
    lh = LoadHistory.from_hdf5(study / "normal" / "loads.h5")
    knee = knee_at_first_frame(COARSE.parent / "knee.toml", lh)
    springs = knee_model(knee, lh, ramp_prestrain=True)[0].interactions[0].springs
    assert not any(isinstance(sp.a, Fixed) for sp in springs)
    fixed_b = np.array([isinstance(sp.b, Fixed) for sp in springs])
    t_lh = lh.time - lh.time[0] + 0.2  # the stance starts after the two 0.1 s steps
    st = t > 0.2 + 1e-9
    F = np.stack([np.interp(t, t_lh, lh.F_femur[:, k] + lh.F_patella[:, k]) for k in range(3)], 1)
    resid = F + R_tib + vec[:, fixed_b].sum(axis=1) - damp
    # to the Newton tolerance: 1e-4 of each increment's first residual (up to ~60 N near
    # toe-off, where the fast flexion starts increments far from equilibrium) or of the
    # joint reaction; measured at most 1.3 N, i.e. 5e-4 of the peak load
    err = np.linalg.norm(resid[st], axis=1)
    peak = float(np.linalg.norm(F[st], axis=1).max())
    print(f"equilibrium: largest |residual| {err.max():.3g} N, peak load {peak:.0f} N")
    assert err.max() < 1e-3 * peak

    # the check: the summed tibial reaction under the two plateaus (the report's
    # metric) equals the femoral axial force once the quadriceps pull on the patella, the
    # ligaments', tendon's and horn springs' vertical pulls and the dashpots are counted
    # (first peak: 2017 N axial, 2258 N tibial, shares -241 N)
    for pk in m["at_peaks"].values():
        i = int(pk["increment"])
        tib = pk["medial"]["reaction_y"] + pk["lateral"]["reaction_y"]
        axial = -float(np.interp(t[i], t_lh, lh.F_femur[:, 1]))
        shares = (float(np.interp(t[i], t_lh, lh.F_patella[:, 1]))
                  + vec[i, fixed_b, 1].sum() - damp[i, 1])
        print(f"t = {t[i]:.3f} s: tibial {tib:.0f} N, axial {axial:.0f} N, shares {shares:.0f} N")
        assert abs(tib - (axial - shares)) < 1e-3 * axial, (tib, axial, shares)  # 1e-4 measured
