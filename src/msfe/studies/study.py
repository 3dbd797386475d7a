"""Gait-alteration studies: the study file, and running its stages in order.

A study file (TOML) names the knee recipe, the material set, the trials with their load
histories, the reference trial and the output folder; paths are relative to the file.
One subject (the default format):

    [study]
    name = "default_knee"
    knee = "knee.toml"
    materials = "../../material_library/halonen2017_knee.toml"   # optional
    reference = "normal"
    out = "results/default_knee"
    [[trials]]
    name = "normal"
    loads = "../gait/default_loads.h5"

A cohort puts the knee and trials under each subject instead ([study] keeps name,
reference, out and optionally materials; a subject may override reference/materials):

    [[subjects]]
    name = "s01"
    knee = "s01/knee.toml"
    [[subjects.trials]]
    name = "normal"
    loads = "s01/normal.h5"

A trial gives exactly one of `loads` (a LoadHistory .h5/.csv) or `ms`, the musculoskeletal
outputs that msfe.ms.loads turns into one (MS_SOURCES lists the sources and their keys):

    [[trials]]
    name = "normal"
    [trials.ms]
    source = "opensim"            # msfe.ms.loads.opensim_loads
    model = "../gait/gait2392_subject01/subject01_simbody_adjusted_StaticOp.osim"
    kinematics = "../gait/gait2392_subject01/subject01_walk1_Kinematics.sto"
    forces = "../gait/gait2392_subject01/subject01_stanceR_StaticOptimization_force.sto"
    reactions = "../gait/gait2392_subject01/subject01_stanceR_JointReaction_ReactionLoads.sto"
    grf = "../gait/gait2392_subject01/subject01_walk1_grf_0-2s.mot"   # optional
    # optional: side = "right" | "left", knee_markers = [lateral, medial], quadriceps = [...],
    # body_weight = N

(in a cohort: [subjects.trials.ms]). Stage 1 makes the LoadHistory into the trial's folder
(<subject dir>/<trial>/loads.h5 and loads.csv, provenance "made_by" and "ms_inputs": the
function, the input paths with their SHA-256 and the options) and from then on the trial is
a file trial of that loads.h5. With --resume a loads.h5 whose provenance records the same
source, function, file contents and options is reused instead of remade.

[options] (all optional; OPTIONS lists them): fe = false skips the FE stage; frames = N
or stance_end = seconds cut the simulated stance short (quick looks, tests);
frames_per_increment; dt_min (s, every step); stance_dt_max (s); max_iter, linear_solver,
late_on_stall, forecast, retry_plain, grow_after, cut_ceiling (solver options);
xdmf_every; contact_blend (the knee's contact pairs, Contact.blend); rim_fade (a table
pair name -> Contact.tol_outside).

Stages: (1) every trial's LoadHistory is made (MS trials) or read, checked (frame, units
from its metadata; the axial force against the body weight) and plotted with its axial
force peaks; (2) each subject's knee is built from its recipe, checked and written (HDF5 +
VTU) with a mesh figure; (3) the FE stage of every trial (msfe.studies.trial.run_trial) on
a process pool or Dask; (4) Table 2 per subject, the medial contact force per subject and
alteration with the best alterations, and the report (msfe.studies.report).
"""

from __future__ import annotations

import hashlib
import json
import re
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

