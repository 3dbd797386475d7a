"""Study trials given as MS outputs ([trials.ms]): stage 1 turns them into a LoadHistory with
msfe.ms.loads, writes it into the trial's folder and the trial then runs like a file trial."""

import hashlib
import json
import os
import shutil

import numpy as np
import pytest

from msfe.loadhistory import LoadHistory
from msfe.ms.commands import bundled_gait2392
from msfe.ms.loads import opensim_loads
from msfe.studies.study import (
    StudyError,
    load_study,
    make_ms_loads,
    run_study,
    trial_loads,
    trial_specs,
)
from test_studies import KNEE, LOADS

ARRAYS = ("time", "stance", "flexion", "F_femur", "M_femur", "F_patella", "M_patella",
          "femur_pose")


def ms_table(tmp_path, files=None, header="[trials.ms]", **extra):
    """The [trials.ms] table of the bundled gait2392 outputs, paths relative to tmp_path."""
    files = bundled_gait2392() if files is None else files
    lines = [header, 'source = "opensim"']
    lines += [f'{k} = "{os.path.relpath(v, tmp_path)}"' for k, v in files.items()]
    lines += [f"{k} = {json.dumps(v)}" for k, v in extra.items()]
    return "\n".join(lines) + "\n"


def ms_study(tmp_path, ms=None, options="[options]\nfe = false\n"):
    f = tmp_path / "study.toml"
    f.write_text(f'[study]\nname = "t"\nknee = "{KNEE}"\nreference = "normal"\nout = "out"\n'
                 f'[[trials]]\nname = "normal"\nloads = "{LOADS}"\n'
                 '[[trials]]\nname = "gait2392"\n' + (ms_table(tmp_path) if ms is None else ms) + options)
    return f


def assert_same_loads(a, b, tol=1e-12):
    for k in ARRAYS:
        x, y = getattr(a, k), getattr(b, k)
        assert x.shape == y.shape, k
        assert np.max(np.abs(x - y)) <= tol * max(1.0, np.max(np.abs(y))), k
    assert (a.side, a.frame, a.units, a.body_weight) == (b.side, b.frame, b.units, b.body_weight)


@pytest.fixture(scope="module")
def direct():
    return opensim_loads(**bundled_gait2392())[0]


def test_ms_trial_makes_its_loads_and_runs_like_a_file_trial(tmp_path, direct):
    st = load_study(ms_study(tmp_path))
    tr = st.trials[1]
    assert tr.loads is None and tr.ms.source == "opensim" and tr.ms.where == "trials[1].ms"
    assert tr.ms.files == {k: v.resolve() for k, v in bundled_gait2392().items()}
    msgs = []
    s = run_study(st, progress=msgs.append)
    out = tmp_path / "out"
    tdir = out / "gait2392"
    made = LoadHistory.from_hdf5(tdir / "loads.h5")
    assert_same_loads(made, direct)
    assert_same_loads(LoadHistory.from_csv(tdir / "loads.csv"), direct)
    # provenance: everything opensim_loads recorded, plus who made it from what
    prov = made.provenance
    assert {k: prov[k] for k in direct.provenance} == json.loads(json.dumps(direct.provenance))
    assert prov["made_by"].startswith("msfe run: study ") and "trial gait2392 (trials[1].ms)" \
        in prov["made_by"]
    rec = prov["ms_inputs"]
    assert rec["source"] == "opensim" and rec["function"] == "msfe.ms.loads.opensim_loads"
    for k, p in bundled_gait2392().items():
        assert rec["files"][k] == {"path": str(p.resolve()),
                                   "sha256": hashlib.sha256(p.read_bytes()).hexdigest()}
    assert rec["options"] == {}
    assert any("loads gait2392: made from opensim outputs by msfe.ms.loads.opensim_loads" in m
               for m in msgs)
    # from here on it is a file trial of the made loads.h5
    t = s["trials"]["gait2392"]
    assert t["loads"] == str(tdir / "loads.h5") and t["ms"]["made"] == "made"
    assert t["frames"] == direct.n == 80
    assert t["peak_axial_N"] == pytest.approx(direct.axial_force().max(), rel=1e-12)
    assert (tdir / "loads.png").exists()
    # the bundled default_loads.h5 was made from the same OpenSim outputs (msfe loads make),
    # so the file trial and the MS trial agree (to the float noise of its regeneration)
    n = s["trials"]["normal"]
    assert t["peak_axial_BW"] == pytest.approx(n["peak_axial_BW"], rel=1e-9)
    mf, mf_ref = t["medial_force_loads"], n["medial_force_loads"]
    assert mf["peak_N"] == pytest.approx(mf_ref["peak_N"], rel=1e-9)
    assert mf["impulse_Ns"] == pytest.approx(mf_ref["impulse_Ns"], rel=1e-9)
    rep = (out / "report.md").read_text()
    assert "| gait2392 | 80 |" in rep and "![loads gait2392](gait2392/loads.png)" in rep
    md = (out / "medial_force_loads_peak.md").read_text()
    assert md.splitlines()[0].startswith("| subject | normal | gait2392 | gait2392 change (%) |")
    assert "| 0.00 |" in md.splitlines()[2]
    # the FE stage would read the made file
    specs = {sp.trial: sp for sp in trial_specs(st, out)}
    assert specs["gait2392"].loads == str(tdir / "loads.h5")
    assert specs["normal"].loads == str(LOADS.resolve())


