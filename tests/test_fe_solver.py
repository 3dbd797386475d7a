"""Solver behaviour: quadratic Newton convergence, kill-and-resume, failure diagnosis, output."""

import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from msfe.fe.linear import pardiso_available
from msfe.fe.mesh import structured_box
from msfe.fe.model import Block, Model, Prescribed, Step, ramp
from msfe.fe.results import export_xdmf, read_results
from msfe.fe.solver import ConvergenceError, newton_orders, solve

MODEL_SRC = textwrap.dedent(
    """
    from msfe.fe.mesh import structured_box
    from msfe.fe.model import Block, Model, Prescribed, Pressure, Step, ramp

    def build():
        mesh = structured_box(2, 2, 6, (1.0, 1.0, 1.0))
        blocks = [Block("c", "all", "neo_hookean", {"E": 0.5, "nu": 0.1},
                        permeability={"law": "strain_dependent", "k0": 2e-3, "M": 4.0})]
        bcs = [Prescribed("xmin", "ux"), Prescribed("xmax", "ux"), Prescribed("ymin", "uy"),
               Prescribed("ymax", "uy"), Prescribed("zmin", "uz"), Prescribed("zmax", "p")]
        return Model(mesh, blocks, prescribed=bcs,
                     pressures=[Pressure("zmax", 0.1, ramp(0.0, 100.0))],
                     steps=[Step("ramp", 100.0, 5.0), Step("hold", 600.0, 20.0, dt_max=80.0)],
                     name="resume_column")
    """
)


@pytest.fixture
def model_module(tmp_path, monkeypatch):
    (tmp_path / "resume_model.py").write_text(MODEL_SRC)
    monkeypatch.syspath_prepend(str(tmp_path))
    import importlib

    import resume_model

    importlib.reload(resume_model)
    return resume_model


def test_newton_converges_quadratically_on_large_strain_poroelastic_column(model_module):
    summary = solve(model_module.build())
    orders = newton_orders(summary.logs)
    assert len(orders) > 10, "too few increments with enough iterations to measure the rate"
    assert np.median(orders) > 1.8, f"observed Newton orders {orders}"


