"""Newton-Raphson with line search and automatic time stepping over the model's steps.

Each increment: put the prescribed values of the new time into x, then iterate
K dx = -R until the force and volume residual norms fall below their tolerances
(relative to the first residual of the increment, with absolute floors; docs/theory.md,
"Nonlinear solution"). A failed increment (no convergence in max_iter, an inverted
element, a non-finite solve) is retried with dt * cut; below dt_min the run stops with
a diagnosis naming the worst nodes and elements, every converged increment already
on disk. After an increment whose Newton solves (the first, and each one after a
multiplier update of an augmented-Lagrangian interaction) needed <= easy_iters
iterations each, dt grows by `grow` (at most to SolverOptions.cut_ceiling times a dt that
failed, where set). Each Newton step's linear solve needs only the accuracy the
tolerance can see (LINEAR_FORCING, an inexact Newton method).
"""

from __future__ import annotations

import logging
import time as _time
from dataclasses import dataclass, field

import numpy as np

from msfe.fe.linear import LinearSolver, LinearSolverError
from msfe.fe.model import Model, ModelError
from msfe.fe.results import ResultsWriter
from msfe.fe.system import System

log = logging.getLogger("msfe.fe")


TAIL_RATIO, TAIL_BAND = 0.7, 30.0  # SolverOptions.tail_reuse: see _iterate
# SolverOptions.forecast: judged from this many iterations of one solve on (Abaqus's
# I_R = 8), over the mean rate of the last FORECAST_SPAN
FORECAST_AFTER, FORECAST_SPAN = 8, 4
# and a solve whose line search cut each of its last LS_STALL_STEPS Newton steps to
# s < LS_STALL_S with the residual still above LS_STALL_BAND x the alternative tolerance:
# the tangent does not follow the response over the increment (a contact patch changing
# under the step). Paper-sized stance, t = 0.2-0.36 s: 19 of 58 attempts failed, 159 of
# 334 Newton steps, at s = 0.05-0.15 from their 2nd-4th step on, held to the 8th by the
# rate rule; one converged attempt of the 39 had such a run
LS_STALL_STEPS, LS_STALL_S, LS_STALL_BAND = 3, 0.3, 3.0
AUGMENT_BUDGET = 4  # all Newton solves of one increment together: at most this many max_iter
# inexact Newton (Eisenstat & Walker 1996; docs/theory.md section 4): a linear solve may
# leave |K dx + R| up to this fraction of the increment's strictest tolerance, an error
# the next residual cannot show (mixed-precision Pardiso stops its refinement there)
LINEAR_FORCING = 0.01
# SolverOptions.cut_ceiling: the ceiling left by a cut-back rises by this factor with each
# easy increment (from 0.7 dt_f back to dt_f in 4), and is lifted by an increment whose
# solves took <= CEILING_LIFT_ITERS iterations: the paper-sized stance cut back to
# dt = 1e-4 s at t = 0.377 s, after which increments of 1-2 iterations grew by 1.1 each
# (30 increments back to 0.0027 s)
CEILING_RELAX, CEILING_LIFT_ITERS = 1.1, 2


class ConvergenceError(RuntimeError):
    """The time step fell below dt_min; the message carries the diagnosis."""


@dataclass
class IncrementLog:
    step: int
    t: float
    dt: float
    residuals: list[tuple[float, float]]  # (|R_u|, |R_p|) per iteration
    converged: bool
    reason: str = ""
    tol: tuple[float, float] = (0.0, 0.0)  # the (|R_u|, |R_p|) tolerances of the increment
    solve_iters: int = 0  # Newton iterations of the longest solve between multiplier updates
    late: bool = False  # accepted at the alternative tolerance rtol_late (SolverOptions)
    reused: int = 0  # steps made with the last factorisation (SolverOptions.tail_reuse)
    steps: list[float] = field(default_factory=list)  # the line search's s per Newton step