OPTIONS = {  # key -> (type, meaning)
    "fe": (bool, "run the FE stage (default true)"),
    "frames": (int, "simulate only the first N stance frames"),
    "stance_end": (float, "simulate only the first stance_end seconds of stance"),
    "frames_per_increment": (int, "LoadHistory frames per stance increment (default 1)"),
    "dt_min": (float, "smallest time step of every step, s (default: the solver's)"),
    "stance_dt_max": (float, "largest stance time step, s (default: the stance increment, "
                             "frames_per_increment frames)"),
    "max_iter": (int, "Newton iterations per increment before a cut-back"),
    "linear_solver": (str, "auto | pardiso | superlu | amg"),
    "late_on_stall": (bool, "accept a stalled residual below the alternative tolerance at "
                            "once (SolverOptions.late_on_stall, default false)"),
    "forecast": (bool, "give up a Newton solve whose rate of convergence will not reach "
                       "the tolerance within max_iter (SolverOptions.forecast, default false)"),
    "retry_plain": (bool, "retry a failed extrapolated start from the plain start before "
                          "cutting back (SolverOptions.retry_plain, default true)"),
    "grow_after": (int, "consecutive easy increments before the time step grows "
                        "(SolverOptions.grow_after; Abaqus/Standard: 2)"),
    "cut_ceiling": (float, "after a failed attempt at dt_f the time step grows to at most "
                           "cut_ceiling * dt_f, a ceiling rising 10 % per easy increment "
                           "(SolverOptions.cut_ceiling, default off)"),
    "xdmf_every": (int, "write every N-th increment to the XDMF series (default 1)"),
    "contact_blend": (float, "blend of contact tractions across master facet edges, 0 "
                             "(off, default) or 0.05-0.99 (docs/theory.md C22)"),
    "rim_fade": (dict, "per contact pair, the width over which a point past its master's "
                       "rim loses its force, in facet coordinates (Contact.tol_outside, "
                       "default 0.05; docs/theory.md C20), e.g. { fm_medial = 0.1 }"),
}
# source -> (function of msfe.ms.loads, required path keys, optional path keys, other keys);
# key -> meaning, for the error messages
MS_SOURCES = {
    "opensim": (
        "opensim_loads",
        {"model": "OpenSim model .osim",
         "kinematics": "coordinates .sto/.mot (inverse kinematics)",
         "forces": "static optimization *_force.sto (muscle tensions, N)",
         "reactions": "JointReaction *_ReactionLoads.sto (hip reaction on the femur)"},
        {"grf": "ground reactions .mot for the stance events (default: stance = the output "
                "times)"},
        {"side": "'right' (default) or 'left' (mirrored into a right knee)",
         "knee_markers": "[lateral, medial] femoral knee markers (default R.Knee.Lat, "
                         "R.Knee.Med; L. on the left side)",
         "quadriceps": "muscle names without side suffix for the patellar load",
         "body_weight": "N (default: the model's mass times g)"}),
}
MS_NO_ROUTE = {  # sources with a reader in msfe.ms.io but no load route in msfe.ms.loads
    "anybody": "msfe.ms.io.anybody reads AnyBody HDF5 outputs, but msfe.ms.loads has no "
               "AnyBody load route yet: make a LoadHistory file and give it as loads",
}
AXIAL_BW_RANGE = (0.5, 10.0)  # plausible peak axial knee force in body weights (walking)
_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")


class StudyError(ValueError):
    """A study file that cannot run; the message names the file, the key and the fix."""


@dataclass
class MSInputs:
    """A trial's MS outputs: msfe.ms.loads.<function>(**files, **options) is its LoadHistory."""

    source: str
    function: str
    files: dict  # key -> resolved Path
    options: dict
    where: str  # "trials[1].ms": the study-file key, for messages

    def record(self) -> dict:
        """What the made LoadHistory's provenance keeps, and what --resume compares."""
        return {"source": self.source, "function": f"msfe.ms.loads.{self.function}",
                "files": {k: {"path": str(p), "sha256": _sha256(p)}
                          for k, p in self.files.items()},
                "options": dict(self.options)}

    def make(self):
        from msfe.ms import loads as ms_loads

        lh, _ = getattr(ms_loads, self.function)(**self.files, **self.options)
        return lh


@dataclass
class Trial:
    name: str
    loads: Path | None  # the given LoadHistory; None for an MS trial (see trial_loads)
    ms: MSInputs | None = None


@dataclass
class Subject:
    name: str
    knee: Path
    reference: str
    materials: Path | None
    trials: list[Trial] = field(default_factory=list)