def test_killed_run_resumes_to_the_same_results(model_module, tmp_path):
    ref = tmp_path / "ref.h5"
    solve(model_module.build(), str(ref))
    part = tmp_path / "part.h5"
    script = (
        f"import sys; sys.path.insert(0, {str(tmp_path)!r})\n"
        "from resume_model import build\n"
        "from msfe.fe.solver import solve\n"
        f"solve(build(), {str(part)!r}, progress=lambda s: print(s, flush=True))\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "NUMBA_NUM_THREADS": "1"})
    n = 0
    for line in proc.stdout:
        if " inc " in line:
            n += 1
            if n == 27:  # inside the second step
                proc.send_signal(signal.SIGKILL)
                break
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    done = read_results(part)["time"]
    assert 0 < len(done) < len(read_results(ref)["time"])
    solve(model_module.build(), str(part), resume=True)
    a, b = read_results(ref), read_results(part)
    assert np.array_equal(a["time"], b["time"])
    assert np.abs(a["u"] - b["u"]).max() <= 1e-12 * np.abs(a["u"]).max()
    assert np.abs(a["p"] - b["p"]).max() <= 1e-12 * np.abs(a["p"]).max()


def test_resume_refuses_results_of_another_model(model_module, tmp_path):
    path = tmp_path / "r.h5"
    m = model_module.build()
    m.steps = m.steps[:1]
    solve(m, str(path))
    other = model_module.build()
    other.blocks[0].params["E"] = 0.6
    with pytest.raises(ValueError, match="another model"):
        solve(other, str(path), resume=True)


def test_non_converging_step_stops_with_diagnosis_and_keeps_converged_increments(tmp_path):
    mesh = structured_box(1, 1, 2, (1.0, 1.0, 1.0))
    # the top pushed through the bottom: no configuration exists past full compression
    m = Model(mesh, [Block("b", "all", "neo_hookean", {"E": 1.0, "nu": 0.3})],
              prescribed=[Prescribed("xmin", "ux"), Prescribed("ymin", "uy"), Prescribed("zmin", "uz"),
                          Prescribed("zmax", "uz", -1.5, ramp(0.0, 1.0))],
              steps=[Step("crush", 1.0, 0.05, dt_min=1e-3)])
    path = tmp_path / "crush.h5"
    with pytest.raises(ConvergenceError) as err:
        solve(m, str(path))
    msg = str(err.value)
    assert "crush" in msg and "dt_min" in msg and "element" in msg
    r = read_results(path)
    assert len(r["time"]) >= 2 and np.all(np.diff(r["time"]) > 0)
    # the run's summary up to the stop travels with the error (benchmarks read it)
    summ = err.value.summary
    assert summ.increments == len(r["time"]) and summ.cutbacks > 0 and summ.seconds > 0


def test_xdmf_export_reads_back(tmp_path, monkeypatch):
    import meshio

    monkeypatch.chdir(tmp_path)  # meshio's reader resolves the heavy-data file from the cwd
    mesh = structured_box(2, 1, 1)
    m = Model(mesh, [Block("b", "all", "neo_hookean", {"E": 1.0, "nu": 0.3})],
              prescribed=[Prescribed("xmin", "ux"), Prescribed("ymin", "uy"), Prescribed("zmin", "uz"),
                          Prescribed("xmax", "ux", 0.1, ramp(0.0, 1.0))],
              steps=[Step("s", 1.0, 0.5)])
    solve(m, str(tmp_path / "r.h5"))
    with pytest.raises(ValueError, match="results file itself"):
        export_xdmf(tmp_path / "r.h5", tmp_path / "r.xdmf")
    out = export_xdmf(tmp_path / "r.h5", tmp_path / "r_view.xdmf")
    with meshio.xdmf.TimeSeriesReader(str(out)) as rd:
        pts, cells = rd.read_points_cells()
        assert rd.num_steps == 2
        t, pd, _ = rd.read_data(1)
    assert t == pytest.approx(1.0)
    assert pd["u"][mesh.node_sets["xmax"], 0] == pytest.approx(0.1)


def test_extrapolated_start_reaches_the_same_states_in_fewer_iterations(model_module, tmp_path):
    """SolverOptions.extrapolate: each increment after the first of a step starts from
    x_n + (x_n - x_n-1) dt / dt_prev. Same converged states (to the Newton tolerance) on
    the large-strain poroelastic column, fewer Newton iterations under its smooth ramp."""
    from dataclasses import replace

    base = model_module.build()
    plain = solve(base, str(tmp_path / "p.h5"))
    extra = solve(replace(base, options=replace(base.options, extrapolate=True)),
                  str(tmp_path / "e.h5"))
    assert plain.increments == extra.increments and extra.cutbacks == 0
    assert extra.iterations < 0.9 * plain.iterations, (extra.iterations, plain.iterations)
    a, b = read_results(tmp_path / "p.h5"), read_results(tmp_path / "e.h5")
    assert np.allclose(a["time"], b["time"])
    scale = np.abs(a["u"]).max()
    assert np.abs(a["u"] - b["u"]).max() < 1e-6 * scale
    assert np.abs(a["p"] - b["p"]).max() < 1e-6 * np.abs(a["p"]).max()


def test_force_tolerance_ignores_the_moment_reaction_of_a_prescribed_rotation(tmp_path):
    """The force tolerance is rtol * max(first residual, 2-norm of the force reactions): the
    moment reaction (N mm) of a prescribed rotation is not a force. A 20 mm bar bent by
    its tied top's rotation: at the first iterate the moment reaction makes the 2-norm of
    all reactions 4x that of the forces; counting it loosened the knee's tolerance to 8-80 N."""
    from msfe.fe.model import ReferencePoint, RPPrescribed, SolverOptions
    from msfe.fe.system import System

    mesh = structured_box(1, 1, 4, (2.0, 2.0, 20.0))
    rp = ReferencePoint("top", (1.0, 1.0, 20.0), tie=["zmax"],
                        prescribed=[RPPrescribed("rx", 0.02, ramp(0, 1))]
                        + [RPPrescribed(d, 0.0) for d in ("ux", "uy", "uz", "ry", "rz")])
    m = Model(mesh, [Block("b", "all", "neo_hookean", {"E": 10.0, "nu": 0.3})],
              prescribed=[Prescribed("zmin", d) for d in ("ux", "uy", "uz")],
              steps=[Step("bend", 1.0, 0.5)], reference_points=[rp],
              options=SolverOptions(rtol=1e-6, etol=None, dtol=None, extrapolate=False))
    s = solve(m, str(tmp_path / "bend.h5"))
    # the first iterate of increment 1 (plain start: the last state with t's prescriptions)
    sy = System(m)
    x, hist = sy.initial_state()
    x1 = x.copy()
    sy.prescribe(x1, 0.5)
    R, react = sy.residual(sy.evaluate(x1, x, hist, 0.5, 0.5, want_K=False), x1, 0.5)
    fixed = sy.fixed_at(0.5)
    forces = np.linalg.norm(react[fixed][~sy.is_rot[fixed]])
    assert np.linalg.norm(react[fixed]) > 3 * forces
    assert s.logs[0].residuals[0][0] == pytest.approx(np.linalg.norm(R), rel=1e-12)
    assert s.logs[0].tol[0] == pytest.approx(1e-6 * max(np.linalg.norm(R), forces), rel=1e-9)


def test_alternative_tolerance_accepts_a_residual_floor_after_late_iters(tmp_path):
    """SolverOptions.rtol_late (CalculiX's R_p after I_P iterations): a force tolerance
    below round-off (1e-30 of the reaction) is never met, so the plain run stops at dt_min;
    with rtol_late 1e-8 after 4 iterations every increment is accepted at that tolerance,
    flagged in its log and progress line, at the states of a run with rtol 1e-8."""
    from dataclasses import replace

    from msfe.fe.model import SolverOptions

    mesh = structured_box(1, 1, 2, (1.0, 1.0, 1.0))
    base = Model(mesh, [Block("b", "all", "neo_hookean", {"E": 1.0, "nu": 0.3})],
                 prescribed=[Prescribed("xmin", "ux"), Prescribed("ymin", "uy"),
                             Prescribed("zmin", "uz"),
                             Prescribed("zmax", "uz", -0.3, ramp(0.0, 1.0))],
                 steps=[Step("squash", 1.0, 0.25, dt_min=0.05)],
                 options=SolverOptions(rtol=1e-30, atol_u=1e-300, etol=None, dtol=None))
    with pytest.raises(ConvergenceError):
        solve(base, str(tmp_path / "strict.h5"))
    lines = []
    late = replace(base, options=replace(base.options, rtol_late=1e-8, late_iters=4))
    s = solve(late, str(tmp_path / "late.h5"), progress=lines.append)
    assert s.cutbacks == 0 and s.increments == 4
    for lg in s.logs:
        assert lg.late and len(lg.residuals) == 5  # accepted at the 4th iteration's state
        assert lg.residuals[-1][0] <= lg.tol[0]
    assert all("alternative tolerance" in ln for ln in lines if " inc " in ln)
    ref = solve(replace(base, options=replace(base.options, rtol=1e-8)), str(tmp_path / "ref.h5"))
    assert not any(lg.late for lg in ref.logs)
    a, b = read_results(tmp_path / "late.h5"), read_results(tmp_path / "ref.h5")
    # rtol_late times the load carried: the sum of the force reactions' magnitudes at the
    # iterate judged (the accepted state's); their 2-norm, which falls with mesh
    # refinement, would be 40 % lower
    r = a["reaction"][:, :, :3]
    load, l2 = np.abs(r).sum(axis=(1, 2)), np.linalg.norm(r.reshape(len(r), -1), axis=1)
    assert [lg.tol[0] for lg in s.logs] == pytest.approx(1e-8 * load, rel=1e-9)
    assert np.all(l2 < 0.7 * load)
    assert np.abs(a["u"] - b["u"]).max() < 1e-9


class _ForceJump:
    """A test interaction: a force of +-f at one DOF, its sign that of x[dof] - u0, no
    tangent. With u0 at the equilibrium of the model without it, no state has a residual
    below ~f: the floor a contact point switching facets makes (theory A, "Convergence")."""

    def __init__(self, dof, u0, f):
        self.name, self.dof, self.u0, self.f = "jump", dof, u0, f

    def setup(self, system):
        pass

    def evaluate(self, system, x, t, want_K):
        from msfe.fe.interactions import Contribution

        return Contribution(np.array([self.dof]),
                            np.array([self.f if x[self.dof] > self.u0 else -self.f]))


@pytest.mark.skipif(not pardiso_available(), reason="reuses Pardiso's factorisation")
def test_tail_reuse_steps_with_the_last_factorisation_in_a_residual_floor(tmp_path):
    """SolverOptions.tail_reuse: in a residual floor (line search backtracking, residual
    falling by < 30 %, within 30x the alternative tolerance) Newton steps with the last
    factorisation. A squashed cube with a force jump at the equilibrium of one lateral
    DOF: with and without the reuse the increment is accepted at the alternative
    tolerance after late_iters iterations with the same residuals and state, the reuse
    with fewer factorisations; without the jump (quadratic convergence) nothing is reused."""
    from dataclasses import replace

    base, jump = _jump_cube(tmp_path, linear_solver="pardiso")
    plain = solve(replace(base, options=replace(base.options, tail_reuse=True)),
                  str(tmp_path / "plain_reuse.h5"))
    assert plain.reused == 0 and plain.iterations == 3
    u0 = read_results(tmp_path / "plain_reuse.h5")["u"][-1]
    runs = {}
    for tail in (False, True):
        m = replace(base, interactions=[jump], options=replace(base.options, tail_reuse=tail))
        lines = []
        s = solve(m, str(tmp_path / f"jump{tail}.h5"), progress=lines.append)
        assert (f"({s.reused} with the last factorisation)" in lines[-1]) == tail
        assert s.increments == 1 and s.cutbacks == 0
        lg = s.logs[-1]
        assert lg.late and len(lg.residuals) == 10  # accepted after late_iters = 9
        assert min(r[0] for r in lg.residuals) > 1e-3  # the floor: never below f
        runs[tail] = s, read_results(tmp_path / f"jump{tail}.h5")["u"][-1]
    (s0, x0), (s1, x1) = runs[False], runs[True]
    assert s0.reused == 0 and s1.reused >= 2 and s1.logs[-1].reused == s1.reused
    assert s1.linear["factorisations"] == s0.linear["factorisations"] - s1.reused
    assert np.allclose([r[0] for r in s1.logs[-1].residuals],
                       [r[0] for r in s0.logs[-1].residuals], rtol=1e-3)
    assert np.abs(x1 - x0).max() < 1e-6 and np.abs(x1 - u0).max() < 1e-3


def _jump_cube(tmp_path, **options):
    """A squashed cube with the residual-floor options (rtol_late, load scale) and the
    force jump (1e-3 N) at one lateral DOF's equilibrium without it: (model, jump)."""
    from msfe.fe.model import SolverOptions

    mesh = structured_box(2, 2, 2, (1.0, 1.0, 1.0))
    opt = dict(rtol=1e-10, rtol_late=5e-3, force_scale="load", etol=None, dtol=None,
               max_iter=30)
    opt.update(options)
    base = Model(mesh, [Block("b", "all", "neo_hookean", {"E": 1.0, "nu": 0.3})],
                 prescribed=[Prescribed("xmin", "ux"), Prescribed("ymin", "uy"),
                             Prescribed("zmin", "uz"), Prescribed("zmax", "uz", -0.3, ramp(0.0, 1.0))],
                 steps=[Step("squash", 1.0, 1.0, dt_min=0.6)], options=SolverOptions(**opt))
    solve(base, str(tmp_path / "plain.h5"))
    u0 = read_results(tmp_path / "plain.h5")["u"][-1]
    node = int(np.argmin(np.linalg.norm(mesh.nodes - [1.0, 1.0, 0.5], axis=1)))
    return base, _ForceJump(3 * node, u0[node, 0], 1e-3)


def test_late_on_stall_accepts_a_floor_below_the_alternative_tolerance_when_it_stalls(tmp_path):
    """SolverOptions.late_on_stall: a residual below the alternative tolerance whose last
    two steps each lowered it by < 30 % is accepted there, not at late_iters. In the force
    jump's floor the run with it follows the same iterates as the run without it and
    stops at the first iterate that meets the rule; with no floor (quadratic convergence)
    it changes nothing."""
    from dataclasses import replace

    from msfe.fe.solver import TAIL_RATIO

    base, jump = _jump_cube(tmp_path)
    quad = solve(replace(base, options=replace(base.options, late_on_stall=True)),
                 str(tmp_path / "quad.h5"))
    assert quad.iterations == 3 and not quad.logs[-1].late
    runs = {}
    for stall in (False, True):
        m = replace(base, interactions=[jump], options=replace(base.options, late_on_stall=stall))
        runs[stall] = solve(m, str(tmp_path / f"stall{stall}.h5")).logs[-1]
    r0 = [r[0] for r in runs[False].residuals]
    r1 = [r[0] for r in runs[True].residuals]
    assert runs[False].late and len(r0) == 10  # after late_iters = 9
    tol = runs[True].tol[0]
    first = next(i for i in range(2, len(r0)) if r0[i] <= tol and r0[i - 1] > TAIL_RATIO * r0[i - 2]
                 and r0[i] > TAIL_RATIO * r0[i - 1])
    assert first < 9 and runs[True].late and runs[True].converged
    assert r1 == pytest.approx(r0[: first + 1], rel=1e-9)
    assert min(r1) > 1e-3  # still the floor, never below the jump


def test_forecast_ends_a_solve_that_would_not_converge_within_max_iter(tmp_path, monkeypatch):
    """SolverOptions.forecast (Abaqus's I_R / I_C check): a floor above the alternative
    tolerance (the jump of 1e-3 N against 1e-5 of the load) is given up after
    FORECAST_AFTER iterations instead of max_iter = 30, with the rate in the diagnosis;
    the run without it spends the whole 30 on each attempt. (The line-search rule, which
    ends this solve one iteration earlier, is off here: the next test.)"""
    from dataclasses import replace

    import msfe.fe.solver as S
    from msfe.fe.solver import FORECAST_AFTER

    monkeypatch.setattr(S, "LS_STALL_STEPS", 100)
    base, jump = _jump_cube(tmp_path, rtol_late=1e-5)
    out = {}
    for fc in (False, True):
        m = replace(base, interactions=[jump], options=replace(base.options, forecast=fc))
        with pytest.raises(ConvergenceError) as err:
            solve(m, str(tmp_path / f"fc{fc}.h5"))
        out[fc] = err.value.summary
    lg0, lg1 = out[False].logs[-1], out[True].logs[-1]
    assert len(lg0.residuals) - 1 == 30 and "no convergence in 30 iterations" in lg0.reason
    assert len(lg1.residuals) - 1 == FORECAST_AFTER
    assert "per iteration" in lg1.reason and "within 30 iterations" in lg1.reason
    assert r"largest residual at DOFs" in lg1.reason
    assert out[True].iterations < out[False].iterations / 2


def test_forecast_ends_a_solve_whose_line_search_keeps_cutting_its_steps(tmp_path, monkeypatch):
    """The forecast's line-search rule: the jump's floor (1e-3 N, ~100x the alternative
    tolerance) makes the line search cut the steps after the 4th to s <= 0.1; at the
    first run of LS_STALL_STEPS such steps the solve is given up, before the rate rule's
    FORECAST_AFTER, with that reason. With the floor inside the band (LS_STALL_BAND
    raised to 1e3) the same solve runs on to the rate rule."""
    from dataclasses import replace

    import msfe.fe.solver as S

    base, jump = _jump_cube(tmp_path, rtol_late=1e-5)
    m = replace(base, interactions=[jump], options=replace(base.options, forecast=True))
    with pytest.raises(ConvergenceError) as err:
        solve(m, str(tmp_path / "ls.h5"))
    lg = err.value.summary.logs[-1]
    s = np.asarray(lg.steps)
    assert len(lg.residuals) - 1 < S.FORECAST_AFTER
    assert np.all(s[-S.LS_STALL_STEPS:] < S.LS_STALL_S)
    assert not np.all(s[-S.LS_STALL_STEPS - 1:] < S.LS_STALL_S)  # given up at the first run
    assert "the line search cut the last 3 Newton steps" in lg.reason
    monkeypatch.setattr(S, "LS_STALL_BAND", 1e3)
    with pytest.raises(ConvergenceError) as err:
        solve(m, str(tmp_path / "band.h5"))
    lg = err.value.summary.logs[-1]
    assert len(lg.residuals) - 1 == S.FORECAST_AFTER and "per iteration" in lg.reason


def test_forecast_leaves_a_floor_below_the_alternative_tolerance_to_late_iters(tmp_path):
    """A floor below the alternative tolerance (5e-3 of the load) that creeps up is, with
    forecast on, accepted at late_iters = 9 as without it: the forecast (from
    FORECAST_AFTER = 8 iterations; a rising residual never reaches a tolerance) must not
    give up a residual that already meets the tolerance it forecasts (before: given up at
    iteration 8 and cut back below dt_min, as the paper-sized knee's 2.3 N floor against
    3.29 N at t = 0.388 s)."""
    from dataclasses import replace

    from msfe.fe.solver import FORECAST_AFTER

    class Rising(_ForceJump):  # the floor creeps up: 2 % per evaluation
        def evaluate(self, system, x, t, want_K):
            self.f *= 1.02
            return super().evaluate(system, x, t, want_K)

    base, jump = _jump_cube(tmp_path)
    logs = {}
    for fc in (False, True):
        rising = Rising(jump.dof, jump.u0, jump.f)
        m = replace(base, interactions=[rising], options=replace(base.options, forecast=fc))
        logs[fc] = solve(m, str(tmp_path / f"below{fc}.h5")).logs[-1]
    assert FORECAST_AFTER < base.options.late_iters
    r = [x[0] for x in logs[True].residuals]
    assert r[FORECAST_AFTER] > r[FORECAST_AFTER - 4] > 1e-3  # rising at the forecast
    for lg in logs.values():
        assert lg.converged and lg.late and len(lg.residuals) == 10
        assert lg.residuals[-1][0] <= lg.tol[0]
    assert r == pytest.approx([x[0] for x in logs[False].residuals], rel=1e-12)


def test_load_force_scale_judges_forces_against_the_load_carried(tmp_path):
    """SolverOptions(force_scale="load"): the force tolerance is rtol times the sum of the
    force reactions' magnitudes at the iterate judged, not the first residual (a poor
    start must not loosen it); an unknown scale is refused by name."""
    from dataclasses import replace

    from msfe.fe.model import ModelError, SolverOptions

    mesh = structured_box(1, 1, 8, (1.0, 1.0, 1.0))
    base = Model(mesh, [Block("b", "all", "neo_hookean", {"E": 1.0, "nu": 0.3})],
                 prescribed=[Prescribed("xmin", "ux"), Prescribed("ymin", "uy"),
                             Prescribed("zmin", "uz"),
                             Prescribed("zmax", "uz", -0.3, ramp(0.0, 1.0))],
                 steps=[Step("squash", 1.0, 0.25)],
                 options=SolverOptions(rtol=1e-6, etol=None, dtol=None, predictor=False))
    res = solve(base, str(tmp_path / "res.h5"))
    load = solve(replace(base, options=replace(base.options, force_scale="load")),
                 str(tmp_path / "load.h5"))
    r = read_results(tmp_path / "load.h5")["reaction"][:, :, :3]
    carried = np.abs(r).sum(axis=(1, 2))
    for lr, ll, c in zip(res.logs, load.logs, carried, strict=True):
        # without the predictor the first iterate is the last state with the new top
        # displacement, all of it in the top element layer: a first residual far above
        # the reactions
        assert lr.tol[0] >= 1e-6 * lr.residuals[0][0]
        assert lr.residuals[0][0] > 2 * c
        assert ll.tol[0] == pytest.approx(1e-6 * c, rel=1e-9)
        assert ll.tol[0] < 0.5 * lr.tol[0]
    with pytest.raises(ModelError, match="force_scale must be"):
        solve(replace(base, options=replace(base.options, force_scale="first")),
              str(tmp_path / "bad.h5"))


def test_an_interrupted_solve_keeps_its_summary(tmp_path):
    """A KeyboardInterrupt (Ctrl-C, or a caller's time budget raised from the progress
    callback) ends the solve with the run's summary attached, as a ConvergenceError does,
    and the increments written before it readable."""
    mesh = structured_box(1, 1, 2, (1.0, 1.0, 1.0))
    model = Model(mesh, [Block("b", "all", "neo_hookean", {"E": 1.0, "nu": 0.3})],
                  prescribed=[Prescribed("xmin", "ux"), Prescribed("ymin", "uy"),
                              Prescribed("zmin", "uz"),
                              Prescribed("zmax", "uz", -0.3, ramp(0.0, 1.0))],
                  steps=[Step("squash", 1.0, 0.125)])
    seen = []

    def progress(line):
        seen.append(line)
        if len(seen) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt) as info:
        solve(model, str(tmp_path / "r.h5"), progress=progress)
    s = info.value.summary
    assert s.increments == 3 and s.iterations >= 3 and len(s.logs) == 3
    assert len(read_results(tmp_path / "r.h5")["time"]) == 2  # the third was not yet written


