"""The FE stage of one trial as a plain function: run_trial(TrialSpec) -> dict.

knee recipe -> KneeModel -> knee_model(..., ramp_prestrain=True) with the study's material
set -> solve into <out>/results.h5 (resumable) -> XDMF -> tibial metrics over stance and at
the two axial force peaks -> <out>/metrics.json and figures. A trial that does not converge
returns its diagnosis with status "failed"; its converged increments stay in results.h5
and are post-processed like a finished run's. The spec and the returned dict are plain
data (picklable), so the same call runs in-process, in a process pool or on Dask.
"""

from __future__ import annotations

import json
import re
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

METRICS_FILE = "metrics.json"
RESULTS_FILE = "results.h5"
XDMF_FILE = "results_view.xdmf"  # its heavy data goes to results_view.h5, not results.h5
LOG_FILE = "progress.log"


@dataclass(frozen=True)
class TrialSpec:
    """Everything one trial's FE stage needs, as paths and numbers."""

    subject: str
    trial: str
    knee: str  # parametric knee recipe (TOML)
    loads: str  # LoadHistory file (.h5 or .csv)
    out: str  # the trial's folder
    materials: str | None = None  # material_library file; None: knee_model's elastic set
    frames: int | None = None  # simulate only the first N stance frames
    stance_end: float | None = None  # or only the first stance_end seconds of stance
    frames_per_increment: int = 1
    solver: dict = field(default_factory=dict)  # SolverOptions overrides (max_iter, ...)
    dt_min: float | None = None  # s, smallest step of every step (None: the solver's)
    stance_dt_max: float | None = None  # s, largest stance step (None: its increment)
    xdmf_every: int = 1
    contact_blend: float = 0.0  # Contact.blend of the knee's contact pairs (theory C22)
    rim_fade: dict = field(default_factory=dict)  # pair name -> Contact.tol_outside (C20)
    resume: bool = False
    verbose: bool = True  # print the per-increment lines (worker processes)

    @property
    def label(self) -> str:
        return f"{self.subject}/{self.trial}" if self.subject else self.trial


def read_loads(path):
    from msfe.loadhistory import LoadHistory

    path = Path(path)
    if path.suffix.lower() in (".h5", ".hdf5"):
        return LoadHistory.from_hdf5(path)
    return LoadHistory.from_csv(path)


def cut_stance(loads, frames: int | None = None, stance_end: float | None = None):
    """The LoadHistory's first `frames` frames, or those within `stance_end` s of its start
    (stance percent kept as in the full trial). At least two frames are needed."""
    n = loads.n
    if frames is not None:
        n = min(n, int(frames))
    if stance_end is not None:
        n = min(n, int(np.searchsorted(loads.time - loads.time[0], stance_end, side="right")))
    if n < 2:
        raise ValueError(f"the cut stance keeps {n} frame(s) (frames = {frames}, stance_end = "
                         f"{stance_end} s, frame spacing {np.diff(loads.time[:2])} s); keep at "
                         "least 2 frames")
    if n == loads.n:
        return loads
    sl = slice(0, n)
    kw = {k: getattr(loads, k)[sl] for k in ("time", "stance", "flexion", "F_femur", "M_femur",
                                               "F_patella", "M_patella")}
    if loads.femur_pose is not None:
        kw["femur_pose"] = loads.femur_pose[sl]
    prov = dict(loads.provenance)
    prov["cut"] = f"first {n} of {loads.n} frames"
    return replace(loads, provenance=prov, **kw)


def results_state(path, t_end: float) -> tuple[str, int, float]:
    """("none" | "partial" | "complete", committed increments, last time) of a results
    file; complete = its last committed increment reaches t_end."""
    import h5py

    path = Path(path)
    if not path.exists():
        return "none", 0, 0.0
    try:
        with h5py.File(path, "r") as f:
            n = int(f.attrs.get("n_committed", 0))
            t = float(f["time"][n - 1]) if n else 0.0
    except (OSError, KeyError):
        return "none", 0, 0.0
    if n == 0:
        return "none", 0, 0.0
    return ("complete" if t >= t_end - 1e-9 * max(1.0, t_end) else "partial"), n, t


