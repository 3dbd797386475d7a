"""The FE Model: mesh, element blocks with materials, boundary conditions, loads, steps.

Plain data; `msfe.fe.solver.solve(model, ...)` runs it. Times are total (analysis) times
in s; every amplitude is a function of total time. Loads and prescribed values are
value * amplitude(t); with no amplitude the value applies at full size from t = 0 (a step
load, as in creep tests).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from msfe.fe.mesh import Mesh, MeshError

DOF_NAMES = {"ux": 0, "uy": 1, "uz": 2, "p": 3}


class ModelError(ValueError):
    """An inconsistent model definition; the message names the item and the fix."""


@dataclass
class Amplitude:
    """Tabular amplitude: factor(t) by linear interpolation between (time, value) pairs."""

    time: np.ndarray
    value: np.ndarray
    name: str = "amplitude"

    def __post_init__(self):
        self.time = np.asarray(self.time, dtype=float).ravel()
        self.value = np.asarray(self.value, dtype=float).ravel()
        if len(self.time) != len(self.value) or len(self.time) < 1:
            raise ModelError(f"amplitude {self.name!r}: time and value need the same length >= 1")
        if np.any(np.diff(self.time) <= 0):
            raise ModelError(f"amplitude {self.name!r}: times must increase strictly")

    def __call__(self, t):
        return np.interp(t, self.time, self.value)

    def covers(self, t0: float, t1: float) -> bool:
        eps = 1e-12 * max(1.0, abs(t1))
        return self.time[0] <= t0 + eps and self.time[-1] >= t1 - eps


def ramp(t0: float, t1: float, name="ramp") -> Amplitude:
    """0 at t0 rising linearly to 1 at t1 and held (up to a far horizon)."""
    return Amplitude([t0, t1, 1e30], [0.0, 1.0, 1.0], name)


def factor(amp: Amplitude | None, t: float) -> float:
    """Value multiplier at total time t: 1 without an amplitude (a step load)."""
    return 1.0 if amp is None else float(amp(t))


@dataclass
class Block:
    """Elements sharing one material; permeability None means a solid (3-DOF) block."""

    name: str
    elements: np.ndarray | str  # element ids or element-set name
    material: str
    params: dict
    permeability: dict | None = None  # {"law": "constant"|"strain_dependent", "k0": ..., ...}


@dataclass
class Prescribed:
    """Prescribed DOF value(s) on a node set: u component (mm) or pore pressure (MPa)."""

    nodes: np.ndarray | str
    dof: str  # "ux", "uy", "uz", "p"
    value: float | np.ndarray = 0.0
    amplitude: Amplitude | None = None


@dataclass
class NodalForce:
    nodes: np.ndarray | str
    dof: str  # "ux", "uy", "uz"
    value: float | np.ndarray  # N per node
    amplitude: Amplitude | None = None


@dataclass
class Pressure:
    """Surface pressure (MPa), positive pushing against the outward normal (compression).

    follower=True: acts on the current area along the current normal (with its tangent);
    False: acts on the reference area along the reference normal (a dead load).
    """

    surface: str
    value: float
    amplitude: Amplitude | None = None
    follower: bool = True


@dataclass
class Traction:
    """Dead traction vector (MPa) on the reference area of a surface."""

    surface: str
    vector: tuple[float, float, float]
    amplitude: Amplitude | None = None


RP_DOFS = ("ux", "uy", "uz", "rx", "ry", "rz")


@dataclass
class RPLoad:
    """Load on one reference-point DOF: force (N) on ux/uy/uz or moment (N mm) on rx/ry/rz,
    components in the global (tibial FEA) frame, dead (not following the body)."""

    dof: str
    value: float = 0.0
    amplitude: Amplitude | None = None


@dataclass
class RPPointLoad:
    """Dead force (N) at one of a reference point's attachment points (`points`): the
    point moves with the body, the force keeps its global direction, so its moment about
    the reference point turns with the body (a muscle pulling on a bone at its insertion;
    docs/theory.md part E, E10). dof: ux, uy or uz (global components)."""

    point: str
    dof: str
    value: float = 0.0
    amplitude: Amplitude | None = None


@dataclass
class RPPrescribed:
    """Prescribed reference-point DOF: displacement (mm) or total rotation-vector component
    (rad) about a global axis (docs/theory.md part E).

    until: the prescription holds for t <= until (e.g. the end of the first step), after
    which the RPLoad given for the same DOF takes over (the DOF is released).
    handover (s, with until): the load after the release starts from the force (moment)
    the prescription carried at `until` and blends linearly into the RPLoad over
    `handover` seconds, so the release is in equilibrium whatever the reaction was
    (docs/theory.md part E, E9)."""

    dof: str
    value: float = 0.0
    amplitude: Amplitude | None = None
    until: float | None = None
    handover: float | None = None


@dataclass
class ReferencePoint:
    """A rigid body represented by one point with 6 DOF (msfe.fe.rigid).

    tie: node sets (names or id arrays) carried rigidly, x = x_ref + R (X - X_ref); their
    displacement DOFs are eliminated, their pore pressures stay free. points: named
    attachment points (global reference coordinates, mm) carried rigidly, e.g. ligament
    insertions for springs. Every one of the six DOFs needs exactly one RPLoad (a zero
    load leaves it free) or one RPPrescribed, or both when the prescription has `until`
    (prescribed up to that time, then load-controlled). point_loads: dead forces at
    attachment points (RPPointLoad), in addition to the DOF loads.
    """

    name: str
    position: tuple[float, float, float]
    tie: list = field(default_factory=list)
    loads: list[RPLoad] = field(default_factory=list)
    prescribed: list[RPPrescribed] = field(default_factory=list)
    points: dict = field(default_factory=dict)
    point_loads: list[RPPointLoad] = field(default_factory=list)


@dataclass
class Step:
    """A time interval [previous end, t_end] with automatic time stepping."""

    name: str
    t_end: float
    dt: float
    dt_min: float | None = None
    dt_max: float | None = None
    max_increments: int = 100000
    output_every: int = 1


@dataclass
class SolverOptions:
    rtol: float = 1e-8  # residual norm relative to force_scale
    # force_scale: what rtol (and rtol_late) are relative to. "residual": the larger of the
    # increment's first residual and the 2-norm of the force reactions; "load": the load
    # the model carries, the sum of the force reactions' magnitudes (the first residual
    # where there are none). A poor start makes the first residual large (the knee's
    # extrapolated start, 1e4-1e5 with its N mm moment rows), and with it the tolerance.
    force_scale: str = "residual"
    atol_u: float = 1e-9  # N, absolute floor on the force residual norm (scaled below)
    atol_p: float = 1e-12  # mm^3, absolute floor on the volume residual norm
    etol: float | None = 1e-6  # energy |dx . R| of the last correction / of the first; None: off
    dtol: float | None = 1e-3  # |dx| of the last correction / |x - x_start|; None: off
    predictor: bool = True  # linearised predictor for prescribed increments (see solver)
    # start each increment (after the first of a step) from the last increment's change
    # extrapolated linearly, x_n + (x_n - x_n-1) dt / dt_prev (Abaqus's default for static
    # steps): under a smooth load history the bodies start where they are going instead of
    # where they were (a prescribed flexion then does not drive the femur rigidly into the
    # tibia); a failed start is retried from the plain start before a cut-back
    extrapolate: bool = False
    # retry a failed extrapolated start from the plain start at the same dt (True), or cut
    # back at once (False): the retry rescues an overshooting extrapolation (coarse knee:
    # 3 of 4 retries converged, in 5-9 iterations) but costs a whole failed attempt where
    # the increment is too large for either start (paper-sized knee's first 0.2 s of
    # the run: 2 of 7 retries converged, the 5 others took 8-14 iterations each before the
    # cut-back, after which the halved increments converged in 2-5)
    retry_plain: bool = True
    max_iter: int = 15
    # alternative force tolerance once one Newton solve has taken late_iters iterations
    # (CalculiX's and Abaqus's R_p, used after I_P = 9 iterations in place of R_n): a
    # residual held at a floor by non-smooth contact, e.g. a point on the edge between
    # two master facets whose normals differ (theory A, "Convergence"), is accepted at it
    # instead of cutting back to dt_min; relative to the sum of the force reactions'
    # magnitudes (the first residual where there are none); None: off
    rtol_late: float | None = None
    late_iters: int = 9
    # the alternative tolerance also ends a solve whose residual is below it and stalls:
    # the last two steps each lowered it by < 30 % (solver.TAIL_RATIO). Such a residual is
    # at a floor (a contact point switching facets) and the iterations up to late_iters
    # move it by little (the coarse knee: 24 of 94 stance increments waited at 0.2-1.2 N
    # for their 9th iteration); above the alternative tolerance nothing changes. On in
    # both bundled knee studies (docs/theory.md section 4)
    late_on_stall: bool = False
    # abandon a solve early whose rate of convergence says it will not reach the
    # alternative tolerance within max_iter (Abaqus's I_R / I_C check): from
    # solver.FORECAST_AFTER iterations on, the residual's mean rate over the last
    # solver.FORECAST_SPAN iterations projects the iterations still needed; a facet
    # switch that flips at every step (2.1-2.2 N for 20 iterations) then costs 8 instead
    # of max_iter before the retry or the cut-back. Also a solve whose line search cut its
    # last solver.LS_STALL_STEPS steps short far above that tolerance is given up at once.
    # On in the paper-sized knee's study, off in the coarse one's
    forecast: bool = False
    # augmented-Lagrangian multiplier updates may be made once the residual is below
    # augment_at times the tolerance (1: only at a converged state). An update moves the
    # residual by far more than the tolerance (the knee: to 20-50 N from 0.1-0.5 N), so
    # converging tightly before it costs iterations that the update undoes; the increment
    # is accepted only at the tolerance with multipliers that need no further update
    augment_at: float = 1.0
    # after a multiplier update that leaves the residual above the tolerance, take one
    # modified-Newton step with the last factorisation instead of a new tangent
    reuse_after_update: bool = False
    # in a residual floor (the last line search backtracked, the residual fell by < 30 %
    # and is within solver.TAIL_BAND = 30x the alternative tolerance rtol_late), step with
    # the last factorisation instead of a new tangent; a reused step that does not lower
    # the residual is followed by a fresh one
    tail_reuse: bool = False
    # lagged augmentation: an increment converges with the multipliers it starts with, and
    # the augmented-Lagrangian interactions update them once after it is accepted (and
    # written), for the next increment to carry; the penetration then lags the pressure
    # change of one increment instead of meeting al_tol at every increment (docs/
    # theory.md part F, C9), and an increment needs one Newton solve instead of 2-3
    lagged_augment: bool = False
    line_search: bool = True
    ls_tol: float = 0.9
    linear_solver: str = "auto"  # auto | pardiso | superlu | amg
    # Pardiso: solve a tangent first by GMRES preconditioned with the last factorisation,
    # factorising only when that does not converge within a share of a factorisation's
    # measured cost (msfe.fe.linear, docs/theory.md part A)
    krylov: bool = False
    # Pardiso: factorise in float32 and refine the solution in float64 to |K x - b| <=
    # 1e-10 |b| (msfe.fe.linear MIXED_*, docs/theory.md part A); a matrix the refinement
    # cannot solve is factorised in float64
    mixed_precision: bool = True
    grow: float = 1.5  # growth after easy increments
    easy_iters: int = 5
    # dt grows after this many consecutive easy increments (a cut-back counts as a hard
    # one). Abaqus/Standard grows after two (its I_G rule); 1 grows after each easy one.
    # Not used for the knee: one paper-sized stance sample with 2 did worse (README)
    grow_after: int = 1
    cut: float = 0.5
    # after an attempt at dt_f fails, dt grows to at most cut_ceiling * dt_f, a ceiling that
    # rises by solver.CEILING_RELAX with each easy increment (None: off, dt grows back to
    # the dt that failed in two easy increments). A knee whose contact changes make a dt
    # too large fails again there: the paper-sized stance's t = 0.2-0.36 s cut back 18
    # times, mostly at 1.5x a dt that had converged (docs/theory.md section 4)
    cut_ceiling: float | None = None
    threads: int | None = None


@dataclass
class Model:
    mesh: Mesh
    blocks: list[Block]
    prescribed: list[Prescribed] = field(default_factory=list)
    nodal_forces: list[NodalForce] = field(default_factory=list)
    pressures: list[Pressure] = field(default_factory=list)
    tractions: list[Traction] = field(default_factory=list)
    steps: list[Step] = field(default_factory=list)
    options: SolverOptions = field(default_factory=SolverOptions)
    interactions: list = field(default_factory=list)  # springs, contact (msfe.fe.interactions)
    reference_points: list[ReferencePoint] = field(default_factory=list)  # msfe.fe.rigid
    name: str = "model"

    def nodes_of(self, ref, what: str) -> np.ndarray:
        if isinstance(ref, str):
            try:
                return self.mesh.node_set(ref)
            except MeshError as exc:
                raise ModelError(f"{what}: {exc}") from exc
        ids = np.asarray(ref, dtype=np.int64).ravel()
        if len(ids) and (ids.min() < 0 or ids.max() >= self.mesh.n_nodes):
            raise ModelError(f"{what}: node ids outside 0..{self.mesh.n_nodes - 1}")
        return ids

    def elements_of(self, ref, what: str) -> np.ndarray:
        if isinstance(ref, str):
            try:
                return self.mesh.element_set(ref)
            except MeshError as exc:
                raise ModelError(f"{what}: {exc}") from exc
        return np.asarray(ref, dtype=np.int64).ravel()

    def step_ranges(self):
        t0 = 0.0
        for s in self.steps:
            yield s, t0, s.t_end
            t0 = s.t_end