def test_resume_reuses_made_loads_only_for_the_same_inputs(tmp_path, direct):
    st = load_study(ms_study(tmp_path))
    tr, tdir = st.trials[1], tmp_path / "out" / "gait2392"
    h5, reused = make_ms_loads(st, tr, tdir, "gait2392", resume=True)
    assert h5 == tdir / "loads.h5" and not reused
    stamp = h5.stat().st_mtime_ns
    assert make_ms_loads(st, tr, tdir, "gait2392", resume=True) == (h5, True)
    assert h5.stat().st_mtime_ns == stamp
    # without --resume it is made again
    assert make_ms_loads(st, tr, tdir, "gait2392")[1] is False
    # the same contents at another path: reused; a changed file or option: made again
    files = dict(bundled_gait2392())
    files["model"] = shutil.copy(files["model"], tmp_path / "model.osim")
    st2 = load_study(ms_study(tmp_path, ms_table(tmp_path, files)))
    assert make_ms_loads(st2, st2.trials[1], tdir, "gait2392", resume=True)[1] is True
    with open(files["model"], "a") as fh:
        fh.write("\n")
    assert make_ms_loads(st2, st2.trials[1], tdir, "gait2392", resume=True)[1] is False
    st3 = load_study(ms_study(tmp_path, ms_table(tmp_path, body_weight=700.0,
                                                 knee_markers=["R.Knee.Lat", "R.Knee.Med"])))
    assert make_ms_loads(st3, st3.trials[1], tdir, "gait2392", resume=True)[1] is False
    lh = LoadHistory.from_hdf5(h5)
    assert lh.body_weight == 700.0
    assert lh.provenance["ms_inputs"]["options"] == {"body_weight": 700.0,
                                                     "knee_markers": ["R.Knee.Lat", "R.Knee.Med"]}
    # the knee markers given are the default ones: same numbers as the default call
    assert np.array_equal(lh.F_femur, direct.F_femur)
    assert make_ms_loads(st3, st3.trials[1], tdir, "gait2392", resume=True)[1] is True
    # a loads.h5 the study did not make (a copy of a file trial's) is made again
    shutil.copy(LOADS, h5)
    assert make_ms_loads(st, tr, tdir, "gait2392", resume=True)[1] is False
    # run_study --resume reports the reuse
    msgs = []
    s = run_study(st, resume=True, progress=msgs.append)
    assert s["trials"]["gait2392"]["ms"]["made"] == "reused (--resume, same inputs)"
    assert any(f"loads gait2392: reused {h5} (same opensim inputs)" in m for m in msgs)


def test_left_side_option_reaches_opensim_loads(tmp_path):
    # side is passed through: the bundled GRF (0-2 s) holds no complete left stance, so the
    # left call fails inside opensim_loads and the study names the trial, key and function
    st = load_study(ms_study(tmp_path, ms_table(tmp_path, side="left")))
    assert st.trials[1].ms.options == {"side": "left"}
    with pytest.raises(StudyError, match=r"study\.toml: trials\[1\]\.ms \(trial gait2392, "
                                         r"source = 'opensim'\): msfe\.ms\.loads\.opensim_loads "
                                         r"could not make the loads: .*left_foot_force_vy: no "
                                         "complete stance found"):
        run_study(st, progress=lambda m: None)


def test_ms_outputs_that_are_not_what_opensim_loads_needs_are_named(tmp_path):
    files = dict(bundled_gait2392())
    files["forces"] = files["reactions"]  # joint reactions, not muscle tensions
    st = load_study(ms_study(tmp_path, ms_table(tmp_path, files)))
    with pytest.raises(StudyError, match=r"trials\[1\]\.ms .*could not make the loads: "
                                         r".*ReactionLoads\.sto: no column for muscle '.*_r' \(acts on "
                                         r"femur_r\); give the static-optimization force file"):
        run_study(st, progress=lambda m: None)
    assert not (tmp_path / "out" / "gait2392" / "loads.h5").exists()