@dataclass
class RunSummary:
    increments: int = 0
    iterations: int = 0
    cutbacks: int = 0
    reused: int = 0  # modified-Newton steps in residual floors (SolverOptions.tail_reuse)
    seconds: float = 0.0
    # wall time in evaluations (elements, loads, interactions; the line search's included)
    # with the tangent's elimination and rigid reduction, and in linear solves
    time_assembly: float = 0.0
    time_solve: float = 0.0
    # Pardiso's work: analyses, factorisations, frozen-factorisation GMRES solves, their
    # iterations and failed attempts (LinearSolver.stats)
    linear: dict = field(default_factory=dict)
    logs: list[IncrementLog] = field(default_factory=list)


def _norms(system: System, R: np.ndarray):
    """Force norm (u and reference-point DOFs, a moment over its body's radius) and volume
    norm (pressure DOFs)."""
    if system.n_dof == system.pattern.n:
        nu = system.dofmap.n_u
        return float(np.linalg.norm(R[:nu])), float(np.linalg.norm(R[nu:]))
    return (float(np.linalg.norm((R * system.norm_w)[~system.is_p])),
            float(np.linalg.norm(R[system.is_p])))


def newton(system: System, lin: LinearSolver, x, xn, hist, dt, t, summary: RunSummary,
           step: int, guess=None):
    """One increment; returns (ok, x, evaluation, reactions, IncrementLog).

    Converged when the force and volume residual norms are below their tolerances and,
    once a correction has been made, the energy |dx . R| of the last correction relative
    to the first and |dx| relative to the change of x over the increment are below etol
    and dtol (docs/theory.md, section 4).
    """
    opt = system.model.options
    saved = _interaction_states(system)
    if guess is not None:  # extrapolated start (SolverOptions.extrapolate)
        x_g = guess.copy()
        system.prescribe(x_g, t)
        out = _iterate(system, lin, x, x_g, xn, hist, dt, t, summary, step)
        if out[0]:
            return out
        # e.g. at contact onset, where the last increment's motion does not go on: retry
        # from the plain start before cutting back (SolverOptions.retry_plain)
        _restore_states(system, saved)
        if not opt.retry_plain:
            return out
    if opt.predictor:
        x_pred = _predict(system, lin, x, xn, hist, dt, t, summary)
        if x_pred is not None:
            out = _iterate(system, lin, x, x_pred, xn, hist, dt, t, summary, step)
            if out[0]:
                return out
            # the linearised predictor can overshoot (e.g. with a large rigid rotation
            # applied at once): retry the increment from plain prescription
            _restore_states(system, saved)
    x_plain = x.copy()
    system.prescribe(x_plain, t)
    out = _iterate(system, lin, x, x_plain, xn, hist, dt, t, summary, step)
    if not out[0]:
        _restore_states(system, saved)  # a cut-back retry starts from the committed multipliers
    return out


# early multiplier updates per increment (SolverOptions.augment_at): judged at states not
# yet converged, the updates of a pair can go on changing by more than its al_tol (the
# coarse knee's meniscotibial pairs: 97 updates in 12 stance frames at 30x the tolerance
# against 20 at convergence); after these the updates wait for convergence
EARLY_UPDATES = 2


def _augment(system: System, x) -> bool:
    """One multiplier update of every augmented-Lagrangian interaction (each one called,
    no short cut); True if any changed its multipliers."""
    return any([i.augment(system, x) for i in system.interactions if getattr(i, "augment", None)])


def _interaction_states(system: System) -> list:
    return [i.get_state() if hasattr(i, "get_state") else None for i in system.interactions]


def _restore_states(system: System, saved: list) -> None:
    for inter, st in zip(system.interactions, saved, strict=True):
        if st is not None:
            inter.set_state(st)


