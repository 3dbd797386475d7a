"""Benchmark: the knee's FE stage as the study runs it (light contact, first frame, stance).

Builds the trial model exactly as `msfe run` does (msfe.studies.trial.build_trial_model:
the knee at the first frame's flexion, the stated elastic set, damping, KNEE_OPTIONS) for
the coarse default knee (default) or the paper-sized one (--fine), solves until the end of
stance, a stop (ConvergenceError) or --max-seconds of wall time, and reports: wall time,
model time reached and the share of stance, increments / Newton iterations / cut-backs
per step, iterations per increment, the time split (element + interaction assembly,
contact alone, linear solves, the rest), peak memory. Goals (issue #8): full stance of the
paper-sized knee < 30 min, coarse < 2 min on this 2-core machine.
Prints the figures and writes benchmarks/results/bench_knee_stance[_fine].json, with the
time of a fixed reference workload before and after (`calibrate`): wall times on this
machine drift by up to 40 % within an hour, so compare runs by wall_per_calibration.
--krylov on|off overrides SolverOptions.krylov (the knee's default otherwise).
--out DIR keeps the results there; --resume continues the run in DIR (a paper-sized stance
outlasts a working session): the wall times and counts of the earlier segments, kept in
DIR/segments.json, are added to this one's in the totals.
Run: python benchmarks/bench_knee_stance.py [--fine] [--max-seconds S] [--krylov on|off]
     [--out DIR [--resume]]
"""

import _thread
import argparse
import json
import os
import platform
import resource
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from msfe.fe import contact as contact_mod  # noqa: E402
from msfe.fe.solver import ConvergenceError, solve  # noqa: E402
from msfe.studies.study import load_study, trial_specs  # noqa: E402
from msfe.studies.trial import build_trial_model  # noqa: E402