def _unit_cube_system():
    """A unit neo-Hookean cube on its base: (mesh, model, System, x, history)."""
    from msfe.fe.model import SolverOptions
    from msfe.fe.system import System

    mesh = structured_box(1, 1, 1, (1.0, 1.0, 1.0))
    m = Model(mesh, [Block("b", "all", "neo_hookean", {"E": 1.0, "nu": 0.3})],
              prescribed=[Prescribed("zmin", "uz")], steps=[Step("s", 1.0, 1.0)],
              options=SolverOptions())
    system = System(m)
    x, hist = system.initial_state()
    return mesh, m, system, x, hist


def test_line_search_halves_past_inverting_trials_to_an_admissible_point():
    """A Newton step that drives the top of a unit cube 200 mm down inverts its element
    at every trial step down to s = 1/64 (compression s * 200 > 1). The line search must
    return the first admissible point, s = 1/256 (78 % compression), with its evaluation,
    not the unevaluated s = 0.05 that would invert at the next iteration and cut the
    increment back."""
    from msfe.fe.solver import _line_search

    mesh, m, system, x, hist = _unit_cube_system()
    dx = np.zeros_like(x)
    top = mesh.node_set("zmax")
    dx[3 * top + 2] = -200.0
    R0 = -dx  # a descent direction: dx . R0 < 0
    s, ev, xs = _line_search(system, x, dx, R0, x.copy(), hist, 1.0, 1.0, m.options)
    assert s == pytest.approx(1.0 / 256.0)
    assert ev is not None and ev.fail_element < 0
    np.testing.assert_allclose(xs, x + s * dx)
    assert system.evaluate(x + 0.05 * dx, x, hist, 1.0, 1.0, want_K=False).fail_element >= 0