def _iterate(system: System, lin: LinearSolver, x_start, x, xn, hist, dt, t,
             summary: RunSummary, step: int):
    opt = system.model.options
    x = x.copy()
    res = []
    tol0 = None  # the tolerances from the first iterate (force_scale "residual")
    tol = None
    late = False  # the alternative tolerance rtol_late is in force
    e0 = None
    last_dx, last_energy = None, None
    it_aug, longest = 0, 0  # iteration of the last multiplier update, longest solve
    # max_iter bounds each Newton solve (the first, and each one after a multiplier update
    # of an augmented-Lagrangian interaction); AUGMENT_BUDGET solves' worth bounds them all
    max_total = AUGMENT_BUDGET * opt.max_iter
    # after a multiplier update the state is first checked on its residual alone: most
    # updates of a converged contact move the residual by less than the tolerance, and the
    # tangent (assembly and rigid reduction) is only built when a Newton step follows
    want_K = True
    n_early = 0  # early multiplier updates made (SolverOptions.augment_at)
    updated = False  # the multipliers changed since the last Newton step
    ev_next = None  # the line search's evaluation at the new x, reused for its residual
    # the residual floor of a contact point switching facets (SolverOptions.tail_reuse):
    # the last step's line search backtracked, its residual fell by less than TAIL_RATIO
    # and it is within TAIL_BAND of the alternative tolerance
    last_nu, reused, n_reused = None, False, 0
    slow = None  # why the forecast (SolverOptions.forecast) ended the solve
    steps = []  # the line search's s of each Newton step
    small_run = 0  # consecutive line-search cuts below LS_STALL_S in the current solve
    for it in range(max_total + 1):
        t0 = _time.perf_counter()
        if ev_next is not None:
            ev, ev_next = ev_next, None
        else:
            ev = system.evaluate(x, xn, hist, dt, t, want_K=want_K)
        summary.time_assembly += _time.perf_counter() - t0
        if ev.fail_element >= 0:
            return False, x, ev, None, IncrementLog(step, t, dt, res, False,
                                                    f"element {ev.fail_element} (block {ev.fail_block}) inverted",
                                                    steps=steps)
        # the residual is checked first; the tangent (elimination, matrix, rigid reduction)
        # is made from an evaluation that holds it only when a Newton step follows
        R_raw = ev.R.copy() if ev.Kdata is not None else None
        R, react_full = system.residual(ev, x, t)
        K = None
        fixed = system.fixed_at(t)
        react = react_full[fixed]
        nu_, np_ = _norms(system, R)
        res.append((nu_, np_))
        if not (np.isfinite(nu_) and np.isfinite(np_)):
            return False, x, ev, None, IncrementLog(step, t, dt, res, False, "non-finite residual",
                                                    steps=steps)
        # force reactions only: a prescribed rotation's moment reaction is in N mm (the
        # knee's flexion moment, ~1e4-1e5 N mm, made the tolerances 8-80 N). The load
        # carried is the sum of their magnitudes (not their 2-norm, which falls as
        # 1/sqrt(n) with mesh refinement) at the current iterate: at a poor start (the
        # first iterate) the residual and the reactions are both far from the answer
        rf = react[~system.is_rot[fixed]] if react.size else react
        f1 = float(np.abs(rf).sum()) if rf.size else 0.0
        if tol0 is None:
            nu0 = nu_
            fscale = max(nu_, float(np.linalg.norm(rf)) if rf.size else 0.0)
            tol0 = (max(opt.rtol * fscale, opt.atol_u), max(opt.rtol * np_, opt.atol_p))
        load = f1 if f1 > 0 else nu0
        tol_main = tol0 if opt.force_scale == "residual" else \
            (max(opt.rtol * load, opt.atol_u), tol0[1])
        tol = tol_main
        stall_below = False  # a floor below the alternative tolerance (late_on_stall)
        if opt.rtol_late is not None:
            tol_alt = (max(opt.rtol_late * load, tol[0]), tol[1])
            stall_below = (opt.late_on_stall and it - it_aug >= 2 and nu_ <= tol_alt[0]
                           and res[-2][0] > TAIL_RATIO * res[-3][0]
                           and nu_ > TAIL_RATIO * res[-2][0])
            late = late or it - it_aug >= opt.late_iters
            if late or stall_below:  # a stall ends the solve here, or nothing changes
                tol = tol_alt
        ok = nu_ <= tol[0] and np_ <= tol[1]
        if ok and last_dx is not None:
            if opt.etol is not None and last_energy > opt.etol * e0:
                ok = False
            span = float(np.linalg.norm(x - x_start))
            if opt.dtol is not None and span > 0 and np.linalg.norm(last_dx) > opt.dtol * span:
                ok = False
        # an early multiplier update (SolverOptions.augment_at) from a state near the
        # tolerance, at most EARLY_UPDATES per increment
        early = not ok and n_early < EARLY_UPDATES and \
            nu_ <= opt.augment_at * tol[0] and np_ <= opt.augment_at * tol[1]
        if (ok or early) and not opt.lagged_augment:
            # augmented-Lagrangian style updates: iterate again when multipliers changed. On
            # the last allowed iteration no update is made, so the accepted state is the
            # equilibrium of the multipliers the interactions hold.
            if it < max_total and _augment(system, x):
                last_dx = None
                small_run = 0
                longest, it_aug = max(longest, it - it_aug), it
                want_K = False
                n_early += early
                updated = True
                continue
        if ok:
            # flagged only where the alternative tolerance let it pass
            return True, x, ev, react_full, IncrementLog(step, t, dt, res, True, tol=tol,
                                                         solve_iters=max(longest, it - it_aug),
                                                         late=(late or stall_below) and nu_ > tol_main[0],
                                                         reused=n_reused, steps=steps)
        if it - it_aug == opt.max_iter or it == max_total:
            break
        # a residual already below the alternative tolerance is accepted at late_iters if
        # it stays there: no forecast (a 2.3 N floor of the paper-sized knee against 3.29 N
        # was given up at its 8th iteration, one before late_iters, and cut back to dt_min)
        if opt.forecast and opt.rtol_late is not None and nu_ > tol_alt[0]:
            if it - it_aug >= FORECAST_AFTER:
                rate = (nu_ / res[it - FORECAST_SPAN][0]) ** (1.0 / FORECAST_SPAN)
                need = np.inf if rate >= 1.0 else np.log(tol_alt[0] / nu_) / np.log(rate)
                if it - it_aug + need > opt.max_iter:
                    slow = (f"the residual {nu_:.3g} N falls by {100 * (1 - rate):.3g} % per "
                            f"iteration (over the last {FORECAST_SPAN}) and would not reach "
                            f"{tol_alt[0]:.3g} N within {opt.max_iter} iterations")
                    break
            if small_run >= LS_STALL_STEPS and nu_ > LS_STALL_BAND * tol_alt[0]:
                slow = (f"the line search cut the last {small_run} Newton steps to "
                        f"s < {LS_STALL_S} and the residual {nu_:.3g} N is "
                        f"{nu_ / tol_alt[0]:.3g}x the alternative tolerance {tol_alt[0]:.3g} N "
                        f"(the tangent does not follow the response over this increment)")
                break
        dx = None
        stalled = (opt.tail_reuse and opt.rtol_late is not None and last_nu is not None
                   and steps[-1] < 1.0 and nu_ > TAIL_RATIO * last_nu
                   and nu_ <= TAIL_BAND * opt.rtol_late * load
                   and not (reused and nu_ >= last_nu))  # a reused step that did not help
        last_nu = nu_
        reused = False
        floor = stalled and not updated
        if floor or (updated and opt.reuse_after_update):
            # a modified-Newton step with the last factorisation. In a floor the full step
            # is cut back by the line search whatever the tangent, so a fresh one
            # (evaluation, reduction, factorisation) buys little; after a multiplier update
            # that moved the residual past the tolerance the multipliers barely change the
            # tangent (then full Newton again)
            t0 = _time.perf_counter()
            dx = lin.resolve(-R, _forcing(system, R, tol_main))
            summary.time_solve += _time.perf_counter() - t0
            reused = floor and dx is not None
            n_reused += reused
            summary.reused += reused
        if dx is None:
            t0 = _time.perf_counter()
            if R_raw is None:  # a residual-only evaluation (after a multiplier update or
                # a line search that backtracked): the tangent needs a new one
                ev = system.evaluate(x, xn, hist, dt, t, want_K=True)
            else:
                ev.R = R_raw
            R, K, react_full = system.linearize(ev, x, t)
            summary.time_assembly += _time.perf_counter() - t0
            t0 = _time.perf_counter()
            try:
                dx = lin.solve(K, -R, _forcing(system, R, tol_main))
            except (LinearSolverError, RuntimeError) as exc:
                return False, x, ev, None, IncrementLog(step, t, dt, res, False,
                                                        f"linear solve: {exc}", steps=steps)
            summary.time_solve += _time.perf_counter() - t0
        want_K, updated = True, False
        summary.iterations += 1
        energy = abs(float(dx @ R))
        e0 = energy if e0 is None else e0
        s = 1.0
        if opt.line_search:
            t0 = _time.perf_counter()  # its evaluations are assembly (most of the run's)
            s, ev_next, x_next = _line_search(system, x, dx, R, xn, hist, dt, t, opt,
                                              full_K=not reused)
            summary.time_assembly += _time.perf_counter() - t0
            want_K = ev_next is None
        steps.append(s)
        small_run = small_run + 1 if s < LS_STALL_S else 0
        last_dx, last_energy = s * dx, s * energy
        # x_next: the evaluated point, its rigid slave DOFs set from the rigid map
        x = x_next if ev_next is not None else x + s * dx
    worst = np.argsort(-np.abs(R * system.norm_w))[:5]  # moments as forces, as in _norms
    return False, x, ev, None, IncrementLog(
        step, t, dt, res, False, (slow or f"no convergence in {it - it_aug} iterations")
        + (f" (after {it_aug} iterations with multiplier updates)" if it_aug else "")
        + f"; largest residual at DOFs {_dof_names(system, worst)}", steps=steps
    )


