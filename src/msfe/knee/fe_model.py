"""The knee as one msfe Model: KneeModel + material set + LoadHistory -> Model.

knee_model(knee, loads, materials=None) builds what the study runner solves and the
exporters write: a block per part, the femoral and patellar reference points with their
bone-interface tie sets and ligament attachment points, ligament springs (tension-only,
prestrained), meniscal horn springs to the tibia, the fixed tibial bone interface,
frictionless contact pairs, and the paper's three steps:

  1. "contact"     0 .. T_CONTACT: a light axial force (LIGHT_FORCE N) on the femur brings
                   the surfaces into contact while the ligament prestrains act (with
                   ramp_prestrain, the set-up msfe's solver needs from the open start
                   pose: counter-loads fade the prestrain load in, the patella is held;
                   docs/theory.md C19);
  2. "first_frame" .. 2 T_CONTACT: every load ramps to the first stance frame;
  3. "stance"      then the stance phase at the LoadHistory's own time scale.

Femur: forces F_femur (x, y, z) and moments M_femur about y (internal-external) and z
(varus-valgus) load-controlled, the rotation about x prescribed as minus the flexion
change from the recipe's start pose (rad; geometry.flexion_angle). Patella: F_patella and
all of M_patella. Loads are in the tibial FEA frame (the model's global frame); msfe's
moments act about the femoral reference point, which is where both reference points start.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from msfe.fe.contact import Contact
from msfe.fe.model import (
    Amplitude,
    Block,
    Model,
    Prescribed,
    ReferencePoint,
    RPLoad,
    RPPointLoad,
    RPPrescribed,
    SolverOptions,
    Step,
    ramp,
)
from msfe.fe.springs import Fixed, Node, RPPoint, Spring, Springs
from msfe.knee.geometry import flexion_angle

T_CONTACT = 0.1  # s, duration of each of the two preparatory steps
LIGHT_FORCE = 20.0  # N, compressive axial force of the light-contact step
# C1 switch of the tension-only ligaments (strain band, springs.py): the patellar tendon
# starts at its rest length (no prestrain), where the exact switch makes the patella's
# stiffness along the trochlear groove jump between 0 and k every Newton iteration (in
# msfe's solve and in CalculiX's alike: the exported tables sample the switch at 9 points)
LIGAMENT_SMOOTH = 0.01
# viscous stabilisation of the load-controlled femur and patella DOFs (msfe.fe.stabilize,
# theory C21) when knee_model sets up msfe's own solve: N s/mm for translations, N mm s/rad
# for rotations; at walking speeds (a few mm/s, ~0.1 rad/s) that is < 1 % of the applied
# loads (the damping force is written every increment): assumption
DAMPING = (1.0, 1.0, 1.0, 1000.0, 1000.0, 1000.0)
# Newton tolerance of the knee: forces to 1e-4 of the larger of the increment's first
# residual and the joint reaction (hundreds of N: ~0.06 N), no energy or displacement test.
# A contact point that penetrates beyond the rim of its master (a medial-meniscus point
# 0.07 mm into the edge of the femoral condyle, at the end of the rim fade, C20) keeps a
# residual floor of ~1e-3..2e-2 N that no smaller time step removes; the solver's default
# 1e-8 (set for the verification cases) cut back there to dt_min, and so did the energy
# test, whose reference (the first correction's energy) shrinks with dt (docs/theory.md
# part H, section 5). Abaqus's default is 5e-3 of the average force.
# C1 band of the contact pressure law (theory C18) as a gap band relative to the slave face
# size, 10x the solver default: Newton corrections of the knee move contact points by
# ~0.04 mm, which crossed the default 1e-4 h band within one step and stalled the line
# search in early stance; p at zero gap is eps h CONTACT_SMOOTH / 8 (~0.07 MPa), so points
# within ~h CONTACT_SMOOTH / 2 of touching count toward the contact area: assumption
CONTACT_SMOOTH = 1e-3
# extrapolate: each increment starts from the last one's motion carried on (Abaqus's
# default for static steps); under the stance's fast flexion (up to ~140 deg/s) a plain
# start rotates the femur rigidly into the tibia and menisci (first residuals of 1e4 N)
# force_scale "load": forces to 1e-4 of the load carried (the summed magnitudes of the
# tibial-bone reactions, ~1.7x the joint load: 0.1-0.45 N over the stance), not of the
# first residual, which the extrapolated start makes 1e4-1e5 (its N mm moment rows)
# rtol_late: after 9 iterations of one Newton solve, 1e-3 of it (0.6-4.4 N, 1.7e-3 of the
# joint load): a meniscal point on the edge between two femoral facets switches facet
# between iterations and holds the residual at a floor at any time step (paper-sized
# knee 0.3-2 N, coarse knee ~1 N at t = 0.53 s, where 5e-4 stopped the stance; docs/
# theory.md part H, section 5; the facet blend C22 removes the floor)
# augment_at 10: the multiplier updates start once the residual is below 10x the
# tolerance (1-4 N), not at it: an update moves it to 20-50 N (coarse knee, first 12
# stance frames: 157 instead of 187 Newton solves; at 30x the meniscotibial updates churn)
# reuse_after_update: the paper-sized knee's first 10 increments took 428 instead of 562 s
# (139 / 143 solves, 395 / 473 evaluations, peak pressures within 0.2 %), since one of its
# factorisations costs ~6 residual evaluations; the coarse knee's 12 stance frames are
# ~3 % slower with it (185 / 157 solves, the modified-Newton steps counted)
# lagged_augment: the contact multipliers are updated once after each accepted increment
# instead of to al_tol within it (the stance's load changes little per frame): coarse full
# stance 615 instead of 801 Newton solves, 198 instead of 220 s on the same machine; tibial
# peak pressures at the two axial-force peaks within 1.1 %, plateau reactions within
# 0.2 % of the converged updates (docs/theory.md part H, section 5). augment_at and
# reuse_after_update then do not act; they are kept for a knee run without the lag
# tail_reuse: in a facet-switch floor (line search backtracking, residual falling < 30 %,
# within 30x the alternative tolerance, solver.TAIL_BAND) Newton steps with the last
# factorisation (theory section 4): coarse full stance 716 -> 630 factorisations for 731
# instead of 716 steps, 411 -> 325 s in the same (slow) hour with a 10x band; the 30x band
# a further 611 / 681 / 681 -> 583 / 594 / 666 in three runs (rtol 0.9 / 1.0 / 1.2e-4);
# paper-sized knee, first 25 min: 34 of 279 steps (10x)
# late_on_stall: a residual below the alternative tolerance that fell by < 30 % twice is
# accepted there, not at the 9th iteration. With the meniscus slave of the meniscotibial
# pairs the floors left are mostly below that tolerance (29 of 90 coarse stance increments
# waited for their 9th iteration): three coarse paths (rtol 0.9 / 1.0 / 1.2e-4) 590 / 589 /
# 561 steps and 523 / 512 / 505 factorisations against 660 / 614 / 572 and 586 / 547 / 523
# (late_iters 6 instead did as much, 589 / 588 / 571, but for every solve, not only stalls).
# Both bundled studies turn it on (their study.toml); the knee's default keeps it off. The
# paper-sized knee's 20-min run reached t = 0.303 s with it (318 steps, 3 cut-backs)
# against 0.315 s without (session 19, one sample each), but from t = 0.388 s on only
# with it (and the meniscofemoral rim fade) did the stance get on (session 21)
KNEE_OPTIONS = SolverOptions(rtol=1e-4, rtol_late=1e-3, force_scale="load", etol=None,
                             dtol=None, extrapolate=True, augment_at=10.0,
                             reuse_after_update=True, lagged_augment=True, tail_reuse=True)
# contact penalty factor of msfe's own solve (eps = KNEE_PENALTY * M / h; Contact's default
# is 10): the augmented-Lagrangian updates enforce the gap either way, and a softer penalty
# lets Newton cross contact changes in the stance with fewer cut-backs (coarse stance: to
# t = 0.306 s instead of 0.288 s before the flexion-sign fix; after it, 10 was cutting
# back at 0.27 s when that run was stopped, and 1 runs the whole stance). The exported
# decks keep the default, since CalculiX's penalty is not augmented (penetration p / K)
KNEE_PENALTY = 1.0
# relative multiplier change at which each contact pair's augmented-Lagrangian updates stop
# (Contact's default 1 %): on the coarse knee's first 12 stance frames 10 % gives the same
# largest penetrations (0.03-0.06 mm, set by points at master edges that the updates do
# not reach), tibial peak pressures within 0.05 MPa and contact forces within 3 N (of
# 400-700 N) of 1 %, with 58 instead of 307 update rounds (docs/theory.md part H, 5)
KNEE_AL_TOL = 0.1
HORN_STIFFNESS = 2000.0  # N/mm per horn and direction, split over its nodes: assumption (part H)

# the stated elastic set used when no material set is given (docs/theory.md part H): the
# cartilage neo-Hookean with instantaneous-like moduli (assumption); the menisci
# transversely stiff as in the linear transversely isotropic knee models (E 20 MPa radial
# and axial, 140 MPa circumferential, Donahue et al. 2002, 2003 and the models after them):
# a neo-Hookean matrix (E_m 20 MPa) with an elastic, tension-only circumferential fibril
# (FRPVE meniscus with E_eps = 0, E0 = 120 MPa). An isotropic meniscus carries no hoop
# load, is squeezed out from under the condyle and its thin inner edge crushed (the coarse
# stance stopped 0.02 s in with J = 0.70 there); FRPVE sets come from material_library
ELASTIC_ASSUMED = {
    "cartilage": ("neo_hookean", {"E": 15.0, "nu": 0.45}, None),
    "meniscus": ("frpve_meniscus", {"E_m": 20.0, "nu_m": 0.45, "E0": 120.0, "E_eps": 0.0,
                                    "eta": 1.0, "D": 1.0, "n_secondary": 0}, None),
}

# The tibiofemoral and meniscofemoral masters are the whole femoral articular surface: the
# condylar zones end where the trochlea begins (theta_notch_deg), and a meniscus or tibial
# point that reaches past that line (near extension, or with the femur slid forward) must
# still meet cartilage; with the condyles alone as masters the trochlea went into the
# anterior menisci unseen (docs/theory.md part H section 5). Between meniscus and tibia
# the meniscus is the slave and the tibial plateau, the larger and flatter surface, the
# master: with the tibia as slave its points sat under the meniscus's inner rim, where the
# master ends (the rim fade C20) and its facets fold, and Newton stalled there at 1-6 N
# (coarse full stance, three paths: 660 / 614 / 572 Newton steps and 1 / 0 / 0 cut-backs
# against 684 / 774 / 802 and 1 / 3 / 3); the tibia's pressure under the menisci is the
# master's side of those pairs (Contact output "master_pressure", theory C23)
CONTACT_PAIRS = (  # name, slave, master
    ("tf_medial", "tibial_articular_medial", "femoral_articular"),
    ("tf_lateral", "tibial_articular_lateral", "femoral_articular"),
    ("fm_medial", "meniscus_medial_femoral", "femoral_articular"),
    ("fm_lateral", "meniscus_lateral_femoral", "femoral_articular"),
    ("mt_medial", "meniscus_medial_tibial", "tibial_articular_medial"),
    ("mt_lateral", "meniscus_lateral_tibial", "tibial_articular_lateral"),
    ("pf", "patellar_articular", "femoral_articular_trochlea"),
)


@dataclass
class KneeModelInfo:
    times: dict  # step name -> (t0, t1)
    flexion_offset_deg: float  # first-frame flexion minus the recipe's start-pose flexion
    notes: list


LIBRARY_TISSUE = {  # knee part -> table of a material_library file (halonen2017_knee)
    "femoral_cartilage": "femoral_cartilage",
    "tibial_cartilage_medial": "tibial_cartilage",
    "tibial_cartilage_lateral": "tibial_cartilage",
    "patellar_cartilage": "patellar_cartilage",
    "meniscus_medial": "menisci",
    "meniscus_lateral": "menisci",
}


def materials_from_library(name) -> dict:
    """{part: (material, params, permeability)} from a material_library file whose tables
    are named as LIBRARY_TISSUE; incomplete tables are refused by the loader with the fix."""
    from msfe.fe import material_library as ml

    lib = ml.load(name)
    return {part: lib[tissue].block_args() for part, tissue in LIBRARY_TISSUE.items()}


def _materials(materials, part: str):
    kind = "meniscus" if part.startswith("meniscus") else "cartilage"
    if materials is None:
        return ELASTIC_ASSUMED[kind]
    for key in (part, kind):
        if key in materials:
            return materials[key]
    raise ValueError(f"material set: no entry for part {part!r} (nor {kind!r}); give "
                     "(material, params, permeability) per part or per 'cartilage'/'meniscus'")


def _amp(name, t_hist, values, t_stance0, light=0.0, start=0.0) -> Amplitude:
    """`start` at t = 0, `light` at T_CONTACT, the first frame at 2 T_CONTACT, then the
    history shifted to start there."""
    t = np.concatenate([[0.0, T_CONTACT], t_stance0 + (t_hist - t_hist[0])])
    return Amplitude(t, np.concatenate([[start, light], values]), name)


def prestrain_loads(knee, ligaments, smooth: float = LIGAMENT_SMOOTH) -> dict:
    """{"femur"|"patella": (6,)} force (N) and moment (N mm, about the body's reference
    point) that the prestrained ligaments exert on each reference point at the start pose:
    N(l_i - L0) of springs.spring_force with L0 = l_i / (1 + e), along the ligament toward
    its other end; smooth: the springs' C1 switch width."""
    from msfe.fe.springs import spring_force

    out = {"femur": np.zeros(6), "patella": np.zeros(6)}
    for name, ends in knee.ligaments.items():
        v = ligaments.get(name)
        if v is None:  # knee_model refuses it with the fix
            continue
        (ba, pa), (bb, pb) = ((b, np.asarray(p, float)) for b, p in ends.items())
        d = pb - pa
        L = float(np.linalg.norm(d))
        L0 = L / (1.0 + float(v.get("prestrain", 0.0)))
        N = float(spring_force(np.array([L - L0]), np.array([L0]), float(v["stiffness"]),
                               True, smooth)[0][0])
        for body, p, f in ((ba, pa, N * d / L), (bb, pb, -N * d / L)):
            if body in out:
                r = p - np.asarray(knee.reference_points[body], float)
                out[body] += np.concatenate([f, np.cross(r, f)])
    return out


