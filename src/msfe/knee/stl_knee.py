"""A KneeModel from segmented surfaces: the STL route's parts plus the subject's landmarks.

knee_from_spec(spec, flexion_deg) meshes every part of an STL spec (msfe.knee.stl) and
adds what msfe.knee.fe_model.knee_model needs of a knee: the femoral and patellar
reference points, the tie sets, ligament attachments, meniscal horn sets and their tibial
attachments, and the start pose (docs/theory.md part G, section 3). The spec then needs,
besides its [stl] parts (all six of build.PARTS):

  [frames]  medial_epicondyle, lateral_epicondyle, hip_centre: mm, surfaces' frame. They
            give the femoral FEA frame at the imaged pose (DESIGN.md section 4); the
            tibial FEA frame (the model's frame) is that frame turned back by the imaged
            flexion, so the two coincide at zero flexion.
  [knee]    name; flexion_deg (the imaged pose's flexion, default 0); gap (mm, default
            build's recipe default 0.3); meniscus_gap (mm, default build.MENISCUS_GAP);
            horn_radius (mm, default 3: horn nodes are those within it of the meniscus node
            nearest the horn's tibial attachment); quadriceps_insertion (optional point on
            the patella: where F_patella acts).
  [knee.ligaments.<name>]  two ends, each body = point: femur, patella or tibia.
  [knee.meniscal_horns.<meniscus_medial|meniscus_lateral>]  anterior, posterior: tibial
            attachment points.

Every point is in mm in the surfaces' frame (after the spec's units), as [frames].

Start pose, as the parametric builder's: the femur and patella (one rigid body until
the contact step) are turned about the femoral origin from the imaged flexion to
flexion_deg (a study passes the first stance frame's), each meniscus is lifted until it
is meniscus_gap above the tibial cartilage where it overlaps it (segmentations touch or
overlap at contact), then the femur and patella are moved along the tibial y axis until
the smallest vertical clearance from the tibial cartilage and the menisci to the femoral
cartilage equals gap.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np

from msfe.fe.mesh import check_quality
from msfe.knee.build import MENISCUS_GAP, PARTS, KneeModel
from msfe.knee.geometry import flexion_angle, rot_x
from msfe.knee.stl import StlError, build_from_spec, read_spec

DEFAULT_GAP = 0.3  # mm, as the bundled recipes' pose.gap
HORN_RADIUS = 3.0  # mm
STL_MAX_ASPECT = 40.0  # msfe.knee.stl.mesh_part's default
BODIES = ("femur", "patella", "tibia")
_KNEE_KEYS = {"name", "flexion_deg", "gap", "meniscus_gap", "horn_radius",
              "quadriceps_insertion", "ligaments", "meniscal_horns"}


def is_stl_spec(path) -> bool:
    """True when the TOML file is an STL spec ([stl] table), not a parametric recipe."""
    try:
        return "stl" in tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError):
        return False


def _point(path, where, v) -> np.ndarray:
    a = np.asarray(v, float) if isinstance(v, list | tuple) else None
    if a is None or a.shape != (3,) or not np.all(np.isfinite(a)):
        raise StlError(f"{path}: {where} = {v!r}: give a point [x, y, z] in mm in the "
                       "surfaces' frame")
    return a


def check_knee_table(path, spec: dict) -> None:
    """Refuse an STL spec that cannot make a knee, naming what is missing and the fix."""
    parts = set(spec.get("stl", {}).get("parts", {}))
    for p in spec.get("stl", {}).get("parts", {}).values():
        parts |= set(p.get("split", []))
    missing = [p for p in PARTS if p not in parts]
    if missing:
        raise StlError(f"{path}: a knee model needs every part of {list(PARTS)}; the spec has "
                       f"no {missing}: add their surfaces under [stl.parts.<name>] (the femur "
                       "cartilage with projection = \"cylinder\")")
    if "frames" not in spec:
        raise StlError(f"{path}: a knee from STL needs [frames] (medial_epicondyle, "
                       "lateral_epicondyle, hip_centre in mm in the surfaces' frame): they "
                       "define the FEA frame the loads are expressed in")
    if "knee" not in spec:
        raise StlError(f"{path}: an STL spec needs a [knee] table with the ligament "
                       "attachments ([knee.ligaments.<name>]) and meniscal horn attachments "
                       "([knee.meniscal_horns.<meniscus>]) to be a knee model (msfe.knee."
                       "stl_knee); without it, it only meshes the parts (msfe mesh --from-stl)")
    k = spec["knee"]
    bad = sorted(set(k) - _KNEE_KEYS)
    if bad:
        raise StlError(f"{path}: [knee] unknown key(s) {bad}; allowed {sorted(_KNEE_KEYS)}")
    ligs = k.get("ligaments", {})
    if not ligs:
        raise StlError(f"{path}: [knee.ligaments] is empty: give each ligament's two ends, "
                       "e.g. ACL = { femur = [x, y, z], tibia = [x, y, z] }")
    for name, ends in ligs.items():
        if not isinstance(ends, dict) or len(ends) != 2 or not set(ends) <= set(BODIES):
            raise StlError(f"{path}: [knee.ligaments] {name} = {ends!r}: give two ends, each "
                           f"one of {list(BODIES)} = [x, y, z]")
        for b, p in ends.items():
            _point(path, f"[knee.ligaments] {name}.{b}", p)
    horns = k.get("meniscal_horns", {})
    for m in ("meniscus_medial", "meniscus_lateral"):
        h = horns.get(m)
        if not isinstance(h, dict) or set(h) != {"anterior", "posterior"}:
            raise StlError(f"{path}: [knee.meniscal_horns.{m}] needs anterior = [x, y, z] and "
                           "posterior = [x, y, z], the horns' tibial attachments (without "
                           "them the menisci are held by contact alone)")
        for w, p in h.items():
            _point(path, f"[knee.meniscal_horns.{m}] {w}", p)
    if "quadriceps_insertion" in k:
        _point(path, "[knee] quadriceps_insertion", k["quadriceps_insertion"])


def _heights(X, tris) -> np.ndarray:
    """Signed distance along +y from each point X to the triangles above or below it (the
    lowest if several): +inf where none covers the point in the x-z plane."""
    from scipy.spatial import cKDTree

    V, F = tris
    P = V[F][:, :, [0, 2]]  # (nt, 3, 2) in the x-z plane
    c = P.mean(axis=1)
    r = float(np.linalg.norm(P - c[:, None], axis=2).max()) * (1 + 1e-9)
    cand = cKDTree(c).query_ball_point(X[:, [0, 2]], r)
    pi = np.repeat(np.arange(len(X)), [len(a) for a in cand])
    ti = np.concatenate([np.asarray(a, dtype=np.int64) for a in cand]) if len(pi) else \
        np.zeros(0, dtype=np.int64)
    out = np.full(len(X), np.inf)
    if not len(pi):
        return out
    a, b, cc = P[ti, 0], P[ti, 1], P[ti, 2]
    q = X[pi][:, [0, 2]]
    e1, e2, w = b - a, cc - a, q - a
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    ok = np.abs(det) > 1e-14
    det = np.where(ok, det, 1.0)
    l1 = (w[:, 0] * e2[:, 1] - w[:, 1] * e2[:, 0]) / det
    l2 = (e1[:, 0] * w[:, 1] - e1[:, 1] * w[:, 0]) / det
    tol = -1e-9
    inside = ok & (l1 >= tol) & (l2 >= tol) & (l1 + l2 <= 1 - tol)
    Y = V[F][:, :, 1]
    y = (1 - l1 - l2) * Y[ti, 0] + l1 * Y[ti, 1] + l2 * Y[ti, 2]
    np.minimum.at(out, pi[inside], (y - X[pi][:, 1])[inside])
    return out


def _triangles(mesh, surface):
    q = mesh.face_nodes(surface)
    return mesh.nodes, np.vstack([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])


def knee_from_spec(path, flexion_deg: float | None = None, stl_model=None) -> KneeModel:
    """The KneeModel of an STL spec with [frames] and [knee] (module docstring), its femur
    and patella at flexion_deg (None: the imaged pose's flexion). stl_model: the spec's
    parts already meshed by msfe.knee.stl.build_from_spec (its mesh is moved in place)."""
    path = Path(path)
    spec = read_spec(path)
    check_knee_table(path, spec)
    k = spec["knee"]
    sm = stl_model if stl_model is not None else build_from_spec(path)  # in the femoral FEA frame
    o, R_fem = sm.frame
    mesh = sm.mesh
    f0 = float(k.get("flexion_deg", 0.0))
    f1 = f0 if flexion_deg is None else float(flexion_deg)
    A0 = rot_x(flexion_angle(f0))  # the femur's axes in the tibial frame, imaged pose
    ns = mesh.node_sets

    def to_tibial(p):  # a point of the spec (surfaces' frame) in the tibial FEA frame
        return A0 @ (R_fem.T @ (np.asarray(p, float) - o))

    mesh.nodes = mesh.nodes @ A0.T
    for key, v in mesh.node_fields.items():
        if v.ndim == 2 and v.shape[1] == 3:
            mesh.node_fields[key] = v @ A0.T
    moving = np.concatenate([ns["femoral_cartilage"], ns["patellar_cartilage"]])
    # the femur and patella turned about the femoral origin to the requested flexion
    Q = rot_x(flexion_angle(f1) - flexion_angle(f0))
    mesh.nodes[moving] = mesh.nodes[moving] @ Q.T
    for v in mesh.node_fields.values():
        if v.ndim == 2 and v.shape[1] == 3:
            v[moving] = v[moving] @ Q.T
    ligaments = {}
    for name, ends in k["ligaments"].items():
        ligaments[name] = {b: (Q @ to_tibial(p) if b in ("femur", "patella") else to_tibial(p))
                           for b, p in ends.items()}
    load_points = {}
    if "quadriceps_insertion" in k:
        load_points["patella"] = Q @ to_tibial(k["quadriceps_insertion"])
    up = np.array([0.0, 1.0, 0.0])
    # menisci resting on the tibial cartilage: lifted where they overlap it
    m_gap = float(k.get("meniscus_gap", MENISCUS_GAP))
    lifts = {}
    tib_nodes = np.concatenate([ns["tibial_articular_medial"], ns["tibial_articular_lateral"]])
    for m in ("meniscus_medial", "meniscus_lateral"):
        h = _heights(mesh.nodes[tib_nodes], _triangles(mesh, f"{m}_tibial"))
        h = h[np.isfinite(h)]
        lift = max(0.0, m_gap - float(h.min())) if h.size else 0.0
        mesh.nodes[ns[m]] += lift * up
        lifts[m] = lift
    # femur and patella moved along y to the start gap
    gap = float(k.get("gap", DEFAULT_GAP))
    below = np.concatenate([tib_nodes, ns["meniscus_medial_femoral"], ns["meniscus_lateral_femoral"]])
    h = _heights(mesh.nodes[below], _triangles(mesh, "femoral_articular"))
    h = h[np.isfinite(h)]
    if not h.size:
        raise StlError(f"{path}: no femoral cartilage lies above the tibial cartilage or the "
                       "menisci along the tibial y axis: check [frames] (y toward the hip) "
                       "and the parts' placement")
    dy = gap - float(h.min())
    mesh.nodes[moving] += dy * up
    t = dy * up
    for ends in ligaments.values():
        for b in ends:
            if b in ("femur", "patella"):
                ends[b] = ends[b] + t
    if "patella" in load_points:
        load_points["patella"] = load_points["patella"] + t
    # the sets that knee_model and the post-processing look up by name
    ns["tibial_bone"] = np.concatenate([ns["tibial_bone_medial"], ns["tibial_bone_lateral"]])
    for side in ("medial", "lateral"):
        ns[f"tibia_{side}"] = ns[f"tibial_cartilage_{side}"]
    # the patellofemoral master: the femoral articular faces turned toward the patella
    fq = mesh.face_nodes("femoral_articular")
    X = mesh.nodes[fq]
    n = np.cross(X[:, 2] - X[:, 0], X[:, 3] - X[:, 1])
    c_p = mesh.nodes[ns["patellar_articular"]].mean(axis=0) - t
    d = c_p - c_p[0] * np.array([1.0, 0.0, 0.0])  # toward the patella, normal to the axis
    # within 60 deg of the direction to the patella: the trochlea, not the distal condyles
    troch = (n @ d) > 0.5 * np.linalg.norm(n, axis=1) * np.linalg.norm(d)
    if not troch.any():
        raise StlError(f"{path}: no femoral articular face turns toward the patellar cartilage")
    mesh.surfaces["femoral_articular_trochlea"] = mesh.surfaces["femoral_articular"][troch]
    horns = {}
    r_h = float(k.get("horn_radius", HORN_RADIUS))
    for m in ("meniscus_medial", "meniscus_lateral"):
        ids = ns[m]
        for which, p in k["meniscal_horns"][m].items():
            P = to_tibial(p)
            dist = np.linalg.norm(mesh.nodes[ids] - P, axis=1)
            tip = mesh.nodes[ids[np.argmin(dist)]]
            sel = ids[np.linalg.norm(mesh.nodes[ids] - tip, axis=1) <= r_h]
            sname = f"{m}_horn_{which}"
            ns[sname] = sel
            horns[sname] = {"node_set": sname, "tibia": P}
        a, b = ns[f"{m}_horn_anterior"], ns[f"{m}_horn_posterior"]
        if np.intersect1d(a, b).size:
            raise StlError(f"{path}: the {m} horn sets overlap (horn_radius {r_h} mm): the "
                           "anterior and posterior attachments are too close; give smaller "
                           "horn_radius or check the points")
    # the STL route's bound (msfe.knee.stl.mesh_part checked each part against it already):
    # a segmentation's thin edges make flatter elements than the parametric builder's
    quality = check_quality(mesh, max_aspect=STL_MAX_ASPECT, source=f"knee from {path}")
    R_f = rot_x(flexion_angle(f1))
    frames = {
        "tibia": (np.zeros(3), np.eye(3)),
        "femur": (t.copy(), R_f.copy()),
        "patella": (t.copy(), R_f.copy()),
        # the tibial FEA frame in the surfaces' frame: origin and axes (columns)
        "tibial_fea_in_geometry": (o.copy(), R_fem @ A0.T),
    }
    return KneeModel(
        name=str(k.get("name", path.stem)), mesh=mesh, parts=PARTS,
        reference_points={"femur": t.copy(), "patella": t.copy()},
        frames=frames, ligaments=ligaments, meniscal_horns=horns,
        ties={"femoral_bone": "femur", "patellar_bone": "patella", "tibial_bone": "fixed"},
        pose={"flexion_deg": f1, "gap": gap, "femur_dy": dy, "imaged_flexion_deg": f0,
              **{f"{m}_lift": v for m, v in lifts.items()}},
        load_points=load_points, reference={}, quality=quality,
        thickness={n_: dict(p.thickness) for n_, p in sm.parts.items()},
    )


def write_stl_spec(recipe, out_dir, transform=None, element_size: float = 2.6,
                   femur_element_size: float = 3.4, meniscus_element_size: float = 1.0,
                   layers: int = 3, meniscus_layers: int = 2) -> Path:
    """A parametric knee (recipe file or dict, at its start pose) as an STL spec: the six
    parts as closed STL surfaces (mm) and OUT/knee_stl.toml with [frames] (the recipe's
    landmarks carried with the femur to its start pose) and [knee] (ligament ends, horn
    attachments, quadriceps insertion). A template for a subject's own spec, and the
    round trip that checks the STL route (tests/test_knee_stl_model.py). transform: a rigid
    motion (R (3, 3), t (3,)) applied to every surface and point (a made-up scan frame).
    The default sizes make a coarse knee (~5k hex8): the menisci need ~1 mm facets for
    the strip grid to hold 95 % of their volume."""
    import trimesh

    from msfe.fe import hex8
    from msfe.fe.mesh import boundary_faces
    from msfe.knee.build import build_knee
    from msfe.knee.recipe import load_recipe

    rec = load_recipe(recipe) if not isinstance(recipe, dict) else dict(recipe)
    k = build_knee(rec, reference=False)
    R_s, t_s = (np.eye(3), np.zeros(3)) if transform is None else \
        (np.asarray(transform[0], float), np.asarray(transform[1], float))

    def scan(p):
        return R_s @ np.asarray(p, float) + t_s

    def vec(v):
        return "[" + ", ".join(f"{x:.9f}" for x in np.ravel(v)) + "]"

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for part in PARTS:
        el = k.mesh.elements[k.mesh.element_sets[part]]
        bf = boundary_faces(el)
        fn = el[bf[:, 0][:, None], hex8.FACES[bf[:, 1]]]
        s = trimesh.Trimesh(k.mesh.nodes @ R_s.T + t_s,
                            np.vstack([fn[:, [0, 1, 2]], fn[:, [0, 2, 3]]]), process=False)
        s.remove_unreferenced_vertices()
        s.export(str(out / f"{part}.stl"))
    t, R = k.frames["femur"]  # the femoral landmarks move with the femur to its start pose
    up, ant = R_s @ np.array([0.0, 1.0, 0.0]), R_s @ np.array([0.0, 0.0, 1.0])
    L = [f"# msfe STL spec written by msfe.knee.stl_knee.write_stl_spec from the recipe "
         f"{rec['model.name']!r}", "[stl]", 'units = "mm"', f"element_size = {element_size}",
         f"layers = {layers}", "t_min = 0.5", f"articular_direction = {vec(up)}",
         f"split_line = {vec(ant)}", ""]
    for part in PARTS:
        L += [f"[stl.parts.{part}]", f'surface = "{part}.stl"']
        if part == "femoral_cartilage":
            L += ['projection = "cylinder"', f"element_size = {femur_element_size}"]
        elif part == "patellar_cartilage":
            L += [f"articular_direction = {vec(-ant)}", f"split_line = {vec(up)}"]
        elif part.startswith("meniscus"):
            L += [f"element_size = {meniscus_element_size}", f"layers = {meniscus_layers}"]
        L.append("")
    L.append("[frames]  # mm, in the surfaces' frame")
    L += [f"{n} = {vec(scan(R @ np.asarray(rec[f'frames.{n}'], float) + t))}"
          for n in ("medial_epicondyle", "lateral_epicondyle", "hip_centre")]
    L += ["", "[knee]", f'name = "{rec["model.name"]}_stl"',
          f"flexion_deg = {float(k.pose['flexion_deg'])}", f"gap = {float(k.pose['gap'])}"]
    if "patella" in k.load_points:
        L.append(f"quadriceps_insertion = {vec(scan(k.load_points['patella']))}")
    L.append("")
    for n, ends in k.ligaments.items():
        L.append(f"[knee.ligaments.{n}]")
        L += [f"{b} = {vec(scan(p))}" for b, p in ends.items()]
    for m in ("meniscus_medial", "meniscus_lateral"):
        L.append(f"[knee.meniscal_horns.{m}]")
        L += [f"{w} = {vec(scan(k.meniscal_horns[f'{m}_horn_{w}']['tibia']))}"
              for w in ("anterior", "posterior")]
    spec = out / "knee_stl.toml"
    spec.write_text("\n".join(L) + "\n")
    return spec