def _forcing(system: System, R: np.ndarray, tol) -> float:
    """The relative linear residual |K dx + R| / |R| a Newton step may leave: its force norm
    (moment weights included) and its volume norm (where there are pressure DOFs) then
    stay below LINEAR_FORCING of their tolerances."""
    nb = float(np.linalg.norm(R))
    if nb == 0.0:
        return 0.0
    allowed = tol[0] / max(1.0, float(system.norm_w.max()) if system.norm_w.size else 1.0)
    if system.is_p.any():
        allowed = min(allowed, tol[1])
    return LINEAR_FORCING * allowed / nb


def _predict(system: System, lin: LinearSolver, x, xn, hist, dt, t, summary) -> np.ndarray:
    """Linearised predictor for prescribed nodal increments d: solve
    K_ff dx_f = -R_f(x_n) - K_fd d at the last converged state, so the prescribed motion
    spreads into the body in one step instead of loading the boundary elements alone
    (which costs Newton iterations and, for large increments, inverts them). Returns None
    when nothing prescribed on the nodes changes or the predictor fails."""
    x_pred = x.copy()
    system.prescribe(x_pred, t)  # everything at its new prescribed value
    d = np.zeros_like(x)
    d[system.fixed] = x_pred[system.fixed] - x[system.fixed]
    if not np.any(d):
        return None
    # evaluate with reference-point prescriptions (and their rigid slaves) already applied
    # but the prescribed nodal DOFs at their old values; those enter through K_fd d
    x = x_pred.copy()
    x[system.fixed] -= d[system.fixed]
    t0 = _time.perf_counter()
    ev = system.evaluate(x, xn, hist, dt, t, want_K=True)
    summary.time_assembly += _time.perf_counter() - t0
    if ev.fail_element >= 0:
        return None
    Kfull = system.matrix(ev.Kdata.copy(), ev.K_extra)
    ev.R += (Kfull @ d)[: len(ev.R)]
    R, K, _ = system.linearize(ev, x, t)
    try:
        t0 = _time.perf_counter()
        dx = lin.solve(K, -R)
        summary.time_solve += _time.perf_counter() - t0
    except (LinearSolverError, RuntimeError):
        return None
    if not np.all(np.isfinite(dx)):
        return None
    x_new = x + dx
    system.prescribe(x_new, t)  # exact prescribed values (and rigid slaves)
    return x_new