def horn_anchors(X, tibia) -> np.ndarray:
    """Fixed ends (3, 3) of the three springs holding one horn node at X: along the line to
    the horn's tibial point and along two directions normal to it, each spring as long as
    that line. A fan of springs from every horn node to the one tibial point would leave
    the meniscus free to turn about the line through its two tibial points (all springs
    pass through them: the bucket-handle mode, zero stiffness until contact holds it);
    three orthogonal springs per node hold the horn in every direction (docs/theory.md
    part H)."""
    X = np.asarray(X, float)
    d = np.asarray(tibia, float) - X
    L = float(np.linalg.norm(d))
    e1 = d / L
    a = np.eye(3)[int(np.argmin(np.abs(e1)))]
    e2 = np.cross(e1, a)
    e2 /= np.linalg.norm(e2)
    e3 = np.cross(e1, e2)
    return X + L * np.stack([e1, e2, e3])


def knee_from_file(path, flexion_deg: float | None = None, reference: bool = False):
    """The KneeModel of a parametric recipe or of an STL spec with landmarks
    (msfe.knee.stl_knee), its femur at flexion_deg (None: the recipe's start pose or the
    imaged pose). reference=False skips a recipe's exact reference integrals (build time)."""
    from msfe.knee.build import build_knee
    from msfe.knee.recipe import load_recipe
    from msfe.knee.stl_knee import is_stl_spec, knee_from_spec

    if is_stl_spec(path):
        return knee_from_spec(path, flexion_deg)
    rec = load_recipe(path)
    if flexion_deg is not None:
        rec["pose.flexion_deg"] = float(flexion_deg)
    return build_knee(rec, reference=reference)