def _squashed_cube(t_end, **options):
    """One hex8 squashed 5 % over t_end, first dt 0.1, dt_max 1: 1-2 Newton iterations per
    increment, for the time-step controller's tests."""
    from msfe.fe.model import SolverOptions

    return Model(structured_box(1, 1, 1, (1.0, 1.0, 1.0)),
                 [Block("b", "all", "neo_hookean", {"E": 1.0, "nu": 0.3})],
                 prescribed=[Prescribed("xmin", "ux"), Prescribed("ymin", "uy"),
                             Prescribed("zmin", "uz"),
                             Prescribed("zmax", "uz", -0.05, ramp(0.0, t_end))],
                 steps=[Step("squash", t_end, 0.1, dt_max=1.0)], options=SolverOptions(**options))


@pytest.mark.parametrize("grow_after, expected", [(1, [0.1, 0.15, 0.225]), (2, [0.1, 0.1, 0.15, 0.225])])
def test_dt_grows_after_grow_after_consecutive_easy_increments(tmp_path, grow_after, expected):
    """A mildly squashed cube converges in a few iterations per increment: dt grows by 1.5
    after each easy increment by default, after the second in a row with grow_after = 2
    (Abaqus/Standard's rule), and a bad value is refused by name."""
    from msfe.fe.model import ModelError

    def model(g):
        return _squashed_cube(1.0, grow_after=g)

    s = solve(model(grow_after), str(tmp_path / "r.h5"))
    dts = [lg.dt for lg in s.logs if lg.converged]
    np.testing.assert_allclose(dts[:len(expected)], expected, rtol=1e-12)
    with pytest.raises(ModelError, match="grow_after"):
        solve(model(0), str(tmp_path / "bad.h5"))


