"""One trial's tibial metrics over its stance phase and at the two axial force peaks.

The knee model's time runs 0 .. T1 (light contact), T1 .. T2 (first frame), then the
stance from T2 at the LoadHistory's own time scale (msfe.knee.fe_model): an increment at
model time t >= T2 is the LoadHistory time t_h = time[0] + (t - T2). Stance percent is
interpolated from the LoadHistory at t_h (docs/theory.md part I, S1).
"""

from __future__ import annotations

import numpy as np

from msfe.post.tibial import Compartment, tibial_metrics

METRICS = {  # name -> unit, in the order of the figures and tables
    "peak_pressure": "MPa",
    "mean_pressure": "MPa",
    "contact_area": "mm^2",
    "max_principal_stress": "MPa",
    "max_principal_strain": "-",
    "max_fibril_strain": "-",  # primary fibrils at the surface; NaN without fibrils
    "surface_fluid_pressure": "MPa",
    "reaction_y": "N",
    "deformation_pct": "%",
}
SIDES = ("medial", "lateral")


def tibial_compartments(thickness: dict, pairs) -> list[Compartment]:
    """The knee's two tibial compartments (msfe.knee.build names) with the contact pairs
    (name, slave, master) whose slave or master is their articular surface; thickness:
    KneeModel.thickness (mean used)."""
    out = []
    for side in SIDES:
        surf = f"tibial_articular_{side}"
        out.append(Compartment(
            side, f"tibial_cartilage_{side}", surf, f"tibial_bone_{side}",
            [name for name, slave, _ in pairs if slave == surf],
            thickness=float(thickness[f"tibial_cartilage_{side}"]["mean"]),
            master_pairs=tuple(name for name, _, master in pairs if master == surf)))
    return out


def model_time(loads, t_stance0: float, index) -> np.ndarray:
    """Model time of LoadHistory frame(s) `index`."""
    return t_stance0 + (loads.time[index] - loads.time[0])


def peak_increments(ts, loads, t_stance0: float, peaks: dict) -> dict:
    """{peak key: index into the stance increment times ts nearest to that LoadHistory
    frame, or None when none lies within half a frame spacing of it (not reached)}."""
    spacing = float(np.min(np.diff(loads.time))) if loads.n > 1 else np.inf
    out = {}
    for key, (i, _, _) in peaks.items():
        tp = float(model_time(loads, t_stance0, i))
        j = int(np.argmin(np.abs(ts - tp))) if len(ts) else -1
        out[key] = None if j < 0 or abs(ts[j] - tp) > 0.5 * spacing else j
    return out


def stance_metrics(results_path, compartments: list[Compartment], loads, t_stance0: float,
                   peaks: dict | None = None) -> dict:
    """Metric series over the stance increments of a results file and their values at the
    axial force peaks.

    loads: the trial's LoadHistory (full stance; the run may cover only its start);
    peaks: LoadHistory.force_peaks() of it (computed when None). A peak the run did not
    reach (no stance increment within half a frame spacing of it) is None.

    Returns {"time", "stance_pct": lists over stance increments, "medial"/"lateral":
    {metric: list}, "peak_over_stance": {side: {metric: max}}, "at_peaks": {"first" |
    "second": None | {"frame", "stance_pct", "axial_N", "time", "increment",
    side: {metric: value}}}, "fe_medial_force": None | {"peak_N", "impulse_Ns"}} and, not
    JSON, "_fields": {side: (node ids, (n_stance, n_nodes) pressure)}.
    """
    m = tibial_metrics(results_path, compartments)
    t = m["time"]
    sel = np.flatnonzero(t >= t_stance0 - 1e-9)
    ts = t[sel]
    pct = np.interp(loads.time[0] + (ts - t_stance0), loads.time, loads.stance)
    out = {"time": ts.tolist(), "stance_pct": pct.tolist()}
    peaks = peaks or loads.force_peaks()
    at = peak_increments(ts, loads, t_stance0, peaks)
    out["at_peaks"] = {}
    for key, (i, sp, fa) in peaks.items():
        j = at[key]
        if j is None:
            out["at_peaks"][key] = None
            continue
        rec = {"frame": int(i), "stance_pct": float(sp), "axial_N": float(fa),
               "time": float(ts[j]), "increment": int(sel[j])}
        for side in m:
            if side != "time":
                rec[side] = {k: float(m[side][k][sel[j]]) for k in METRICS}
        out["at_peaks"][key] = rec
    out["peak_over_stance"] = {}
    out["_fields"] = {}
    for side in m:
        if side == "time":
            continue
        out[side] = {k: m[side][k][sel].tolist() for k in METRICS}
        out["peak_over_stance"][side] = {
            k: (float(np.max(m[side][k][sel])) if len(sel) else None) for k in METRICS}
        out["_fields"][side] = (m[side]["pressure_nodes"], m[side]["pressure_field"][sel])
    med = m.get("medial")
    out["fe_medial_force"] = None
    if med is not None and len(sel) >= 2:
        f = med["reaction_y"][sel]
        out["fe_medial_force"] = {"peak_N": float(f.max()), "impulse_Ns": float(np.trapezoid(f, ts))}
    return out


# the femur's load-controlled components and their DOF in the damping output (u x, y, z,
# rotation x, y, z): what the LoadHistory applies to each
STABILISED = {"ML": ("F_femur", 0, 0), "axial": ("F_femur", 1, 1), "AP": ("F_femur", 2, 2),
              "IE": ("M_femur", 1, 4), "VV": ("M_femur", 2, 5)}


def stabilisation_shares(results_path, loads, t_stance0: float, peaks: dict | None = None,
                         floor: float = 0.2) -> dict | None:
    """How much of the femur's applied load the viscous stabilisation (theory C21, the
    dashpots on the load-controlled DOFs) carries over the stance, per component:
    {component: {"max": largest |damping| (N or N m), "max_share": largest |damping| /
    max(|applied|, floor * its stance maximum), "first"/"second": that share at the axial
    force peaks (None when not reached)}}; None without damping output. The floor keeps the
    share finite where the applied component crosses zero."""
    import h5py

    with h5py.File(results_path, "r") as f:
        if "interactions/femur_damping/force" not in f:
            return None
        t = f["time"][()]
        d = f["interactions/femur_damping/force"][()]
    sel = np.flatnonzero(t >= t_stance0 - 1e-9)
    if not len(sel):
        return None
    tl = loads.time[0] + (t[sel] - t_stance0)
    at = peak_increments(t[sel], loads, t_stance0, peaks or loads.force_peaks())
    out = {}
    for name, (field, k, dof) in STABILISED.items():
        hist = np.asarray(getattr(loads, field), float)[:, k]
        applied = np.interp(tl, loads.time, hist)
        scale = 1e-3 if field == "M_femur" else 1.0  # moments in N m
        damp = np.abs(d[sel, dof])
        ref = np.maximum(np.abs(applied), floor * np.abs(hist).max())
        share = np.divide(damp, ref, out=np.zeros_like(damp), where=ref > 0)
        rec = {"max": float(damp.max() * scale), "max_share": float(share.max())}
        for key, j in at.items():
            rec[key] = None if j is None else float(share[j])
        out[name] = rec
    return out