# halvings past the line search's last trial while every point tried inverts an element
# (s from 1/64 down to ~1e-5)
LS_INVERT_HALVINGS = 10


def _line_search(system, x, dx, R0, xn, hist, dt, t, opt, full_K=True):
    """Backtracking on the energy |dx . R(x + s dx)| (Matthies & Strang 1979 style).
    Returns s, the evaluation at x + s dx (with the tangent when s = 1, residual-only
    after backtracking; None if the last one tried was at another s or inverted an
    element; its ev.R unreduced, for the next iteration) and
    that point as evaluated (System.evaluate sets its rigid slave DOFs)."""
    e0 = abs(float(dx @ R0))
    if e0 == 0.0:
        return 1.0, None, None
    x1 = x + dx
    # the full step is evaluated with its tangent: it is accepted in most iterations, and
    # the next Newton step then needs no second evaluation (coarse knee: a residual-only
    # evaluation costs 36 ms, one with the tangent 54 ms)
    ev = system.evaluate(x1, xn, hist, dt, t, want_K=full_K)
    if ev.fail_element >= 0:
        e1 = np.inf
    else:
        e1 = float(dx @ system.reduced_residual(ev.R.copy(), x1, t))
    if np.isfinite(e1) and abs(e1) <= opt.ls_tol * e0:
        return 1.0, ev, x1
    s = 1.0
    r0 = -e0  # dx . R0 < 0 for a descent direction
    for _ in range(6):
        if np.isfinite(e1) and e1 != r0:
            s_new = s * r0 / (r0 - e1)  # secant zero of dx . R(x + s dx)
            s_new = min(max(s_new, 0.1 * s), 0.9 * s) if s_new > 0 else 0.5 * s
        else:
            s_new = 0.5 * s
        s = s_new
        xs = x + s * dx
        ev = system.evaluate(xs, xn, hist, dt, t, want_K=False)
        if ev.fail_element >= 0:
            e1 = np.inf
            continue
        e1 = float(dx @ system.reduced_residual(ev.R.copy(), xs, t))
        if abs(e1) <= opt.ls_tol * e0:
            break
    if ev.fail_element >= 0:
        # every step tried inverts an element (a Newton step of a soft meniscal mode or a
        # rigid rotation, several mm): halve on to the first admissible point rather than
        # hand the next iteration a point that inverts and cut the increment back
        for _ in range(LS_INVERT_HALVINGS):
            s *= 0.5
            xs = x + s * dx
            ev = system.evaluate(xs, xn, hist, dt, t, want_K=False)
            if ev.fail_element < 0:
                return s, ev, xs
        return s, None, None
    if s < 0.05:
        # the secant asks for less than the floor: step 0.05 where that point is admissible
        # (evaluated with its tangent, as the next iteration would), else the admissible
        # point found; before, the unevaluated 0.05 could invert at the next iteration
        x05 = x + 0.05 * dx
        ev05 = system.evaluate(x05, xn, hist, dt, t, want_K=True)
        if ev05.fail_element < 0:
            return 0.05, ev05, x05
    return s, ev, xs