def knee_at_first_frame(recipe, loads, reference: bool = False):
    """The knee (a recipe dict, or a recipe or STL spec file) at the LoadHistory's
    first-frame flexion (the paper's start pose), so the first steps do not rotate the
    femur through the small start gap under load: a recipe is built at that pose, an STL
    knee's femur and patella are turned to it about the femoral origin. reference=False
    skips the exact reference integrals (build time)."""
    from msfe.knee.build import build_knee

    if not isinstance(recipe, dict):
        return knee_from_file(recipe, float(loads.flexion[0]), reference)
    rec = dict(recipe)
    rec["pose.flexion_deg"] = float(loads.flexion[0])
    return build_knee(rec, reference=reference)


def first_step_hold(knee, overlap: float = 0.0) -> dict:
    """Reference-point displacements that close the start-pose gap by the end of the first
    step (for codes that need the light-contact step displacement-controlled): the femur
    moves along -y by gap + overlap, the patella along the mean outward normal of its
    articular surface by the same; every other load-controlled DOF is held at zero."""
    from msfe.fe.contact import face_areas_and_normals

    gap = float(knee.pose["gap"]) + overlap
    X = knee.mesh.nodes[knee.mesh.face_nodes("patellar_articular")]
    w, n = face_areas_and_normals(X)
    n_p = (w.sum(axis=1)[:, None] * n).sum(axis=0)
    n_p /= np.linalg.norm(n_p)
    femur = {"ux": 0.0, "uy": -gap, "uz": 0.0, "ry": 0.0, "rz": 0.0}
    patella = dict(zip(("ux", "uy", "uz"), (gap * n_p).tolist(), strict=True))
    patella.update(rx=0.0, ry=0.0, rz=0.0)
    return {"femur": femur, "patella": patella}