def test_cut_ceiling_keeps_dt_below_the_dt_that_failed(tmp_path, monkeypatch):
    """SolverOptions.cut_ceiling: every attempt with dt > 0.3 fails (a stand-in for a
    contact change the increment cannot cross). Without the ceiling dt grows back past
    0.3 two easy increments after each cut-back; with cut_ceiling = 0.7 it grows to at
    most 0.7 dt_f, a ceiling rising by CEILING_RELAX = 1.1 per easy increment (the
    sequence worked by hand), so the run fails less often; an increment of <= 2
    iterations lifts the ceiling; a bad value is refused."""
    import msfe.fe.solver as S
    from msfe.fe.model import ModelError
    from msfe.fe.solver import IncrementLog

    real = S.newton

    def newton(system, lin, x, xn, hist, dt, t, summary, si, guess=None):
        if dt > 0.3:
            return False, x, None, None, IncrementLog(si, t, dt, [(1.0, 0.0)], False, "dt > 0.3")
        return real(system, lin, x, xn, hist, dt, t, summary, si, guess)

    monkeypatch.setattr(S, "newton", newton)

    def model(c):
        return _squashed_cube(3.0, cut_ceiling=c)

    # each increment of this cube takes <= 2 iterations, which lifts the ceiling
    # (CEILING_LIFT_ITERS): first with the lift off
    monkeypatch.setattr(S, "CEILING_LIFT_ITERS", 0)
    runs = {c: solve(model(c), str(tmp_path / f"c{c}.h5")) for c in (None, 0.7)}
    tried = [lg.dt for lg in runs[0.7].logs]
    np.testing.assert_allclose(tried[:8], [0.1, 0.15, 0.225, 0.3375, 0.16875, 0.253125,
                                           0.2858625, 0.31444875], rtol=1e-12)
    free = [0.1, 0.15, 0.225, 0.3375, 0.16875, 0.253125, 0.3796875]
    assert [lg.dt for lg in runs[None].logs][:7] == pytest.approx(free, rel=1e-12)
    assert runs[0.7].cutbacks < runs[None].cutbacks
    # the ceiling is controller state: a run stopped after its 5th increment (past the
    # first cut-back, below the ceiling) and resumed tries the same time steps as the run
    # straight through
    from dataclasses import replace

    m = model(0.7)
    short = replace(m, steps=[replace(m.steps[0], max_increments=4)])
    with pytest.raises(ConvergenceError, match="more than 4 increments"):
        solve(short, str(tmp_path / "part.h5"))
    rest = solve(m, str(tmp_path / "part.h5"), resume=True)
    done = [lg.dt for lg in runs[0.7].logs if lg.converged]
    np.testing.assert_allclose([lg.dt for lg in rest.logs if lg.converged], done[5:], rtol=1e-12)
    monkeypatch.setattr(S, "CEILING_LIFT_ITERS", 2)
    lifted = solve(model(0.7), str(tmp_path / "lifted.h5"))
    assert max(lg.solve_iters for lg in lifted.logs if lg.converged) <= 2
    assert [lg.dt for lg in lifted.logs][:7] == pytest.approx(free, rel=1e-12)
    with pytest.raises(ModelError, match="cut_ceiling"):
        solve(model(0.0), str(tmp_path / "bad.h5"))