def _dof_names(system: System, dofs) -> str:
    nn = system.model.mesh.n_nodes
    out = []
    p_nodes = np.nonzero(system.dofmap.p_index >= 0)[0]
    n0 = system.pattern.n
    for d in dofs:
        d = int(d)
        if d < 3 * nn:
            out.append(f"node {d // 3} u{'xyz'[d % 3]}")
        elif d < n0:
            out.append(f"node {int(p_nodes[d - 3 * nn])} p")
        else:
            out.append(_rigid_dof_name(system, d))
    return ", ".join(out)


def _rigid_dof_name(system: System, d: int) -> str:
    from msfe.fe.model import RP_DOFS

    for r in system.rigid.rps:
        if r.dof0 <= d < r.dof0 + 6:
            return f"reference point {r.name} {RP_DOFS[d - r.dof0]}"
        for pname, i in r.points.items():
            if d in system.rigid.sdofs[i]:
                return f"reference point {r.name} point {pname}"
    return f"DOF {d}"


def solve(model: Model, results: str | None = None, resume: bool = False,
          progress=None, system: System | None = None) -> RunSummary:
    """Run all steps of the model; write each converged increment to `results` (HDF5).

    progress(msg) is called with one line per increment. resume=True continues from the
    last increment in an existing results file of the same model.
    """
    t_start = _time.perf_counter()
    system = system or System(model)
    opt = model.options
    if opt.force_scale not in ("residual", "load"):
        raise ModelError(f"SolverOptions.force_scale must be 'residual' or 'load', "
                         f"got {opt.force_scale!r}")
    if not (np.isfinite(opt.augment_at) and opt.augment_at >= 1.0):
        raise ModelError(f"SolverOptions.augment_at must be >= 1 (a multiple of the force "
                         f"tolerance; 1: multiplier updates only at convergence), got {opt.augment_at!r}")
    if not (isinstance(opt.grow_after, int) and opt.grow_after >= 1):
        raise ModelError(f"SolverOptions.grow_after must be an integer >= 1 (consecutive "
                         f"easy increments before dt grows), got {opt.grow_after!r}")
    if opt.cut_ceiling is not None and not (np.isfinite(opt.cut_ceiling) and opt.cut_ceiling > 0):
        raise ModelError(f"SolverOptions.cut_ceiling must be > 0 (a multiple of the dt that "
                         f"failed) or None (off), got {opt.cut_ceiling!r}")
    lin = LinearSolver(opt.linear_solver, symmetric=system.symmetric, threads=opt.threads,
                       saddle_point=bool(system.is_p.any()), krylov=opt.krylov,
                       mixed=opt.mixed_precision)
    writer = ResultsWriter(results, system, resume=resume) if results else None
    summary = RunSummary()
    x, hist = system.initial_state()
    t = 0.0
    start_step, dt_state, easy, inc = 0, None, 0, 0
    ceiling = np.inf  # SolverOptions.cut_ceiling: the largest dt to grow to
    if writer is not None and resume:
        last = writer.last_state()
        if last is not None:
            x, hist, ctrl = last
            t = float(ctrl["t"])
            start_step = int(ctrl["step"])
            dt_state = float(ctrl["dt"])
            easy = int(ctrl["easy"])
            inc = int(ctrl["increment"])
            ceiling = float(ctrl.get("ceiling", np.inf))
            if opt.lagged_augment:
                system.evaluate(x, x, hist, dt_state, t, want_K=False)  # the pairs' time
                _augment(system, x)
            if progress:
                progress(f"resuming at t = {t:.6g} s (increment {inc})")
    try:
        for si in range(start_step, len(model.steps)):
            step = model.steps[si]
            dt_min = step.dt_min if step.dt_min is not None else step.dt * 1e-4
            dt_max = step.dt_max if step.dt_max is not None else step.dt
            resumed = dt_state is not None and si == start_step
            dt = dt_state if resumed else _first_dt(step)
            easy = easy if resumed else 0  # a step's first increments start the count
            ceiling = ceiling if resumed else np.inf
            dt_state = None
            n_inc = 0
            x_prev, dt_prev = None, None  # the step's last increment, for extrapolation
            while t < step.t_end - 1e-12 * max(1.0, abs(step.t_end)):
                dt_try = min(dt, step.t_end - t)
                if step.t_end - (t + dt_try) < 1e-3 * dt_try:
                    dt_try = step.t_end - t
                lin.trim_pattern()
                guess = None
                if opt.extrapolate and x_prev is not None:
                    guess = x + (x - x_prev) * (dt_try / dt_prev)
                ok, x_new, ev, react, ilog = newton(system, lin, x, x, hist, dt_try, t + dt_try,
                                                    summary, si, guess)
                summary.logs.append(ilog)
                if not ok:
                    summary.cutbacks += 1
                    easy = 0  # the failed attempt is a hard increment (grow_after)
                    if opt.cut_ceiling is not None:
                        ceiling = opt.cut_ceiling * dt_try
                    dt = dt_try * opt.cut
                    if progress:
                        progress(f"  cut back at t = {t + dt_try:.6g} s: {ilog.reason}; dt -> {dt:.3g}")
                    if dt < dt_min:
                        raise ConvergenceError(_diagnosis(system, step, t, dt_try, ilog, ev))
                    continue
                t = t + dt_try
                x_prev, dt_prev = x, dt_try
                x, hist = x_new, ev.hist
                for inter in system.interactions:
                    if hasattr(inter, "commit"):
                        inter.commit(system, x, t)
                if system.rigid is not None:
                    system.rigid.commit(x, react, t)
                inc += 1
                n_inc += 1
                summary.increments += 1
                its = len(ilog.residuals) - 1
                # easy: every Newton solve of the increment (between multiplier updates of
                # augmented-Lagrangian interactions) took <= easy_iters iterations
                easy_inc = ilog.solve_iters <= opt.easy_iters
                easy = easy + 1 if easy_inc else 0
                if easy_inc and opt.cut_ceiling is not None:
                    ceiling = np.inf if ilog.solve_iters <= CEILING_LIFT_ITERS \
                        else ceiling * CEILING_RELAX
                dt = min(dt_try * opt.grow, dt_max, max(ceiling, dt_try)) \
                    if easy >= opt.grow_after else dt_try
                line = (f"step {si} {step.name} inc {inc} t {t:.6g} dt {dt_try:.4g} iters {its} "
                        + (f"({ilog.reused} with the last factorisation) " if ilog.reused else "")
                        + "|R| " + " ".join(f"{a:.2e}/{b:.2e}" for a, b in ilog.residuals)
                        + (f" (accepted at the alternative tolerance {ilog.tol[0]:.2e})"
                           if ilog.late else ""))
                log.info(line)
                if progress:
                    progress(line)
                if writer is not None and (n_inc % step.output_every == 0 or t >= step.t_end - 1e-12):
                    writer.append(si, t, x, react, ev.gp, hist,
                                  {"step": si, "t": t, "dt": dt, "easy": easy, "increment": inc,
                                   "ceiling": ceiling}, line)
                if opt.lagged_augment:
                    # after the output: the written pressures are the ones in equilibrium
                    # with x; the state on disk holds the multipliers before this update,
                    # which a resume makes again
                    _augment(system, x)
                if n_inc > step.max_increments:
                    raise ConvergenceError(f"step {step.name!r}: more than {step.max_increments} increments")
            if writer is not None and si + 1 < len(model.steps):
                writer.set_controller(step=si + 1, dt=_first_dt(model.steps[si + 1]), ceiling=np.inf)
    except (ConvergenceError, KeyboardInterrupt) as exc:
        # what ran before the stop or an interrupt (increments, iterations, time split)
        # stays readable
        summary.seconds = _time.perf_counter() - t_start
        exc.summary = summary
        raise
    finally:
        summary.linear = lin.stats()
        if writer is not None:
            writer.close()
        lin.release()
    summary.seconds = _time.perf_counter() - t_start
    return summary


