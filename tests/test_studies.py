"""`msfe run`: the study file, its checks, and the stages (loads, knee, FE, report).

The coarse knee's full stance takes ~7 min (the slow plausibility test runs it); the
FE-stage tests here run it with options that make it fail at once (max_iter = 2, dt_min =
0.02 s) and assert that the failure is reported with its diagnosis and the study still
writes its report."""

import json

import h5py
import numpy as np
import pytest

from msfe.cli import main
from msfe.studies.commands import DEFAULT_STUDY
from msfe.studies.study import StudyError, load_study

FE_MODELS = DEFAULT_STUDY.parents[1]
COARSE = FE_MODELS / "default_knee_coarse" / "study.toml"
KNEE = FE_MODELS / "default_knee_coarse" / "knee.toml"
LOADS = FE_MODELS / "gait" / "default_loads.h5"
QUICK_FAIL = "[options]\nframes = 3\nmax_iter = 2\ndt_min = 0.02\n"


def study_file(tmp_path, trials=(("normal", LOADS),), options=QUICK_FAIL, reference="normal",
               knee=KNEE):
    f = tmp_path / "study.toml"
    text = f'[study]\nname = "t"\nknee = "{knee}"\nreference = "{reference}"\nout = "out"\n'
    for name, loads in trials:
        text += f'[[trials]]\nname = "{name}"\nloads = "{loads}"\n'
    f.write_text(text + options)
    return f


def test_coarse_study_reports_the_failing_fe_stage(tmp_path, capsys):
    f = study_file(tmp_path)
    assert main(["run", str(f), "--out", str(tmp_path / "o"), "--jobs", "1",
                 "--log", str(tmp_path / "log.txt")]) == 0
    out = capsys.readouterr().out
    assert "loads normal: 80 frames" in out and "trial 1/1 normal: failed" in out
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    # the bundled loads come from gait2392, whose knee reaction peaks near 3.7 BW
    assert s["trials"]["normal"]["peak_axial_BW"] == pytest.approx(3.70, abs=0.02)
    assert s["stages"]["loads"] == "done" and s["stages"]["knee"] == "done"
    assert s["stages"]["fe_stance"].startswith("0 of 1 trial(s) finished; 1 failed")
    fe = s["trials"]["normal"]["fe"]
    assert fe["status"] == "failed" and "did not converge" in fe["diagnosis"]
    assert fe["frames_simulated"] == 3 and fe["frames_total"] == 80
    # the three stance frames at 0.01 s after the two 0.1 s preparatory steps
    assert fe["t_end"] == pytest.approx(0.22)
    tdir = tmp_path / "o" / "normal"
    assert json.loads((tdir / "metrics.json").read_text())["diagnosis"] == fe["diagnosis"]
    assert "did not converge" in (tdir / "progress.log").read_text()
    with h5py.File(tdir / "results.h5") as h:
        assert int(h.attrs["n_committed"]) == fe["increments"] == 0
    rep = (tmp_path / "o" / "report.md").read_text()
    assert "| normal | 80 |" in rep and "**normal failed**: step 'contact' did not converge" in rep
    assert "| normal | n/a | n/a | n/a | n/a |" in (tmp_path / "o" / "table2.md").read_text()
    assert (tdir / "loads.png").exists() and (tmp_path / "o" / "knee" / "knee.png").exists()
    log = (tmp_path / "log.txt").read_text()
    assert "[normal]   cut back at t = 0.025 s" in log and log.count("\n") >= 6


def test_fe_stage_can_be_switched_off(tmp_path):
    from msfe.studies.study import run_study

    s = run_study(load_study(study_file(tmp_path, options="[options]\nfe = false\n")),
                  progress=lambda m: None)
    assert s["stages"]["fe_stance"] == "skipped ([options] fe = false)"
    assert not (tmp_path / "out" / "normal" / "results.h5").exists()


