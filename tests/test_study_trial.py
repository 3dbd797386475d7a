"""post_trial on a real results file: the ramped linear contact patch of test_post with its
lower block named as the knee's medial tibial cartilage."""

import json

import h5py
import numpy as np
import pytest

from msfe.loadhistory import LoadHistory
from msfe.studies.trial import XDMF_FILE, post_trial
from test_post import _ramped_blocks


def test_post_trial_writes_metrics_figures_and_xdmf(tmp_path):
    P = 0.1
    res = tmp_path / "results.h5"
    _ramped_blocks(res, P=P, knee_names=True)
    n = 4
    F = np.zeros((n, 3))
    F[:, 1] = -np.array([100.0, 300.0, 400.0, 200.0])
    z = np.zeros((n, 3))
    lh = LoadHistory(time=0.25 * np.arange(n), stance=np.linspace(0, 100, n),
                     flexion=np.zeros(n), F_femur=F, M_femur=z, F_patella=z, M_patella=z)
    th = {f"tibial_cartilage_{s}": {"mean": 0.5} for s in ("medial", "lateral")}
    r = post_trial(res, tmp_path, th, lh, t_stance0=0.25, title="patch")
    m = r["metrics"]
    assert "lateral" not in m  # the patch has the medial compartment only
    assert m["at_peaks"]["first"]["medial"]["mean_pressure"] == pytest.approx(0.5 * P, rel=0.02)
    assert m["at_peaks"]["second"]["medial"]["reaction_y"] == pytest.approx(0.75 * P, rel=1e-6)
    assert m["fe_medial_force"]["impulse_Ns"] == pytest.approx(P * (1 - 0.25**2) / 2, rel=1e-6)
    json.dumps(m)  # plain data for metrics.json
    for key in ("pressure_maps", "metric_curves"):
        assert r["files"][key].endswith(".png")
    # the XDMF series: one time per increment, its heavy data beside it (not results.h5)
    assert r["files"]["xdmf"].endswith(XDMF_FILE)
    import meshio

    with meshio.xdmf.TimeSeriesReader(r["files"]["xdmf"]) as rd:
        rd.read_points_cells()
        t, pd, _ = rd.read_data(rd.num_steps - 1)
        assert rd.num_steps == 4 and t == pytest.approx(1.0)
    with h5py.File(res) as g:
        np.testing.assert_array_equal(pd["u"], g["u"][-1])


def test_metrics_table_of_the_report(tmp_path):
    from msfe.studies.report import metrics_table

    res = tmp_path / "results.h5"
    _ramped_blocks(res, P=0.1, knee_names=True)
    n = 4
    F = np.zeros((n, 3))
    F[:, 1] = -np.array([100.0, 300.0, 200.0, 400.0])
    z = np.zeros((n, 3))
    lh = LoadHistory(time=0.25 * np.arange(n), stance=np.linspace(0, 100, n),
                     flexion=np.zeros(n), F_femur=F, M_femur=z, F_patella=z, M_patella=z)
    th = {f"tibial_cartilage_{s}": {"mean": 0.5} for s in ("medial", "lateral")}
    # the stance starts at t = 0.5: frames 0, 1, 2 are run, the second peak (frame 3) is not
    m = post_trial(res, tmp_path, th, lh, t_stance0=0.5)["metrics"]
    rows = metrics_table(m)
    assert rows[0] == "| metric | medial at first peak | medial at second peak | medial max over stance |"
    react = next(r for r in rows if r.startswith("| reaction_y (N)"))
    # plateau reaction P t: 0.075 N at the first peak (t = 0.75), n/a at the second, max 0.1
    assert react == "| reaction_y (N) | 0.075 | n/a | 0.1 |"


def test_stabilisation_shares_of_the_femur(tmp_path):
    """Damping force over the applied component, with the applied floored at 20 % of its
    stance maximum; at the peaks; moments reported in N m; None without damping output."""
    from msfe.post.stance import stabilisation_shares

    n = 5
    t_lh = 0.1 * np.arange(n)
    F = np.zeros((n, 3))
    F[:, 1] = -np.array([100.0, 500.0, 300.0, 600.0, 100.0])
    F[:, 2] = [0.0, 50.0, 100.0, -200.0, 10.0]
    M = np.zeros((n, 3))
    M[:, 1] = 1e3 * np.array([1.0, 2.0, 4.0, -2.0, 0.5])
    z = np.zeros((n, 3))
    lh = LoadHistory(time=t_lh, stance=np.linspace(0, 100, n), flexion=np.zeros(n),
                     F_femur=F, M_femur=M, F_patella=z, M_patella=z)
    res = tmp_path / "r.h5"
    t0 = 0.2
    d = np.zeros((n + 1, 6))
    d[1:, 2] = [4.0, 10.0, 20.0, 8.0, 30.0]  # AP
    d[1:, 4] = 1e3 * np.array([0.1, 0.2, 0.2, 0.4, 0.05])  # IE, N mm
    with h5py.File(res, "w") as f:
        f["time"] = np.concatenate([[0.1], t0 + t_lh])  # one preparatory increment
        f["interactions/femur_damping/force"] = d
    st = stabilisation_shares(res, lh, t0)
    ap = np.array([4.0, 10.0, 20.0, 8.0, 30.0]) / np.maximum(np.abs(F[:, 2]), 40.0)
    assert st["AP"]["max"] == pytest.approx(30.0)
    assert st["AP"]["max_share"] == pytest.approx(ap.max())
    peaks = lh.force_peaks()
    assert st["AP"]["first"] == pytest.approx(ap[peaks["first"][0]])
    assert st["AP"]["second"] == pytest.approx(ap[peaks["second"][0]])
    ie = np.array([0.1, 0.2, 0.2, 0.4, 0.05]) / np.maximum(np.abs(M[:, 1]) / 1e3, 0.8)
    assert st["IE"]["max"] == pytest.approx(0.4) and st["IE"]["max_share"] == pytest.approx(ie.max())
    with h5py.File(tmp_path / "none.h5", "w") as f:
        f["time"] = t0 + t_lh
    assert stabilisation_shares(tmp_path / "none.h5", lh, t0) is None