def _first_dt(step) -> float:
    """A step's first time step: its dt, within its dt_max."""
    return min(step.dt, step.dt_max) if step.dt_max is not None else step.dt


def _diagnosis(system, step, t, dt, ilog, ev) -> str:
    msg = [f"step {step.name!r} did not converge at t = {t + dt:.6g} s with dt = {dt:.3g} "
           f"(below dt_min): {ilog.reason}."]
    if ilog.residuals:
        msg.append("residual history |R_u|/|R_p|: " +
                   ", ".join(f"{a:.2e}/{b:.2e}" for a, b in ilog.residuals))
    if ev is not None:
        worst = []
        for b, gp in zip(system.blocks, ev.gp, strict=True):
            Jmin = gp["J"].min(axis=1)
            i = int(np.argmin(Jmin))
            worst.append((float(Jmin[i]), int(b.elements[i]), b.name))
        worst.sort()
        if worst:
            J, e, bn = worst[0]
            msg.append(f"smallest volume ratio J = {J:.3g} in element {e} (block {bn}).")
    msg.append("Converged increments are saved; check loads and boundary conditions, "
               "or lower the step's dt/dt_min.")
    return " ".join(msg)


def newton_orders(logs: list[IncrementLog], floor: float = 1e-6) -> np.ndarray:
    """Observed convergence order log(r_k+1/r_k)/log(r_k/r_k-1) of each converged increment.

    For the force and the volume residual norms separately, the last triple above both
    floor * tolerance and 1e-11 times the largest norm of the increment (below those the
    residual sits at round-off and says nothing about the tangent); the increment's order
    is the larger of the two (in a coupled u-p solve one field often reaches round-off one
    iteration before the other, which then shows a spuriously low rate).
    """
    out = []
    for lg in logs:
        if not lg.converged:
            continue
        best = None
        for j in (0, 1):
            r = np.array([v[j] for v in lg.residuals])
            if not len(r) or r.max() <= 0:
                continue
            r = r[r > max(floor * lg.tol[j], 1e-11 * r.max())]
            if len(r) >= 3 and r[-2] < r[-3] and r[-1] < r[-2]:
                q = np.log(r[-1] / r[-2]) / np.log(r[-2] / r[-3])
                best = q if best is None else max(best, q)
        if best is not None:
            out.append(best)
    return np.array(out)