@pytest.mark.parametrize("drive, s_expected", [(25.0, 1.0 / 32.0), (18.0, 0.05)])
def test_line_search_floor_step_is_taken_only_where_it_is_admissible(drive, s_expected):
    """The top of a unit cube driven `drive` mm down: the trials invert the element down
    to s = 1/16 and s = 1/32 meets the energy test, below the floor s = 0.05. With a drive
    of 25 mm the floor (1.25 mm of compression) inverts, so the admissible s = 1/32 is
    returned; with 18 mm (0.9 mm) the floor is admissible and returned, evaluated with its
    tangent for the next iteration."""
    from msfe.fe.solver import _line_search

    mesh, m, system, x, hist = _unit_cube_system()
    dx = np.zeros_like(x)
    dx[3 * mesh.node_set("zmax") + 2] = -drive
    s, ev, xs = _line_search(system, x, dx, -dx, x.copy(), hist, 1.0, 1.0, m.options)
    assert s == pytest.approx(s_expected)
    assert ev is not None and ev.fail_element < 0
    assert (ev.Kdata is not None) == (s_expected == 0.05)
    np.testing.assert_allclose(xs, x + s * dx)


def test_a_step_starts_within_its_dt_max(tmp_path):
    """A step whose dt exceeds its dt_max starts at dt_max (it used to start at dt)."""
    mesh = structured_box(1, 1, 1, (1.0, 1.0, 1.0))
    m = Model(mesh, [Block("b", "all", "neo_hookean", {"E": 1.0, "nu": 0.3})],
              prescribed=[Prescribed("xmin", "ux"), Prescribed("ymin", "uy"),
                          Prescribed("zmin", "uz"), Prescribed("zmax", "uz", -0.05, ramp(0.0, 1.0))],
              steps=[Step("squash", 1.0, 0.5, dt_max=0.1)])
    s = solve(m, str(tmp_path / "r.h5"))
    dts = [lg.dt for lg in s.logs if lg.converged]
    assert dts[0] == pytest.approx(0.1) and max(dts) <= 0.1 + 1e-12 and len(dts) == 10