def build_trial_model(spec: TrialSpec):
    """(knee, full loads, simulated loads, Model, KneeModelInfo) of a spec."""
    from msfe.knee.fe_model import (
        DAMPING,
        knee_at_first_frame,
        knee_model,
        materials_from_library,
    )
    full = read_loads(spec.loads)
    # the paper's start pose: the knee at the first stance frame's flexion
    knee = knee_at_first_frame(spec.knee, full)
    loads = cut_stance(full, spec.frames, spec.stance_end)
    mats = materials_from_library(spec.materials) if spec.materials else None
    model, info = knee_model(knee, loads, mats, ramp_prestrain=True,
                             frames_per_increment=spec.frames_per_increment, damping=DAMPING)
    if spec.solver:
        model = replace(model, options=replace(model.options, **spec.solver))
    if spec.contact_blend or spec.rim_fade:
        from msfe.fe.contact import Contact

        for inter in model.interactions:
            if isinstance(inter, Contact):
                inter.blend = float(spec.contact_blend) or inter.blend
                inter.tol_outside = float(spec.rim_fade.get(inter.name, inter.tol_outside))
    if spec.dt_min is not None:
        model = replace(model, steps=[replace(s, dt_min=min(spec.dt_min, s.dt))
                                      for s in model.steps])
    if spec.stance_dt_max is not None:
        model = replace(model, steps=[replace(s, dt_max=min(spec.stance_dt_max, s.dt))
                                      if s.name == "stance" else s for s in model.steps])
    return knee, full, loads, model, info


def _progress(spec: TrialSpec, out: Path, progress, t_end: float, t_start: float = 0.0):
    """Per-increment lines prefixed with the trial, with an ETA from the model time reached
    (the solver's line holds ' t <time> dt '), written to <out>/progress.log too."""
    logf = open(out / LOG_FILE, "a" if spec.resume else "w")  # noqa: SIM115 - caller closes
    wall0 = time.perf_counter()
    pat = re.compile(r" t ([-+0-9.eE]+) dt ")

    def emit(line: str):
        m = pat.search(line)
        if m:
            t = float(m.group(1))
            if t > t_start:  # wall time per model time so far, times the model time left
                rate = (time.perf_counter() - wall0) / (t - t_start)
                line += f" | ETA {rate * max(t_end - t, 0.0):.0f} s"
        msg = f"[{spec.label}] {line}"
        logf.write(msg + "\n")
        logf.flush()
        if progress is not None:
            progress(msg)
        elif spec.verbose:
            print(msg, flush=True)

    return emit, logf