def knee_model(knee, loads, materials: dict | None = None, ligaments=None,
               frames_per_increment: int = 1, ramp_prestrain: bool = False,
               damping: tuple | None = None,
               patella_load: str = "insertion") -> tuple[Model, KneeModelInfo]:
    """The knee as an msfe Model under a LoadHistory (module docstring).

    materials: {part or "cartilage"/"meniscus": (material, params, permeability)}; None
    uses ELASTIC_ASSUMED. ligaments: {name: {"stiffness": N/mm, "prestrain": fraction}};
    None loads material_library/ligaments_marra2015.toml. ramp_prestrain: the first-contact
    set-up for msfe's solver (docs/theory.md C19): counter-loads on both reference points
    cancel the ligament prestrain load at t = 0 and fade out over the first step, the
    femur closes the start gap displacement-controlled over its first half (uy, then
    released), the patella is held over the first step, the contact penalty factor
    KNEE_PENALTY and multiplier tolerance KNEE_AL_TOL. False: the loads as given (what the
    exporters write). The tension-only ligaments switch C1 (LIGAMENT_SMOOTH) either way, so
    an exported deck's spring tables follow the law msfe solves. damping: six
    dashpot coefficients for the femur's and the patella's load-controlled DOFs (e.g.
    DAMPING; None: none). patella_load: "insertion" applies F_patella at the knee's
    quadriceps insertion on the patella (recipe patella.quadriceps_insertion), a dead force
    whose moment turns with the patella, in place of M_patella (the moment of the MS
    model's own lines of action, which need not pass through this knee's patella:
    docs/theory.md part H, section 6); "reference_point": F_patella and M_patella on the
    patellar reference point as given. A knee without the insertion falls back to
    "reference_point" with a note."""
    if patella_load not in ("insertion", "reference_point"):
        raise ValueError(f"patella_load = {patella_load!r}: use \"insertion\" or "
                         "\"reference_point\"")
    loads.validate()
    mesh = knee.mesh
    notes = []
    blocks = []
    for part in knee.parts:
        mat, params, perm = _materials(materials, part)
        blocks.append(Block(part, part, mat, dict(params), permeability=perm))
    if ligaments is None:
        from msfe.fe import material_library as ml

        lib = ml.load("ligaments_marra2015")
        ligaments = {n: lib[n].values for n in lib.names()}
    t_h = np.asarray(loads.time, float)
    t2 = 2 * T_CONTACT
    t_end = t2 + (t_h[-1] - t_h[0])
    Ff, Mf, Fp, Mp = loads.F_femur, loads.M_femur, loads.F_patella, loads.M_patella
    flex0 = float(knee.pose["flexion_deg"])
    # the femur's rotation about x is minus the flexion change (geometry.flexion_angle)
    dflex = flexion_angle(np.asarray(loads.flexion, float) - flex0)
    offset = float(loads.flexion[0] - flex0)
    if abs(offset) > 0.5:
        notes.append(f"first-frame flexion {loads.flexion[0]:.2f} deg differs from the recipe's "
                     f"start pose {flex0:.2f} deg: the prescribed flexion rotates the femur by "
                     f"{offset:.2f} deg in the first-frame step (rebuild the knee at the first "
                     "frame's flexion to avoid it)")
    light_y = -LIGHT_FORCE  # F_femur y < 0 is compressive (loadhistory.py)
    # counter-loads: at t = 0 each reference point carries minus the ligament prestrain
    # load, fading linearly to zero at T_CONTACT (docs/theory.md part F, first contact)
    c0 = {b: -v for b, v in prestrain_loads(knee, ligaments).items()}
    if not ramp_prestrain:
        c0 = {b: np.zeros(6) for b in c0}
    fem_loads = [RPLoad(d, 1.0, _amp(f"femur_F{c}", t_h, Ff[:, k], t2,
                                     light_y if c == "y" else 0.0, c0["femur"][k]))
                 for k, (d, c) in enumerate(zip(("ux", "uy", "uz"), "xyz", strict=True))]
    fem_loads += [RPLoad(d, 1.0, _amp(f"femur_M{c}", t_h, Mf[:, k], t2, 0.0, c0["femur"][3 + k]))
                  for k, d, c in ((1, "ry", "y"), (2, "rz", "z"))]
    flex_amp = _amp("flexion", t_h, dflex, t2)
    fem_pres = [RPPrescribed("rx", 1.0, flex_amp)]
    if ramp_prestrain:
        # the femur closes the start gap along -y over the first half of the first step
        # (displacement control: nothing holds it axially before contact), then its uy is
        # released with a handover (E9): the axial load starts from the reaction the
        # prescription carried and blends into the light force by T_CONTACT
        th = 0.5 * T_CONTACT
        fem_pres.append(RPPrescribed("uy", -float(knee.pose["gap"]),
                                     ramp(0.0, th, "femur_close"), until=th,
                                     handover=T_CONTACT - th))
        t_y = np.concatenate([[0.0, th, T_CONTACT], t2 + (t_h - t_h[0])])
        fem_loads[1] = RPLoad("uy", 1.0, Amplitude(
            t_y, np.concatenate([[0.0, light_y, light_y], Ff[:, 1]]), "femur_Fy"))
    pts_f = {n: e["femur"] for n, e in knee.ligaments.items() if "femur" in e}
    pts_p = {n: e["patella"] for n, e in knee.ligaments.items() if "patella" in e}
    femur = ReferencePoint("femur", tuple(knee.reference_points["femur"]), tie=["femoral_bone"],
                           loads=fem_loads, prescribed=fem_pres, points=pts_f)
    # the patella is held at its start pose in the first step (with no quadriceps load its
    # sliding along the trochlea is held by MPFL/LPFL alone), then released with a
    # handover (E9): its loads start from the reaction of the hold and blend into
    # F_patella/M_patella over the second step
    f_amps = [_amp(f"patella_F{c}", t_h, Fp[:, k], t2) for k, c in enumerate("xyz")]
    ins = knee.load_points.get("patella") if patella_load == "insertion" else None
    if patella_load == "insertion" and ins is None:
        notes.append("patella_load = 'insertion' but the knee has no quadriceps insertion "
                     "(recipe patella.quadriceps_insertion): F_patella and M_patella act on "
                     "the patellar reference point as given")
    point_loads = []
    if ins is None:
        pat_loads = [RPLoad(d, 1.0, a) for d, a in zip(("ux", "uy", "uz"), f_amps, strict=True)]
        pat_loads += [RPLoad(d, 1.0, _amp(f"patella_M{c}", t_h, Mp[:, k], t2))
                      for k, (d, c) in enumerate(zip(("rx", "ry", "rz"), "xyz", strict=True))]
    else:
        pts_p["quadriceps"] = np.asarray(ins, float)
        point_loads = [RPPointLoad("quadriceps", d, 1.0, a)
                       for d, a in zip(("ux", "uy", "uz"), f_amps, strict=True)]
        pat_loads = [RPLoad(d, 0.0) for d in ("ux", "uy", "uz", "rx", "ry", "rz")]
        r = np.asarray(ins, float) - np.asarray(knee.reference_points["patella"], float)
        dM = np.linalg.norm(Mp - np.cross(r, Fp), axis=1)
        notes.append(f"patellar load: F_patella at the quadriceps insertion {np.round(ins, 1)} mm "
                     "(moves with the patella); the LoadHistory's M_patella is replaced by the "
                     f"moment of that force, which differs from it by up to {dM.max() / 1e3:.1f} "
                     "N m (the MS model's lines of action)")
    hold = [RPPrescribed(d, 0.0, until=T_CONTACT, handover=T_CONTACT)
            for d in ("ux", "uy", "uz", "rx", "ry", "rz")]
    patella = ReferencePoint("patella", tuple(knee.reference_points["patella"]),
                             tie=["patellar_bone"], loads=pat_loads, points=pts_p,
                             point_loads=point_loads,
                             prescribed=hold if ramp_prestrain else [])
    springs = []
    for name, ends in knee.ligaments.items():
        if name not in ligaments:
            raise ValueError(f"ligament {name!r} of the knee has no stiffness in the ligament set "
                             f"(have {sorted(ligaments)}): add it")
        v = ligaments[name]
        e = [RPPoint(b, name) if b in ("femur", "patella") else Fixed(tuple(p))
             for b, p in ends.items()]
        springs.append(Spring(e[0], e[1], k=float(v["stiffness"]),
                              prestrain=float(v.get("prestrain", 0.0)), tension_only=True,
                              smooth=LIGAMENT_SMOOTH, name=name))
    for hname, h in knee.meniscal_horns.items():
        ids = mesh.node_sets[h["node_set"]]
        for nid in ids:
            for j, P in enumerate(horn_anchors(mesh.nodes[nid], h["tibia"])):
                springs.append(Spring(Node(int(nid)), Fixed(tuple(P)), k=HORN_STIFFNESS / len(ids),
                                      name=f"{hname}_{int(nid)}_{'abc'[j]}"))
    inter = [Springs("ligaments", springs)]
    if damping is None:
        notes.append("no viscous stabilisation of the load-controlled femur and patella DOFs: "
                     "msfe's own solve of the knee adds dashpots (fe_model.DAMPING; they carry "
                     "up to ~20 % of the internal-external moment in early stance, "
                     "docs/theory.md part H section 5); a static solver without them may stop "
                     "early in the stance (CalculiX on the coarse knee: t = 0.29 s); "
                     "`msfe export --damping` writes them as dashpot elements, `--damping "
                     "springs` (the CalculiX flavour's default) as springs of c / 0.2 s for "
                     "static steps (CalculiX then runs the coarse knee's whole stance)")
    if damping is not None:
        from msfe.fe.stabilize import RPDamping

        inter += [RPDamping(f"{b}_damping", b, tuple(damping)) for b in ("femur", "patella")]
    pen = {"penalty": KNEE_PENALTY, "al_tol": KNEE_AL_TOL} if ramp_prestrain else {}
    inter += [Contact(n, slave=s, master=m, smooth=CONTACT_SMOOTH, **pen)
              for n, s, m in CONTACT_PAIRS if s in mesh.surfaces and m in mesh.surfaces]
    dt = float(np.min(np.diff(t_h))) * frames_per_increment if len(t_h) > 1 else T_CONTACT
    steps = [Step("contact", T_CONTACT, T_CONTACT / 4), Step("first_frame", t2, T_CONTACT / 4),
             Step("stance", t_end, dt)]
    model = Model(mesh, blocks,
                  prescribed=[Prescribed("tibial_bone", d) for d in ("ux", "uy", "uz")],
                  steps=steps, reference_points=[femur, patella], interactions=inter,
                  options=KNEE_OPTIONS, name=knee.name)
    info = KneeModelInfo({"contact": (0.0, T_CONTACT), "first_frame": (T_CONTACT, t2),
                           "stance": (t2, t_end)}, offset, notes)
    return model, info


def first_step_only(model: Model) -> Model:
    """The model cut to its first step ("contact"), e.g. to check the light-contact state:
    a reference-point prescription released at the end of that step (`until`) holds to
    the end instead, and the load it hands over to is dropped."""
    from dataclasses import replace

    t1 = model.steps[0].t_end
    rps = []
    for rp in model.reference_points:
        held = {p.dof for p in rp.prescribed if p.until is not None and p.until >= t1}
        pres = [replace(p, until=None, handover=None) if p.dof in held else p
                for p in rp.prescribed]
        rps.append(replace(rp, prescribed=pres, loads=[c for c in rp.loads if c.dof not in held]))
    return replace(model, steps=model.steps[:1], reference_points=rps)