@pytest.mark.parametrize("retry", [True, False])
def test_a_failed_extrapolated_start_is_retried_from_the_plain_start_only_with_retry_plain(
        monkeypatch, retry):
    """SolverOptions.retry_plain: after the extrapolated start fails, the increment is tried
    again from the plain start (the prescribed values put into the last state) at the same
    dt; without it the failure goes straight back to the time-step control (a cut-back).
    The attempts are recorded by their start: the guess, then the plain one or none."""
    from dataclasses import replace

    import msfe.fe.solver as S
    from msfe.fe.solver import IncrementLog, RunSummary

    mesh, m, system, x, hist = _unit_cube_system()
    system.model = replace(m, options=replace(m.options, predictor=False, retry_plain=retry))
    starts = []

    def failing(system_, lin, x_start, x_try, xn, hist_, dt, t, summary, step):
        starts.append(x_try.copy())
        return False, x_try, None, None, IncrementLog(step, t, dt, [(1.0, 0.0)], False, "stub")

    monkeypatch.setattr(S, "_iterate", failing)
    guess = x + 0.01
    ok, *_ = S.newton(system, None, x, x, hist, 0.1, 0.1, RunSummary(), 0, guess)
    assert not ok
    assert len(starts) == (2 if retry else 1)
    g = guess.copy()
    system.prescribe(g, 0.1)  # the guess with the prescribed values (the base's uz = 0)
    assert np.abs(g - guess).max() > 0 and np.abs(g - x).max() > 0
    np.testing.assert_allclose(starts[0], g)
    if retry:
        np.testing.assert_allclose(starts[1], x)