def test_bad_ms_trials_are_named(tmp_path):
    base = ms_table(tmp_path)

    def refused(ms, match):
        with pytest.raises(StudyError, match=match):
            load_study(ms_study(tmp_path, ms))

    refused(f'loads = "{LOADS}"\n' + base, r"study\.toml: trials\[1\] gives both 'loads' and "
                                           r"'ms'; needs 'name' and exactly one of 'loads'")
    refused("", r"trials\[1\] needs 'name' and exactly one of 'loads' .* or 'ms'")
    refused('load = "x.h5"\n', r"trials\[1\] has unknown keys \['load'\]; a trial has name and "
                               "either loads or ms")
    refused('ms = "gait.h5"\n', r"trials\[1\]\.ms = 'gait\.h5' must be a table \[trials\.ms\] "
                                "with source = 'opensim'")
    refused(base.replace('source = "opensim"\n', ""),
            r"trials\[1\]\.ms needs the key 'source'; known sources: 'opensim' "
            r"\(msfe\.ms\.loads\.opensim_loads\)")
    refused(base.replace('"opensim"', '"simm"'),
            r"trials\[1\]\.ms\.source = 'simm' unknown; known sources: 'opensim'")
    refused(base.replace('"opensim"', '"anybody"'),
            r"source = 'anybody' unknown \(msfe\.ms\.io\.anybody reads AnyBody HDF5 outputs, "
            r"but msfe\.ms\.loads has no AnyBody load route yet: .*give it as loads\); known "
            r"sources: 'opensim'")
    refused(base.replace("forces = ", "force = "),
            r"trials\[1\]\.ms has unknown keys \['force'\]; allowed with source = 'opensim': "
            r"source \(.*\); model \(.*\); kinematics .*; forces .*; reactions .*; grf .*; "
            r"side .*; knee_markers .*; quadriceps .*; body_weight")
    refused("\n".join(ln for ln in base.splitlines() if not ln.startswith(("forces", "reac")))
            + "\n", r"trials\[1\]\.ms \(source = 'opensim'\) needs the keys \['forces', "
                    r"'reactions'\]: forces = static optimization")
    refused(base.replace("walk1_Kinematics", "walk2_Kinematics"),
            r"trials\[1\]\.ms\.kinematics = '\.\./.*/subject01_walk2_Kinematics\.sto' does not "
            r"exist \(resolved to /.*/fe_models/gait/gait2392_subject01/"
            r"subject01_walk2_Kinematics\.sto\)")
    refused(base.split("grf = ")[0] + "grf = 3\n", r"trials\[1\]\.ms\.grf = 3 must be a path")
    refused(ms_table(tmp_path, side="up"), r"trials\[1\]\.ms\.side = 'up' must be 'right' or "
                                           "'left'")
    refused(ms_table(tmp_path, knee_markers=["R.Knee.Lat"]),
            r"trials\[1\]\.ms\.knee_markers = \['R\.Knee\.Lat'\] must be a list of 2 names")
    refused(ms_table(tmp_path, quadriceps=[]), r"trials\[1\]\.ms\.quadriceps = \[\] must be a "
                                               "list of names")
    refused(ms_table(tmp_path, body_weight=-700), r"trials\[1\]\.ms\.body_weight = -700 must be "
                                                  "a positive number in N")


def test_cohort_ms_trials_use_the_subject_folder(tmp_path):
    f = tmp_path / "cohort.toml"
    text = (f'[study]\nname = "c"\nreference = "normal"\nout = "out"\n[[subjects]]\n'
            f'name = "s1"\nknee = "{KNEE}"\n[[subjects.trials]]\nname = "normal"\n'
            f'loads = "{LOADS}"\n[[subjects.trials]]\nname = "gait2392"\n')
    f.write_text(text + ms_table(tmp_path, header="[subjects.trials.ms]"))
    st = load_study(f)
    sub = st.subjects[0]
    assert sub.trials[1].ms.where == "subjects[0].trials[1].ms"
    out = tmp_path / "out"
    assert trial_loads(st, out, sub, sub.trials[1]) == out / "s1" / "gait2392" / "loads.h5"
    assert trial_loads(st, out, sub, sub.trials[0]) == LOADS.resolve()
    f.write_text(text + ms_table(tmp_path, header="[subjects.trials.ms]").replace("grf", "GRF"))
    with pytest.raises(StudyError, match=r"subjects\[0\]\.trials\[1\]\.ms has unknown keys "
                                         r"\['GRF'\]"):
        load_study(f)
    f.write_text(text + 'ms = 1\n')
    with pytest.raises(StudyError, match=r"subjects\[0\]\.trials\[1\]\.ms = 1 must be a table "
                                         r"\[subjects\.trials\.ms\]"):
        load_study(f)


def test_bundled_example_study_names_the_bundled_opensim_outputs():
    from msfe.studies.commands import DEFAULT_STUDY

    st = load_study(DEFAULT_STUDY.parents[1] / "example_ms_study" / "study.toml")
    (tr,) = st.trials
    assert tr.loads is None and tr.ms.function == "opensim_loads" and tr.ms.options == {}
    assert tr.ms.files == {k: v.resolve() for k, v in bundled_gait2392().items()}
    assert st.knee == KNEE.resolve()