@dataclass
class Study:
    path: Path
    name: str
    knee: Path  # the first subject's (the only one in the single-subject format)
    materials: Path | None
    reference: str
    out: Path
    trials: list[Trial] = field(default_factory=list)  # the first subject's
    options: dict = field(default_factory=dict)
    subjects: list[Subject] = field(default_factory=list)
    cohort: bool = False  # the file has [[subjects]]


def load_study(path) -> Study:
    path = Path(path)
    if path.is_dir():
        path = path / "study.toml"
    if not path.exists():
        raise StudyError(f"{path}: study file not found")
    try:
        d = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(f"{path}: not valid TOML ({exc})") from exc
    s = d.get("study")
    if not isinstance(s, dict):
        raise StudyError(f"{path}: missing [study] table (name, knee, reference, out)")
    base = path.parent

    def need(table, key, where="[study]"):
        if key not in table:
            raise StudyError(f"{path}: {where} needs the key {key!r}")
        return table[key]

    def file(key, value):
        p = (base / value).resolve()
        if not p.exists():
            raise StudyError(f"{path}: {key} = {value!r} does not exist (resolved to {p})")
        return p

    def name_of(value, key):
        if not isinstance(value, str) or not _NAME.match(value):
            raise StudyError(f"{path}: {key} = {value!r} names a folder: use letters, digits, "
                             "'_', '-' or '.' only")
        return value

    def ms_of(ms, w):
        table = f"[{w.split('[')[0]}.ms]" if w.count("[") == 1 else "[subjects.trials.ms]"
        if not isinstance(ms, dict):
            raise StudyError(f"{path}: {w} = {ms!r} must be a table {table} with source = "
                             f"{next(iter(MS_SOURCES))!r} and its input files")
        known = "; ".join(f"{k!r} (msfe.ms.loads.{v[0]})" for k, v in MS_SOURCES.items())
        if "source" not in ms:
            raise StudyError(f"{path}: {w} needs the key 'source'; known sources: {known}")
        src = ms["source"]
        if src not in MS_SOURCES:
            why = f" ({MS_NO_ROUTE[src]})" if src in MS_NO_ROUTE else ""
            raise StudyError(f"{path}: {w}.source = {src!r} unknown{why}; known sources: {known}")
        func, req, opt_files, opts = MS_SOURCES[src]
        allowed = {"source": "the MS program", **req, **opt_files, **opts}
        extra = sorted(set(ms) - set(allowed))
        if extra:
            raise StudyError(f"{path}: {w} has unknown keys {extra}; allowed with source = "
                             f"{src!r}: " + "; ".join(f"{k} ({m})" for k, m in allowed.items()))
        missing = [k for k in req if k not in ms]
        if missing:
            raise StudyError(f"{path}: {w} (source = {src!r}) needs the keys {missing}: "
                             + "; ".join(f"{k} = {req[k]}" for k in missing))
        files = {}
        for k in [*req, *opt_files]:
            if k in ms:
                if not isinstance(ms[k], str):
                    raise StudyError(f"{path}: {w}.{k} = {ms[k]!r} must be a path (a string, "
                                     "relative to the study file)")
                files[k] = file(f"{w}.{k}", ms[k])
        return MSInputs(src, func, files, _ms_options(path, w, ms, opts), w)

    def trials_of(items, where):
        out = []
        for i, t in enumerate(items):
            w = f"{where}[{i}]"
            extra = sorted(set(t) - {"name", "loads", "ms"})
            if extra:
                raise StudyError(f"{path}: {w} has unknown keys {extra}; a trial has name and "
                                 "either loads or ms")
            if "name" not in t or ("loads" in t) == ("ms" in t):
                raise StudyError(
                    f"{path}: {w} " + ("gives both 'loads' and 'ms'; " if "loads" in t else "")
                    + "needs 'name' and exactly one of 'loads' (a LoadHistory .h5/.csv) or 'ms' "
                    "(a table of MS outputs that msfe.ms.loads turns into one)")
            name = name_of(t["name"], f"{w}.name")
            if "loads" in t:
                out.append(Trial(name, file(f"{w}.loads", t["loads"])))
            else:
                out.append(Trial(name, None, ms_of(t["ms"], f"{w}.ms")))
        names = [t.name for t in out]
        if "knee" in names:
            raise StudyError(f"{path}: {where} has a trial named 'knee', the folder of the knee "
                             "model; rename the trial")
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise StudyError(f"{path}: {where} names {dup} more than once; trial names must differ")
        return out

    ref = need(s, "reference")
    mats = s.get("materials")
    mats = file("materials", mats) if mats else None
    subjects = []
    cohort = "subjects" in d
    if cohort:
        if "knee" in s or "trials" in d:
            raise StudyError(f"{path}: give either [study] knee with [[trials]] (one subject) or "
                             "[[subjects]] each with its knee and [[subjects.trials]], not both")
        for i, sd in enumerate(d["subjects"]):
            w = f"subjects[{i}]"
            sname = name_of(need(sd, "name", w), f"{w}.name")
            trials = trials_of(sd.get("trials", []), f"{w}.trials")
            m = sd.get("materials")
            subjects.append(Subject(sname, file(f"{w}.knee", need(sd, "knee", w)),
                                    sd.get("reference", ref), file(f"{w}.materials", m) if m
                                    else mats, trials))
        names = [x.name for x in subjects]
        if len(set(names)) != len(names):
            raise StudyError(f"{path}: [[subjects]] names {names} repeat; subject names must differ")
        if not subjects:
            raise StudyError(f"{path}: [[subjects]] is empty; give at least one subject")
    else:
        trials = trials_of(d.get("trials", []), "trials")
        subjects.append(Subject(need(s, "name"), (base / need(s, "knee")).resolve(), ref,
                                mats, trials))
    for i, sub in enumerate(subjects):
        w = f"subjects[{i}].trials" if cohort else "trials"
        if not sub.trials:
            raise StudyError(f"{path}: no [[{w.replace('[' + str(i) + ']', '')}]]"
                             + (f" for subject {sub.name!r}" if cohort else "")
                             + "; give at least the reference trial")
        if sub.reference not in [t.name for t in sub.trials]:
            raise StudyError(
                f"{path}: reference trial {sub.reference!r} is not among the trials "
                f"{[t.name for t in sub.trials]}" + (f" of subject {sub.name!r}" if cohort else "")
                + "; add it or set [study] reference to one of them")
        if not cohort and not sub.knee.exists():
            raise StudyError(f"{path}: knee = {s['knee']!r} does not exist (resolved to {sub.knee})")
        _check_recipe(path, f"subjects[{i}].knee" if cohort else "knee", sub.knee)
        if sub.materials is not None:
            _check_materials(path, f"subjects[{i}].materials" if cohort and sub.materials != mats
                             else "materials", sub.materials)
        for j, t in enumerate(sub.trials):
            if t.ms is None:  # MS trials are checked once stage 1 has made their loads
                check_loads(t.loads, f"{path}: {w}[{j}].loads")
    options = _options(path, d.get("options", {}))
    return Study(path=path, name=need(s, "name"), knee=subjects[0].knee, materials=mats,
                 reference=ref, out=(base / need(s, "out")).resolve(), trials=subjects[0].trials,
                 options=options, subjects=subjects, cohort=cohort)