def run_trial(spec: TrialSpec, progress=None) -> dict:
    """Run (or resume, or skip) one trial's FE stage; never raises for a trial that fails.

    Returns {"subject", "trial", "status": "done" | "failed" | "skipped", "diagnosis",
    "increments", "complete", "seconds", "out", "files", and the metrics of
    stance_metrics() without the field arrays} (the same record is in metrics.json).
    progress: callable for the lines (in-process runs); None prints them if spec.verbose.
    """
    t0 = time.perf_counter()
    out = Path(spec.out)
    out.mkdir(parents=True, exist_ok=True)
    rec = {"subject": spec.subject, "trial": spec.trial, "status": "failed", "diagnosis": "",
           "increments": 0, "complete": False, "out": str(out), "files": {}}
    try:
        knee, full, loads, model, info = build_trial_model(spec)
    except Exception as exc:  # a trial that cannot be set up is reported, not raised
        rec["diagnosis"] = f"model set-up failed: {type(exc).__name__}: {exc}"
        rec["seconds"] = time.perf_counter() - t0
        _write(out, rec)
        return rec
    t_end = float(model.steps[-1].t_end)
    t_stance0 = float(info.times["stance"][0])
    rec.update(t_end=t_end, stance_start=t_stance0, notes=list(info.notes),
               frames_simulated=int(loads.n), frames_total=int(full.n))
    res = out / RESULTS_FILE
    state, n_done, t_prev = results_state(res, t_end)
    if spec.resume and state == "complete" and (out / METRICS_FILE).exists():
        old = json.loads((out / METRICS_FILE).read_text())
        if old.get("complete") and old.get("t_end") == t_end:
            old["status"] = "skipped"
            old["diagnosis"] = "finished in an earlier run (metrics.json and complete results)"
            return old
    emit, logf = _progress(spec, out, progress, t_end, t_prev if spec.resume else 0.0)
    try:
        from msfe.fe.solver import ConvergenceError, solve

        resume = spec.resume and state != "none"
        if resume:
            emit(f"resuming from increment {n_done} of {res}")
        try:
            s = solve(model, str(res), resume=resume, progress=emit)
            rec["status"] = "done"
            rec["solver"] = {"increments": s.increments, "iterations": s.iterations,
                             "cutbacks": s.cutbacks, "seconds": s.seconds,
                             "time_assembly": s.time_assembly, "time_solve": s.time_solve,
                             # increments accepted at SolverOptions.rtol_late (their /log
                             # lines in results.h5 say so)
                             "late_accepted": sum(lg.late for lg in s.logs if lg.converged),
                             # Newton steps with the last factorisation (tail_reuse)
                             "reused_factorisation_steps": s.reused}
        except ConvergenceError as exc:
            rec["diagnosis"] = str(exc)
        except Exception as exc:  # linear-solver failures, a results file of another model
            rec["diagnosis"] = f"{type(exc).__name__}: {exc}"
        state, n_done, t_last = results_state(res, t_end)
        rec.update(increments=n_done, complete=state == "complete", t_reached=t_last)
        emit(f"{rec['status']}: {n_done} increments on disk, t = {t_last:.4g} of {t_end:.4g} s"
             + (f"; {rec['diagnosis']}" if rec["diagnosis"] else ""))
        if n_done:
            try:
                rec.update(post_trial(res, out, knee.thickness, full, t_stance0,
                                      f"{spec.label}: {model.name}", spec.xdmf_every))
            except Exception as exc:  # a results file the post-processing cannot read
                rec["post_error"] = f"post-processing {res} failed: {type(exc).__name__}: {exc}"
                emit(rec["post_error"])
    finally:
        logf.close()
    rec["seconds"] = time.perf_counter() - t0
    _write(out, rec)
    return rec


def post_trial(res, out, thickness: dict, loads, t_stance0: float, title: str = "",
               xdmf_every: int = 1) -> dict:
    """XDMF, stance metrics (when the run reached the stance) and figures of one results
    file: {"files": {...}, "metrics": stance_metrics() without the field arrays}.

    thickness: KneeModel.thickness; loads: the trial's full LoadHistory; the tibial
    compartments are those whose articular surface the results' mesh has."""
    import h5py

    from msfe.fe.results import export_xdmf
    from msfe.knee.fe_model import CONTACT_PAIRS
    from msfe.post.figures import metric_curves, pressure_maps
    from msfe.post.stance import stabilisation_shares, stance_metrics, tibial_compartments

    out, res = Path(out).resolve(), Path(res).resolve()
    xdmf = export_xdmf(res, out / XDMF_FILE, every=max(1, xdmf_every))
    files = {"results": str(res), "xdmf": str(xdmf)}
    with h5py.File(res, "r") as f:
        # each pair's sides as the results file records them (else the knee's own)
        pairs = [(n, f[f"interactions/{n}"].attrs.get("slave", s),
                  f[f"interactions/{n}"].attrs.get("master", m))
                 for n, s, m in CONTACT_PAIRS if f"interactions/{n}/pressure" in f]
        nodes = f["mesh/nodes"][()]
        comps = [c for c in tibial_compartments(thickness, pairs)
                 if f"mesh/surfaces/{c.surface}" in f and (c.pairs or c.master_pairs)]
    if not comps:
        raise KeyError(f"{res}: no tibial articular surface with contact output")
    m = stance_metrics(res, comps, loads, t_stance0)
    m["stabilisation"] = stabilisation_shares(res, loads, t_stance0)
    if m["time"]:
        for key, fig in (("pressure_maps", pressure_maps(nodes, m, out / "pressure_maps.png", title)),
                         ("metric_curves", metric_curves(m, out / "metric_curves.png", title))):
            if fig is not None:
                files[key] = str(fig)
    m.pop("_fields")
    return {"files": files, "metrics": m}


def _write(out: Path, rec: dict):
    (out / METRICS_FILE).write_text(json.dumps(rec, indent=1, default=float))