def test_study_without_its_reference_trial_is_refused(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(COARSE.read_text().replace('reference = "normal"', 'reference = "toe_out"')
                 .replace('"knee.toml"', f'"{KNEE}"')
                 .replace('"../gait/default_loads.h5"', f'"{LOADS}"'))
    with pytest.raises(StudyError, match="reference trial 'toe_out' is not among the trials"):
        load_study(f)


def test_missing_files_and_trials_named(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[study]\nname="x"\nknee="k.toml"\nreference="a"\nout="o"\n')
    with pytest.raises(StudyError, match=r"no \[\[trials\]\]"):
        load_study(f)
    f.write_text(f.read_text() + f'[[trials]]\nname="a"\nloads="{LOADS}"\n')
    with pytest.raises(StudyError, match="knee = 'k.toml' does not exist"):
        load_study(f)
    f.write_text(f.read_text().replace(str(LOADS), "missing.h5"))
    with pytest.raises(StudyError, match=r"trials\[0\].loads = 'missing.h5' does not exist"):
        load_study(f)


def _loads_variant(tmp_path, name, **attrs):
    p = tmp_path / f"{name}.h5"
    p.write_bytes(LOADS.read_bytes())
    with h5py.File(p, "a") as h:
        h.attrs.update(attrs)
    return p


def test_loads_in_the_wrong_frame_or_units_are_refused(tmp_path):
    bad = _loads_variant(tmp_path, "femoral", frame="femoral_FEA")
    with pytest.raises(StudyError, match=r"trials\[0\]\.loads = .*femoral\.h5.*frame 'femoral_FEA'"):
        load_study(study_file(tmp_path, trials=(("normal", bad),)))
    units = json.dumps({"length": "m", "force": "N", "moment": "N m", "time": "s", "angle": "deg"})
    bad = _loads_variant(tmp_path, "metres", units=units)
    with pytest.raises(StudyError, match=r"units\['length'\] = 'm', msfe uses 'mm'; convert"):
        load_study(study_file(tmp_path, trials=(("normal", bad),)))
    # metadata says N but the forces are kN: the axial force is 0.0037 body weights
    from msfe.loadhistory import LoadHistory

    lh = LoadHistory.from_hdf5(LOADS)
    for k in ("F_femur", "F_patella"):
        setattr(lh, k, getattr(lh, k) / 1000.0)
    lh.to_hdf5(tmp_path / "kN.h5")
    with pytest.raises(StudyError, match=r"peak axial force .* body weights .* not in N"):
        load_study(study_file(tmp_path, trials=(("normal", tmp_path / "kN.h5"),)))


def test_trial_names_are_folder_names(tmp_path):
    with pytest.raises(StudyError, match=r"trials\[1\].name = 'toe out' names a folder"):
        load_study(study_file(tmp_path, trials=(("normal", LOADS), ("toe out", LOADS))))
    with pytest.raises(StudyError, match=r"trials names \['normal'\] more than once"):
        load_study(study_file(tmp_path, trials=(("normal", LOADS), ("normal", LOADS))))
    with pytest.raises(StudyError, match="a trial named 'knee'"):
        load_study(study_file(tmp_path, trials=(("normal", LOADS), ("knee", LOADS))))


def test_unknown_or_bad_options_are_named(tmp_path):
    with pytest.raises(StudyError, match=r"\[options\] 'frame' unknown; known: fe"):
        load_study(study_file(tmp_path, options="[options]\nframe = 3\n"))
    with pytest.raises(StudyError, match=r"\[options\] stance_end = 'short' must be a float"):
        load_study(study_file(tmp_path, options='[options]\nstance_end = "short"\n'))
    with pytest.raises(StudyError, match=r"frames = 1 must be at least 2"):
        load_study(study_file(tmp_path, options="[options]\nframes = 1\n"))
    with pytest.raises(StudyError, match=r"contact_blend = 1.5 must be 0 \(off\) or in"):
        load_study(study_file(tmp_path, options="[options]\ncontact_blend = 1.5\n"))
    assert load_study(study_file(tmp_path, options="[options]\ncontact_blend = 0\n"))


def test_a_recipe_that_does_not_mesh_is_named(tmp_path):
    from msfe.studies.study import run_study

    bad = tmp_path / "knee.toml"
    bad.write_text(KNEE.read_text().replace("outer_radius = 20.0", "outer_radius = 10.0"))
    st = load_study(study_file(tmp_path, knee=bad, options="[options]\nfe = false\n"))
    with pytest.raises(StudyError, match=r"study\.toml: knee = .*knee\.toml does not mesh: .*"
                                         r"outer_radius must exceed inner_radius"):
        run_study(st, progress=lambda m: None)


def test_cut_stance_keeps_the_first_frames():
    from msfe.loadhistory import LoadHistory
    from msfe.studies.trial import cut_stance

    lh = LoadHistory.from_hdf5(LOADS)
    dt = lh.time[1] - lh.time[0]
    c = cut_stance(lh, stance_end=2.5 * dt)
    assert c.n == 3 and np.array_equal(c.F_femur, lh.F_femur[:3])
    assert c.stance[-1] == lh.stance[2]  # stance percent of the full trial
    assert cut_stance(lh, frames=5, stance_end=10.0).n == 5
    assert cut_stance(lh) is lh
    with pytest.raises(ValueError, match="keep at least 2 frames"):
        cut_stance(lh, stance_end=0.1 * dt)


def test_an_stl_spec_without_femoral_cartilage_is_refused_with_the_reason(tmp_path):
    """The bundled smith2019 set has no femoral cartilage (nor landmarks): a study cannot
    make a knee of it and says why (tests/test_knee_stl_model.py runs a complete spec)."""
    stl = FE_MODELS / "knee_healthy_smith2019" / "stl.toml"
    with pytest.raises(StudyError, match=r"knee = .*stl\.toml: .*a knee model needs every part "
                                         r".*no \['femoral_cartilage'\]"):
        load_study(study_file(tmp_path, knee=stl))


def test_an_incomplete_material_set_is_refused(tmp_path):
    f = study_file(tmp_path)
    lib = FE_MODELS.parent / "material_library" / "halonen2017_knee.toml"
    f.write_text(f.read_text().replace('out = "out"', f'out = "out"\nmaterials = "{lib}"'))
    try:
        from msfe.knee.fe_model import materials_from_library

        materials_from_library(lib)
    except ValueError as exc:  # today: Table 1 values still missing
        with pytest.raises(StudyError, match=r"materials = .*halonen2017_knee\.toml: .*"):
            load_study(f)
        assert "incomplete" in str(exc)
    else:
        assert load_study(f).materials == lib


def test_contact_blend_option_reaches_the_knee_contact_pairs(tmp_path):
    """[options] contact_blend sets Contact.blend on every contact pair of the trial model
    (the paper-sized default study sets 0.1); a value outside Contact's range is refused
    when the model is set up."""
    from dataclasses import replace

    from msfe.fe.contact import Contact
    from msfe.fe.model import ModelError
    from msfe.fe.system import System
    from msfe.studies.study import load_study, trial_specs
    from msfe.studies.trial import build_trial_model

    assert load_study(FE_MODELS / "default_knee" / "study.toml").options["contact_blend"] == 0.1
    spec = trial_specs(load_study(COARSE), tmp_path)[0]
    assert spec.contact_blend == 0.0
    model = build_trial_model(replace(spec, contact_blend=0.2, frames=2))[3]
    blends = {i.blend for i in model.interactions if isinstance(i, Contact)}
    assert blends == {0.2}
    model = build_trial_model(replace(spec, contact_blend=0.01, frames=2))[3]
    with pytest.raises(ModelError, match="blend must be 0"):
        System(model)


def test_rim_fade_option_reaches_the_named_contact_pairs(tmp_path):
    """[options] rim_fade = {pair = width} sets Contact.tol_outside of the pairs it names
    (the paper-sized study: the meniscofemoral pairs 0.1), the others keep Contact's 0.05;
    an unknown pair, a width outside (0, contact_blend] or (0, 1), and a non-table are
    refused with the file and the field."""
    from msfe.fe.contact import Contact
    from msfe.studies.study import trial_specs
    from msfe.studies.trial import build_trial_model

    fine = load_study(FE_MODELS / "default_knee" / "study.toml").options
    assert fine["rim_fade"] == {"fm_medial": 0.1, "fm_lateral": 0.1}
    opts = "[options]\nframes = 2\nrim_fade = { fm_medial = 0.2, tf_lateral = 0.07 }\n"
    spec = trial_specs(load_study(study_file(tmp_path, options=opts)), tmp_path)[0]
    fades = {i.name: i.tol_outside for i in build_trial_model(spec)[3].interactions
             if isinstance(i, Contact)}
    assert fades.pop("fm_medial") == 0.2 and fades.pop("tf_lateral") == 0.07
    assert set(fades.values()) == {0.05} and len(fades) == 5
    bad = [("rim_fade = { fm_middle = 0.1 }", r"rim_fade.fm_middle: no such contact pair"),
           ("rim_fade = { fm_medial = 1.0 }", r"rim_fade.fm_medial = 1.0 must be a number in \(0, 1\)"),
           ("contact_blend = 0.1\nrim_fade = { pf = 0.2 }", r"rim_fade.pf = 0.2 must be .* \(0, 0.1\]"),
           ("rim_fade = { pf = true }", r"rim_fade.pf = True must be a number"),
           ("rim_fade = 0.1", r"\[options\] rim_fade = 0.1 must be a dict")]
    for text, msg in bad:
        with pytest.raises(StudyError, match=msg) as err:
            load_study(study_file(tmp_path, options=f"[options]\n{text}\n"))
        assert "study.toml" in str(err.value)


def test_solver_options_of_the_study_reach_the_trial_model(tmp_path):
    """[options] max_iter, late_on_stall, forecast and grow_after are the trial model's
    SolverOptions and stance_dt_max its stance step's dt_max
    (the knee's own, KNEE_OPTIONS, keep both rules off; the coarse study turns
    late_on_stall on); a non-boolean rule is refused."""
    from msfe.knee.fe_model import KNEE_OPTIONS
    from msfe.studies.study import trial_specs
    from msfe.studies.trial import build_trial_model

    opts = ("[options]\nframes = 2\nmax_iter = 25\nlate_on_stall = true\nforecast = true\n"
            "grow_after = 3\nstance_dt_max = 0.004\n")
    spec = trial_specs(load_study(study_file(tmp_path, options=opts)), tmp_path)[0]
    model = build_trial_model(spec)[3]
    o = model.options
    assert (o.max_iter, o.late_on_stall, o.forecast, o.grow_after) == (25, True, True, 3)
    # the stance step's largest time step; the other steps keep theirs
    assert [s.dt_max for s in model.steps] == [None, None, 0.004]
    assert o.tail_reuse == KNEE_OPTIONS.tail_reuse and o.rtol_late == KNEE_OPTIONS.rtol_late
    spec = trial_specs(load_study(study_file(tmp_path, options="[options]\nframes = 2\n")),
                       tmp_path)[0]
    o = build_trial_model(spec)[3].options
    assert not (o.late_on_stall or o.forecast) and o.max_iter == 15 and o == KNEE_OPTIONS
    coarse = load_study(DEFAULT_STUDY.parents[1] / "default_knee_coarse" / "study.toml")
    assert trial_specs(coarse, tmp_path, verbose=False)[0].solver == {"late_on_stall": True}
    with pytest.raises(StudyError, match=r"\[options\] forecast = 1 must be a bool"):
        load_study(study_file(tmp_path, options="[options]\nforecast = 1\n"))