def _check_recipe(path, key, knee: Path):
    try:
        d = tomllib.loads(knee.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(f"{path}: {key} = {knee}: not valid TOML ({exc})") from exc
    if "stl" in d:
        from msfe.knee.stl import StlError
        from msfe.knee.stl_knee import check_knee_table

        try:
            check_knee_table(knee, d)
        except StlError as exc:
            raise StudyError(f"{path}: {key} = {knee}: {exc}") from exc


def _check_materials(path, key, mats: Path):
    from msfe.knee.fe_model import materials_from_library

    try:
        materials_from_library(mats)
    except (ValueError, KeyError) as exc:
        raise StudyError(f"{path}: {key} = {mats}: {exc}") from exc


def _options(path, o: dict) -> dict:
    if not isinstance(o, dict):
        raise StudyError(f"{path}: options must be a table [options]")
    for k, v in o.items():
        if k not in OPTIONS:
            raise StudyError(f"{path}: [options] {k!r} unknown; known: " +
                             "; ".join(f"{n} ({m})" for n, (_, m) in OPTIONS.items()))
        typ = OPTIONS[k][0]
        ok = isinstance(v, typ) and not (typ is int and isinstance(v, bool))
        if typ is float and isinstance(v, int) and not isinstance(v, bool):
            ok = True
        if not ok:
            raise StudyError(f"{path}: [options] {k} = {v!r} must be a {typ.__name__}")
        if typ in (int, float) and v <= 0 and k != "contact_blend":
            raise StudyError(f"{path}: [options] {k} = {v!r} must be positive")
    b = o.get("contact_blend", 0.0)
    if b != 0 and not 0.05 <= b < 1:  # Contact.blend: 0 or in [tol_outside, 1)
        raise StudyError(f"{path}: [options] contact_blend = {b!r} must be 0 (off) or in "
                         "[0.05, 1) (a band in facet coordinates, docs/theory.md C22)")
    if o.get("rim_fade"):
        from msfe.knee.fe_model import CONTACT_PAIRS

        names = [n for n, _, _ in CONTACT_PAIRS]
        for pair, w in o["rim_fade"].items():
            if pair not in names:
                raise StudyError(f"{path}: [options] rim_fade.{pair}: no such contact pair; "
                                 f"the knee's are {names}")
            num = isinstance(w, int | float) and not isinstance(w, bool)
            # Contact: tol_outside <= blend where the blend is on
            if not (num and (0 < w <= b if b else 0 < w < 1)):
                raise StudyError(f"{path}: [options] rim_fade.{pair} = {w!r} must be a number "
                                 f"in (0, {'1)' if b == 0 else f'{b}] (contact_blend)'}")
    if "frames" in o and o["frames"] < 2:
        raise StudyError(f"{path}: [options] frames = {o['frames']} must be at least 2")
    return dict(o)


def _ms_options(path, w, ms: dict, opts: dict) -> dict:
    out = {}
    if "side" in ms:
        if ms["side"] not in ("right", "left"):
            raise StudyError(f"{path}: {w}.side = {ms['side']!r} must be 'right' or 'left'")
        out["side"] = ms["side"]
    for k, n in (("knee_markers", 2), ("quadriceps", None)):
        if k in ms:
            v = ms[k]
            if (not isinstance(v, list) or not v or not all(isinstance(x, str) for x in v)
                    or (n is not None and len(v) != n)):
                raise StudyError(f"{path}: {w}.{k} = {v!r} must be a list of "
                                 + (f"{n} " if n else "") + f"names: {opts[k]}")
            out[k] = tuple(v)
    if "body_weight" in ms:
        v = ms["body_weight"]
        if isinstance(v, bool) or not isinstance(v, int | float) or v <= 0:
            raise StudyError(f"{path}: {w}.body_weight = {v!r} must be a positive number in N")
        out["body_weight"] = float(v)
    return out


def _sha256(p: Path) -> str:
    return hashlib.sha256(Path(p).read_bytes()).hexdigest()


def _same_inputs(old, new: dict) -> bool:
    """Same source, function, file contents and options (paths may move with the study)."""
    if not isinstance(old, dict):
        return False
    try:
        same_files = (old["files"].keys() == new["files"].keys() and all(
            old["files"][k]["sha256"] == v["sha256"] for k, v in new["files"].items()))
        # the provenance went through JSON: tuples came back as lists
        opts = json.loads(json.dumps(new["options"]))
        return (same_files and old["source"] == new["source"]
                and old["function"] == new["function"] and old["options"] == opts)
    except (KeyError, TypeError, AttributeError):
        return False


def make_ms_loads(study: Study, trial: Trial, tdir: Path, label: str, resume: bool = False):
    """Make an MS trial's LoadHistory into tdir/loads.h5 (+ .csv) -> (path, reused)."""
    from msfe.loadhistory import LoadHistory

    ms = trial.ms
    h5 = tdir / "loads.h5"
    rec = ms.record()
    if resume and h5.exists():
        try:
            old = LoadHistory.from_hdf5(h5).provenance.get("ms_inputs")
        except (ValueError, OSError, KeyError):
            old = None  # unreadable or not ours: make it again
        if _same_inputs(old, rec):
            return h5, True
    try:
        lh = ms.make()
    except (ValueError, KeyError, OSError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        raise StudyError(f"{study.path}: {ms.where} (trial {label}, source = {ms.source!r}): "
                         f"msfe.ms.loads.{ms.function} could not make the loads: {msg}; fix the "
                         "file or key named there") from exc
    lh.provenance["made_by"] = f"msfe run: study {study.path}, trial {label} ({ms.where})"
    lh.provenance["ms_inputs"] = rec
    tdir.mkdir(parents=True, exist_ok=True)
    lh.to_hdf5(h5)
    lh.to_csv(h5.with_suffix(".csv"))
    return h5, False


def trial_loads(study: Study, out: Path, sub: Subject, trial: Trial) -> Path:
    """The LoadHistory file the trial's FE stage reads: the given one, or the one stage 1
    makes for an MS trial."""
    if trial.ms is None:
        return trial.loads
    return subject_dir(study, out, sub) / trial.name / "loads.h5"


def check_loads(lpath: Path, where: str):
    """Read and check one LoadHistory; StudyError naming `where` (file: key) and the fix."""
    from msfe.studies.trial import read_loads

    try:
        lh = read_loads(lpath)
    except (ValueError, OSError, KeyError) as exc:
        raise StudyError(f"{where} = {lpath}: {exc}") from exc
    if lh.frame != "tibial_FEA":  # validate() refuses unknown frames; keep the rule explicit
        raise StudyError(f"{where} = {lpath}: loads are in frame {lh.frame!r}; msfe needs "
                         "tibial_FEA (remake them with msfe loads)")
    if lh.body_weight:
        bw = float(lh.axial_force().max() / lh.body_weight)
        lo, hi = AXIAL_BW_RANGE
        if not lo <= bw <= hi:
            raise StudyError(
                f"{where} = {lpath}: peak axial force {lh.axial_force().max():.4g} N is {bw:.3g} "
                f"body weights ({lh.body_weight:.4g} N), outside {lo}-{hi} BW of walking: the "
                "forces are not in N (or the body weight not in N); convert them on read")
    return lh


def subject_dir(study: Study, out: Path, sub: Subject) -> Path:
    return out / sub.name if study.cohort else out


def trial_specs(study: Study, out: Path, resume: bool = False, verbose: bool = True):
    """The TrialSpec of every subject's trials (the FE stage's input)."""
    from msfe.studies.trial import TrialSpec

    o = study.options
    solver = {k: o[k] for k in ("max_iter", "linear_solver", "late_on_stall", "forecast",
                                "retry_plain", "grow_after", "cut_ceiling") if k in o}
    specs = []
    for sub in study.subjects:
        for t in sub.trials:
            specs.append(TrialSpec(
                subject=sub.name if study.cohort else "", trial=t.name, knee=str(sub.knee),
                loads=str(trial_loads(study, out, sub, t)),
                out=str(subject_dir(study, out, sub) / t.name),
                materials=str(sub.materials) if sub.materials else None,
                frames=o.get("frames"), stance_end=o.get("stance_end"),
                frames_per_increment=int(o.get("frames_per_increment", 1)), solver=solver,
                dt_min=o.get("dt_min"), stance_dt_max=o.get("stance_dt_max"),
                xdmf_every=int(o.get("xdmf_every", 1)),
                contact_blend=float(o.get("contact_blend", 0.0)),
                rim_fade={k: float(v) for k, v in o.get("rim_fade", {}).items()},
                resume=resume, verbose=verbose))
    return specs


def run_study(study: Study, out: Path | None = None, progress=print, jobs: int | None = None,
              dask=None, resume: bool = False, verbose: bool = True) -> dict:
    from msfe.post.cohort import condyle_points, force_metrics, two_point_medial_force
    from msfe.studies.report import write_report

    out = Path(out) if out else study.out
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    n_trials = sum(len(s.trials) for s in study.subjects)
    summary = {"study": study.name, "out": str(out), "cohort": study.cohort,
               "options": study.options, "subjects": {}, "trials": {}, "stages": {}}
    progress(f"study {study.name}: {len(study.subjects)} subject(s), {n_trials} trial(s)")
    # (1) loads
    loads = {}
    k = 0
    for sub in study.subjects:
        sdir = subject_dir(study, out, sub)
        subj = summary["subjects"].setdefault(sub.name, {"reference": sub.reference,
                                                         "trials": {}})
        for tr in sub.trials:
            k += 1
            tdir = sdir / tr.name
            tdir.mkdir(parents=True, exist_ok=True)
            made = {}
            if tr.ms is None:
                lpath = tr.loads
                lh = check_loads(lpath, f"{study.path}: loads of {sub.name}/{tr.name}")
                lh.to_hdf5(tdir / "loads.h5")
            else:
                tm = time.perf_counter()
                lpath, reused = make_ms_loads(study, tr, tdir, _label(study, sub, tr), resume)
                lh = check_loads(lpath, f"{study.path}: loads made from {tr.ms.where}")
                made = {"ms": {"source": tr.ms.source,
                               "function": f"msfe.ms.loads.{tr.ms.function}",
                               "files": {k_: str(v) for k_, v in tr.ms.files.items()},
                               "options": tr.ms.options,
                               "made": "reused (--resume, same inputs)" if reused else "made"}}
                progress(f"[{k}/{n_trials}] loads {_label(study, sub, tr)}: "
                         + (f"reused {lpath} (same {tr.ms.source} inputs)" if reused else
                            f"made from {tr.ms.source} outputs by msfe.ms.loads."
                            f"{tr.ms.function} in {time.perf_counter() - tm:.1f} s -> {lpath}"))
            loads[sub.name, tr.name] = lh
            pk = lh.force_peaks()
            fig = lh.plot(tdir / "loads.png")
            axial = lh.axial_force()
            bw = lh.body_weight or float("nan")
            rec = {"loads": str(lpath), **made, "frames": lh.n,
                   "stance_s": float(lh.time[-1] - lh.time[0]),
                   "peaks": {k_: [int(v[0]), float(v[1]), float(v[2])] for k_, v in pk.items()},
                   "peak_axial_N": float(axial.max()), "peak_axial_BW": float(axial.max() / bw),
                   "figure": str(fig)}
            subj["trials"][tr.name] = rec
            if not study.cohort:
                summary["trials"][tr.name] = rec
            progress(f"[{k}/{n_trials}] loads {_label(study, sub, tr)}: {lh.n} frames, stance "
                     f"{lh.time[-1] - lh.time[0]:.3f} s, peak axial {axial.max():.0f} N "
                     f"({axial.max() / bw:.2f} BW); figure {fig}")
    summary["stages"]["loads"] = "done"
    # (2) knee models
    from msfe.knee.fe_model import knee_from_file
    from msfe.knee.output import write_knee

    for i, sub in enumerate(study.subjects):
        tk = time.perf_counter()
        key = f"subjects[{i}].knee" if study.cohort else "knee"
        try:
            knee = knee_from_file(sub.knee, reference=True)
        except ValueError as exc:
            raise StudyError(f"{study.path}: {key} = {sub.knee} does not mesh: {exc}; fix the "
                             "recipe or spec value named there") from exc
        kdir = subject_dir(study, out, sub) / "knee"
        paths = write_knee(knee, kdir)
        fig = _mesh_figure(knee, kdir / "knee.png")
        med, lat = condyle_points(knee.mesh)
        kinfo = {"name": knee.name, "elements": int(knee.mesh.n_elements),
                 "nodes": int(knee.mesh.n_nodes), "parts": knee.counts(),
                 "files": {k_: str(v) for k_, v in paths.items()}, "figure": str(fig),
                 "contact_points": {"medial": med.tolist(), "lateral": lat.tolist()}}
        summary["subjects"][sub.name]["knee"] = kinfo
        if i == 0:
            summary["knee"] = kinfo
        progress(f"knee {knee.name}{' of ' + sub.name if study.cohort else ''}: "
                 f"{knee.mesh.n_elements} hex8 in {time.perf_counter() - tk:.1f} s; figure {fig}")
        # loads-side medial contact force of every trial of this subject (two-point model)
        for tr in sub.trials:
            lh = loads[sub.name, tr.name]
            fm = two_point_medial_force(lh, knee.reference_points["femur"], med, lat)
            rec = summary["subjects"][sub.name]["trials"][tr.name]
            rec["medial_force_loads"] = {**force_metrics(lh.time, fm), "stance_pct":
                                         lh.stance.tolist(), "force_N": fm.tolist()}
    summary["stages"]["knee"] = "done"
    # (3) FE stage
    if study.options.get("fe", True):
        from msfe.studies.scaleout import default_jobs, run_trials

        specs = trial_specs(study, out, resume=resume, verbose=verbose)
        jobs = jobs or default_jobs(len(specs))
        how = f"on Dask ({dask})" if dask is not None else (
            "in this process" if jobs == 1 else f"on a pool of {jobs} processes")
        progress(f"FE stage: {len(specs)} trial(s) {how}"
                 + (" (resume)" if resume else ""))
        recs = run_trials(specs, jobs=jobs, dask=dask, progress=progress)
        n_ok = 0
        for spec, r in zip(specs, recs, strict=True):
            sub = next(s for s in study.subjects if (s.name if study.cohort else "") == spec.subject)
            summary["subjects"][sub.name]["trials"][spec.trial]["fe"] = r
            n_ok += r["status"] in ("done", "skipped")
        summary["stages"]["fe_stance"] = (
            f"{n_ok} of {len(recs)} trial(s) finished" + (
                f"; {len(recs) - n_ok} failed (diagnosis in the report)" if n_ok < len(recs) else ""))
    else:
        summary["stages"]["fe_stance"] = "skipped ([options] fe = false)"
    progress(f"FE stance simulation: {summary['stages']['fe_stance']}")
    # (4) tables, figures, report
    files = write_report(study, summary, out)
    summary["stages"]["report"] = "done"
    summary["files"] = files
    summary["seconds"] = time.perf_counter() - t0
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=_json))
    progress(f"done in {summary['seconds']:.1f} s; report {out / 'report.md'}")
    return summary


def _json(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON serialisable: {type(x)}")


def _label(study, sub, tr):
    return f"{sub.name}/{tr.name}" if study.cohort else tr.name


def _mesh_figure(knee, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mesh = knee.mesh
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, (i, j, lab) in zip(axes, [(0, 2, "x (medial) - z"), (2, 1, "z - y (proximal)")],
                               strict=True):
        for name, ids in mesh.element_sets.items():
            if name.startswith(("tibial", "femoral", "patellar", "meniscus")):
                c = mesh.nodes[mesh.elements[ids]].mean(axis=1)
                ax.scatter(c[:, i], c[:, j], s=1, label=name)
        ax.set_aspect("equal")
        ax.set_title(lab)
        ax.set_xlabel("mm")
    axes[0].legend(fontsize=7, markerscale=6)
    fig.suptitle(f"{knee.name}: {mesh.n_elements} hexahedra (element centroids)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