@pytest.mark.skipif(not pardiso_available(), reason="pypardiso not installed")
def test_inexact_newton_steps_reach_the_exact_steps_states_with_fewer_refinements(
        tmp_path, monkeypatch):
    """Mixed-precision Pardiso refines a Newton step only to LINEAR_FORCING of the force
    tolerance (relative to |R|), not to MIXED_RTOL: a bar bent and stretched through a
    reference point (a moment row in the force norm) converges in as many iterations, to
    states within the tolerance of the exact steps', with fewer refinement steps; with the
    forcing off (0) every solve is refined to MIXED_RTOL."""
    import msfe.fe.linear as L
    import msfe.fe.solver as S
    from msfe.fe.model import ReferencePoint, RPPrescribed, SolverOptions

    monkeypatch.setattr(L, "MIXED_MIN_DOF", 0)
    mesh = structured_box(2, 2, 8, (2.0, 2.0, 20.0))
    rp = ReferencePoint("top", (1.0, 1.0, 20.0), tie=["zmax"],
                        prescribed=[RPPrescribed("rx", 0.3, ramp(0, 1)),
                                    RPPrescribed("uz", 4.0, ramp(0, 1))]
                        + [RPPrescribed(d, 0.0) for d in ("ux", "uy", "ry", "rz")])

    def run(forcing, name):
        monkeypatch.setattr(S, "LINEAR_FORCING", forcing)
        m = Model(mesh, [Block("b", "all", "neo_hookean", {"E": 10.0, "nu": 0.3})],
                  prescribed=[Prescribed("zmin", d) for d in ("ux", "uy", "uz")],
                  steps=[Step("bend", 1.0, 0.25)], reference_points=[rp],
                  options=SolverOptions(rtol=1e-6, etol=None, dtol=None, extrapolate=False,
                                        linear_solver="pardiso", mixed_precision=True))
        s = solve(m, str(tmp_path / f"{name}.h5"))
        return s, read_results(str(tmp_path / f"{name}.h5"))

    forcing = S.LINEAR_FORCING
    s_ex, r_ex = run(0.0, "exact")
    s_in, r_in = run(forcing, "inexact")
    assert s_ex.linear["mixed"] and s_in.linear["mixed"]
    assert [len(lg.residuals) for lg in s_in.logs] == [len(lg.residuals) for lg in s_ex.logs]
    assert np.median(newton_orders(s_in.logs)) > 1.8
    assert s_in.linear["refinements"] < s_ex.linear["refinements"]
    scale = np.abs(r_ex["u"]).max()
    assert np.abs(r_in["u"] - r_ex["u"]).max() < 1e-6 * scale