def calibrate(repeats: int = 5) -> float:
    """Seconds of a fixed workload like the run's (a Pardiso analysis + factorisation +
    solve of a 3D 7-point Laplacian, 22^3 unknowns, nested in msfe's LinearSolver; best
    of `repeats`): this machine's speed drifts by up to 40 % within an hour, so wall times
    of runs are compared as multiples of it."""
    import scipy.sparse as sp

    from msfe.fe.linear import LinearSolver

    m = 22
    L1 = sp.diags([-np.ones(m - 1), 2.0 * np.ones(m), -np.ones(m - 1)], [-1, 0, 1])
    I1 = sp.identity(m)
    A = (sp.kron(sp.kron(L1, I1), I1) + sp.kron(sp.kron(I1, L1), I1)
         + sp.kron(sp.kron(I1, I1), L1)).tocsr() + 1e-3 * sp.identity(m ** 3, format="csr")
    b = np.ones(m ** 3)
    best = np.inf
    for _ in range(repeats):
        lin = LinearSolver("auto", saddle_point=False)
        c0 = time.perf_counter()
        lin.solve(A, b)
        best = min(best, time.perf_counter() - c0)
        lin.release()  # Pardiso's factor memory, before the run
    return best


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fine", action="store_true", help="the paper-sized default knee (~31k hex8)")
    ap.add_argument("--max-seconds", type=float, default=None,
                    help="stop the solve after this wall time (a partial measurement)")
    ap.add_argument("--krylov", choices=("on", "off"), default=None,
                    help="frozen-factorisation GMRES on or off (default: the knee's options)")
    ap.add_argument("--out", default=None, help="keep the run's results in DIR")
    ap.add_argument("--resume", action="store_true",
                    help="continue the run kept in --out DIR, adding its earlier segments")
    args = ap.parse_args()
    if args.resume and not args.out:
        ap.error("--resume needs --out DIR, the folder of the run to continue")
    name = "default_knee" if args.fine else "default_knee_coarse"
    # the bundled study's reference trial, with every option as `msfe run` applies them
    study = load_study(ROOT / "fe_models" / name / "study.toml")
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_knee_stance_"))
    seg_file = out / "segments.json"
    segments = json.loads(seg_file.read_text()) if args.resume and seg_file.exists() else []
    if args.resume and not segments:
        sys.exit(f"{seg_file}: no earlier segment to continue (run once with --out {out} "
                 "and without --resume)")
    spec = next(s for s in trial_specs(study, out, verbose=False)
                if s.trial == study.subjects[0].reference)
    Path(spec.out).mkdir(parents=True, exist_ok=True)
    cal0 = calibrate()
    t0 = time.perf_counter()
    knee, full, loads, model, info = build_trial_model(spec)
    t_build = time.perf_counter() - t0
    if args.krylov is not None:
        from dataclasses import replace

        model = replace(model, options=replace(model.options, krylov=args.krylov == "on"))

    # contact time alone: wrap Contact.evaluate (measurement only)
    contact_s = [0.0]
    orig = contact_mod.Contact.evaluate

    def timed(self, *a, **k):
        c0 = time.perf_counter()
        try:
            return orig(self, *a, **k)
        finally:
            contact_s[0] += time.perf_counter() - c0

    contact_mod.Contact.evaluate = timed
    timer = None
    if args.max_seconds:  # a KeyboardInterrupt in the main thread ends the solve cleanly
        timer = threading.Timer(args.max_seconds, _thread.interrupt_main)
        timer.start()
    h5 = str(Path(spec.out) / "results.h5")
    status, diagnosis, t1 = "done", "", time.perf_counter()
    lines = []  # the solver's progress lines: what is known of a run the time budget ends
    deadline = t1 + args.max_seconds if args.max_seconds else None

    def progress(line):
        # the budget is also checked here, once per increment: on the paper-sized knee the
        # timer's interrupt_main was never delivered (a 51 min run went on past 45 min)
        lines.append(line)
        if deadline is not None and time.perf_counter() > deadline:
            raise KeyboardInterrupt

    try:
        summary = solve(model, h5, resume=args.resume, progress=progress)
    except ConvergenceError as exc:
        summary, status, diagnosis = exc.summary, "stopped", str(exc)[:300]
    except KeyboardInterrupt as exc:  # the solver attaches what ran (solver.solve)
        summary, status = getattr(exc, "summary", None), "time budget"
    finally:
        if timer is not None:
            timer.cancel()
        contact_mod.Contact.evaluate = orig
    wall = time.perf_counter() - t1
    cal1 = calibrate()

    from msfe.fe.results import read_results

    r = read_results(h5)
    t_stance0, t_end = info.times["stance"]
    t_reached = float(r["time"][-1]) if len(r["time"]) else 0.0
    out = {
        "knee": name, "elements": int(knee.mesh.n_elements), "dofs_nodes": int(knee.mesh.n_nodes),
        "status": status, "diagnosis": diagnosis,
        "build_s": round(t_build, 2), "solve_wall_s": round(wall, 1),
        "t_reached_s": t_reached, "stance_reached_s": max(t_reached - t_stance0, 0.0),
        "stance_fraction": max(t_reached - t_stance0, 0.0) / (t_end - t_stance0),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
        "goal_s": 1800 if args.fine else 120,
        "krylov": bool(model.options.krylov),
        # the reference workload before and after the run (calibrate): compare runs by
        # solve_wall_s / its mean, not by wall time alone
        "calibration_s": [round(cal0, 4), round(cal1, 4)],
        "wall_per_calibration": round(wall / (0.5 * (cal0 + cal1))),
    }
    steps = np.asarray(r["step"]) if len(r["time"]) else np.zeros(0, int)
    out["increments_per_step"] = {s.name: int(np.sum(steps == k)) for k, s in enumerate(model.steps)}
    if summary is not None:
        its = [len(lg.residuals) - 1 for lg in summary.logs if lg.converged]
        out.update({
            "increments": summary.increments, "newton_iterations": summary.iterations,
            "cutbacks": summary.cutbacks,
            # Newton steps made with the last factorisation (SolverOptions.tail_reuse)
            "reused_factorisation_steps": summary.reused,
            "iterations_per_increment_mean": round(float(np.mean(its)), 2) if its else None,
            "iterations_per_increment_max": int(max(its)) if its else None,
            "time_split_s": {
                "assembly_incl_interactions": round(summary.time_assembly, 1),
                "contact": round(contact_s[0], 1),
                "linear_solve": round(summary.time_solve, 1),
                "other": round(wall - summary.time_assembly - summary.time_solve, 1),
            },
            "linear": summary.linear,
        })
    else:  # stopped by the time budget: counts from the progress lines (no time split)
        its = [int(ln.split(" iters ")[1].split()[0]) for ln in lines if " iters " in ln]
        out.update({
            "increments": len(its), "newton_iterations": None,
            "cutbacks": sum("cut back" in ln for ln in lines),
            "iterations_per_increment_mean": round(float(np.mean(its)), 2) if its else None,
            "iterations_per_increment_max": int(max(its)) if its else None,
        })
    if summary is not None:
        # Newton steps spent in attempts that did not converge (a failed extrapolated or
        # predicted start retried from the plain one, and the attempts cut back)
        done = sum(len(lg.residuals) - 1 for lg in summary.logs if lg.converged)
        out["iterations_in_failed_attempts"] = summary.iterations - done
        # every Newton solve's force residuals and line-search steps, the failed ones with
        # their reason: what a change of the time-step or forecast rules is judged on
        out["attempts"] = [{"t": round(lg.t, 7), "dt": float(f"{lg.dt:.4g}"), "ok": lg.converged,
                            "R": [float(f"{a:.3g}") for a, _ in lg.residuals],
                            "s": [round(v, 3) for v in lg.steps], "tol": float(f"{lg.tol[0]:.3g}"),
                            "reason": lg.reason[:120]} for lg in summary.logs]
    out["late_accepted"] = sum("alternative tolerance" in ln for ln in lines)
    # where and why the time step was cut (each failed attempt costs up to max_iter solves)
    out["cutback_lines"] = [ln.strip()[:200] for ln in lines if "cut back" in ln]
    seg = {k: out.get(k) for k in ("solve_wall_s", "t_reached_s", "increments",
                                   "newton_iterations", "cutbacks", "status",
                                   "wall_per_calibration", "iterations_in_failed_attempts")}
    seg["factorisations"] = (summary.linear or {}).get("factorisations") if summary else None
    segments.append(seg)
    if args.out:
        seg_file.write_text(json.dumps(segments, indent=2) + "\n")
    if len(segments) > 1:  # a run continued with --resume: the totals over its segments
        out["segments"] = segments
        out["total"] = {k: round(sum(sg[k] or 0 for sg in segments), 1)
                        for k in ("solve_wall_s", "increments", "newton_iterations", "cutbacks",
                                  "factorisations", "iterations_in_failed_attempts")}
    attempts = out.pop("attempts", [])  # one line each, in a file of their own
    print(json.dumps(out, indent=2))
    tag = ("_fine" if args.fine else "") + (f"_krylov_{args.krylov}" if args.krylov else "")
    res = ROOT / "benchmarks" / "results" / f"bench_knee_stance{tag}.json"
    res.write_text(json.dumps(out, indent=2) + "\n")
    res.with_name(res.stem + "_attempts.json").write_text(
        "[\n" + ",\n".join(json.dumps(a) for a in attempts) + "\n]\n")
    wall_all = out["total"]["solve_wall_s"] if "total" in out else wall
    print(f"wrote {res}; wall {wall_all:.0f} s"
          + (f" over {len(segments)} segments" if len(segments) > 1 else "")
          + f" vs goal {out['goal_s']} s (ratio {wall_all / out['goal_s']:.2f}), "
          f"stance reached {100 * out['stance_fraction']:.1f} %")


if __name__ == "__main__":
    main()
