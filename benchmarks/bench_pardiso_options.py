"""Benchmark: Pardiso options on the knee's own tangents.

Solves the first stance frames of the bundled coarse study's reference trial (--fine: the
paper-sized knee, its first increments) as `msfe run` does, keeps every k-th tangent and
right-hand side that reaches the linear solver, then analyses (phase 11), factorises
(phase 22) and solves (phase 33) each kept system afresh under five option sets:
nested dissection serial / OpenMP (iparm 2 = 2 / 3), weighted matching on / off
(iparm 13 = 1 / 0), minimum degree (iparm 2 = 0) without matching. Reports the median
time of each phase, the largest relative residual and the ratios to msfe's earlier
setting (serial, matching on). Later stance tangents: e.g. --solves 250 --every 50.
Prints the figures and writes benchmarks/results/bench_pardiso_options[_fine].json.
Run: python benchmarks/bench_pardiso_options.py [--fine] [--solves N] [--every K]
"""

import argparse
import ctypes
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from msfe.fe import linear  # noqa: E402
from msfe.fe.solver import ConvergenceError, solve  # noqa: E402
from msfe.studies.study import load_study, trial_specs  # noqa: E402
from msfe.studies.trial import build_trial_model  # noqa: E402

CONFIGS = {  # name: (iparm 2, iparm 13)
    "serial ND, matching (before)": (2, 1),
    "OpenMP ND, matching": (3, 1),
    "serial ND, no matching": (2, 0),
    "OpenMP ND, no matching (now, solid-only >= 30k DOF)": (3, 0),
    "minimum degree, no matching (now, solid-only < 30k DOF)": (0, 0),
}


class _Enough(Exception):
    pass


def collect(fine: bool, n_solves: int, every: int):
    name = "default_knee" if fine else "default_knee_coarse"
    study = load_study(ROOT / "fe_models" / name / "study.toml")
    out = Path(tempfile.mkdtemp(prefix="bench_pardiso_"))
    spec = next(s for s in trial_specs(study, out, verbose=False)
                if s.trial == study.subjects[0].reference)
    Path(spec.out).mkdir(parents=True, exist_ok=True)
    *_, model, _ = build_trial_model(spec)
    kept, count = [], [0]
    orig = linear.LinearSolver.solve

    def spy(self, K, b, *rest):  # measurement only: keep copies of what the solver is given
        count[0] += 1
        if count[0] % every == 0:
            kept.append((sp.csr_matrix(K, copy=True), np.array(b, copy=True), self.symmetric))
        if count[0] >= n_solves:
            raise _Enough
        return orig(self, K, b, *rest)

    linear.LinearSolver.solve = spy
    try:
        solve(model, str(Path(spec.out) / "results.h5"))
    except (_Enough, ConvergenceError):
        pass
    finally:
        linear.LinearSolver.solve = orig
    return kept, model.mesh.n_elements


def time_config(K, b, symmetric, nd, matching, threads=2):
    from pypardiso import PyPardisoSolver

    s = PyPardisoSolver(mtype=-2 if symmetric else 11)
    s.libmkl.MKL_Set_Num_Threads(ctypes.c_int(threads))
    # iparm 18 / 19 < 0: Pardiso reports the factor's non-zeros and its Mflop count, the
    # measures of an ordering that wall-time noise on this machine does not blur
    for k, v in ((1, 1), (2, nd), (10, 13), (11, 1), (13, matching), (18, -1), (19, -1)):
        s.set_iparm(k, v)
    A = sp.triu(K, format="csr") if symmetric else sp.csr_matrix(K)
    A.sum_duplicates()
    A.sort_indices()
    s._check_A(A)
    t = []
    for phase, rhs in ((11, np.zeros((A.shape[0], 1))), (22, np.zeros((A.shape[0], 1))), (33, b)):
        s.set_phase(phase)
        t0 = time.perf_counter()
        x = s._call_pardiso(A, rhs)
        t.append(time.perf_counter() - t0)
    res = float(np.linalg.norm(K @ x - b) / np.linalg.norm(b))
    fill, mflop = int(s.iparm[17]), int(s.iparm[18])
    s.free_memory(everything=True)
    return t, res, fill, mflop


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fine", action="store_true", help="the paper-sized default knee")
    ap.add_argument("--solves", type=int, default=None, help="linear solves to run (default "
                    "coarse 60, fine 12)")
    ap.add_argument("--every", type=int, default=None, help="keep every k-th system "
                    "(default coarse 6, fine 3)")
    args = ap.parse_args()
    n = args.solves or (12 if args.fine else 60)
    every = args.every or (3 if args.fine else 6)
    kept, n_el = collect(args.fine, n, every)
    rows = {name: {"analyse": [], "factor": [], "solve": [], "residual": [], "fill": [],
                   "mflop": []} for name in CONFIGS}
    for rep in range(2):  # alternate the order: no option set always runs first
        order = list(CONFIGS.items()) if rep == 0 else list(CONFIGS.items())[::-1]
        for name, (nd, matching) in order:
            for K, b, sym in kept:
                (ta, tf, ts), r, fill, mflop = time_config(K, b, sym, nd, matching)
                for k, v in zip(("analyse", "factor", "solve", "residual", "fill", "mflop"),
                                (ta, tf, ts, r, fill, mflop), strict=True):
                    rows[name][k].append(v)
    base = next(iter(CONFIGS))
    summary = {}
    for name, r in rows.items():
        med = {k: float(np.median(r[k])) for k in ("analyse", "factor", "solve")}
        summary[name] = {**{f"{k}_s": v for k, v in med.items()},
                         "max_residual": float(np.max(r["residual"])),
                         "factor_nonzeros": float(np.mean(r["fill"])),
                         "factor_mflop": float(np.mean(r["mflop"]))}
    b0 = summary[base]
    print(f"{len(kept)} tangents of the {'paper-sized' if args.fine else 'coarse'} knee "
          f"({n_el} hex8, {kept[0][0].shape[0]} DOF, {kept[0][0].nnz} non-zeros)")
    for name, r in summary.items():
        r["ratio_analyse"] = r["analyse_s"] / b0["analyse_s"]
        r["ratio_factor"] = r["factor_s"] / b0["factor_s"]
        r["ratio_mflop"] = r["factor_mflop"] / b0["factor_mflop"]
        print(f"  {name:56s} analyse {r['analyse_s']:.4f} s ({r['ratio_analyse']:.2f}x)  "
              f"factor {r['factor_s']:.4f} s ({r['ratio_factor']:.2f}x)  solve "
              f"{r['solve_s']:.4f} s  factor Mflop {r['factor_mflop']:.0f} "
              f"({r['ratio_mflop']:.2f}x)  max residual {r['max_residual']:.1e}")
    out = {"benchmark": "bench_pardiso_options", "fine": args.fine, "elements": n_el,
           "systems": len(kept), "dof": int(kept[0][0].shape[0]),
           "machine": platform.platform(), "configs": summary}
    res = ROOT / "benchmarks" / "results" / f"bench_pardiso_options{'_fine' if args.fine else ''}.json"
    res.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
