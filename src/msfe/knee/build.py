"""build_knee(recipe) -> KneeModel: the parametric knee meshed with layered hexahedra.

One global Mesh in the tibial FEA frame (mm) holds every part; element sets, element-face
surfaces, node sets and the node fields depth / normal / split_line / circumferential
are named in docs/theory.md part G. The femur and patella are placed at the start pose
(flexion about x, then moved along y until the smallest vertical clearance to the tibial
cartilage equals the recipe gap).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from msfe.fe.mesh import Mesh, QualityReport, check_quality
from msfe.knee import geometry as geo
from msfe.knee.layered import LayeredPart, cast_layers, disk_grid, rect_grid, tangent_field
from msfe.knee.recipe import RecipeError

PARTS = (
    "femoral_cartilage",
    "tibial_cartilage_medial",
    "tibial_cartilage_lateral",
    "patellar_cartilage",
    "meniscus_medial",
    "meniscus_lateral",
)
# clearance of the menisci above the tibial cartilage when the recipe gives none (mm):
# they rest on it, as in MRI-based knees; a hair above it so that no facet-chord overlap
# of the two curved surfaces (~h^2 / 8 R; 0.003 mm on the coarse knee) loads them before
# the femur does
MENISCUS_GAP = 0.02
# meniscal edge relief (width, radius) in mm, recipe meniscus.<side>.edge_relief_*; off by
# default: 3 mm / 5 mm (0.9 mm below the condyle's cartilage edge) kept a tibial element
# under the medial condyle's edge from inverting, but the coarse stance then stopped
# earlier in msfe (0.210 s against 0.223 s) and at the same time in CalculiX (docs/theory.md
# part G, 2.4)
EDGE_RELIEF = (0.0, 5.0)
MAX_ASPECT = 12.0  # stated bound for the layered cartilage meshes (docs/theory.md part G)


@dataclass
class KneeModel:
    """The meshed knee and what the solver needs to attach to it (all in the tibial frame)."""

    name: str
    mesh: Mesh
    parts: tuple[str, ...]
    reference_points: dict[str, np.ndarray]  # "femur", "patella": (3,)
    frames: dict[str, tuple[np.ndarray, np.ndarray]]  # name -> (origin (3,), R (3, 3))
    ligaments: dict[str, dict[str, np.ndarray]]  # name -> {body: point (3,)}
    meniscal_horns: dict[str, dict]  # name -> {"node_set": str, "tibia": point (3,)}
    ties: dict[str, str]  # node set -> "femur" | "patella" | "fixed"
    pose: dict[str, float]
    # body -> where its MS muscle force acts (patella: the quadriceps insertion), (3,)
    load_points: dict[str, np.ndarray] = field(default_factory=dict)
    reference: dict[str, dict[str, float]] = field(default_factory=dict)  # exact integrals
    thickness: dict[str, dict[str, float]] = field(default_factory=dict)  # min/mean/max, mm
    quality: QualityReport | None = None

    def counts(self) -> dict[str, int]:
        return {p: len(self.mesh.element_sets[p]) for p in self.parts}


# ---------------------------------------------------------------- shapes from the recipe


def shapes(rec: dict) -> dict:
    r = rec
    d2r = np.deg2rad
    fem = geo.Femur(
        R0=r["femur.radius"], t=r["femur.thickness"], rho_f=r["femur.frontal_radius"],
        xc=r["femur.condyle_centre_x"], hw=r["femur.condyle_half_width"],
        hw_out=r.get("femur.condyle_outer_half_width"),
        th_post=d2r(r["femur.theta_posterior_deg"]), th_notch=d2r(r["femur.theta_notch_deg"]),
        th_ant=d2r(r["femur.theta_anterior_deg"]), blend=d2r(r["femur.blend_deg"]),
        g=r["femur.groove_depth"], s_g=r["femur.groove_width"],
    )
    out = {"femur": fem}
    for side in ("medial", "lateral"):
        p = f"tibia.{side}."
        out[f"plateau_{side}"] = geo.Plateau(
            cx=r[p + "centre_xz"][0], cz=r[p + "centre_xz"][1], a_ap=r[p + "semi_axis_ap"],
            b_ml=r[p + "semi_axis_ml"], y0=r[p + "bone_y"], slope_deg=r[p + "slope_deg"],
            ks=r[p + "curvature_sagittal"], kf=r[p + "curvature_frontal"],
            t0=r[p + "thickness"], taper=r[p + "taper"],
        )
    flex = geo.flexion_angle(r["pose.flexion_deg"])  # the femur's rotation about +x
    gap = r["pose.gap"]
    dy, contact = femur_offset(fem, [out["plateau_medial"], out["plateau_lateral"]], flex, gap)
    out["patella"] = geo.Patella(
        femur=fem, a_ml=r["patella.semi_axis_ml"], b_pd=r["patella.semi_axis_pd"],
        th_p=d2r(r["patella.centre_theta_deg"]), t0=r["patella.thickness"],
        taper=r["patella.taper"], gap=gap,
    )
    for side in ("medial", "lateral"):
        m = f"meniscus.{side}."
        pl = out[f"plateau_{side}"]
        # default centre: the first femoro-tibial contact point of that compartment
        c = r.get(m + "centre_xz", contact[0 if side == "medial" else 1])
        out[f"meniscus_{side}"] = geo.Meniscus(
            plateau=pl, femur=fem, cx=c[0], cz=c[1], r_in=r[m + "inner_radius"],
            r_out=r[m + "outer_radius"], phi_open=d2r(r[m + "opening_direction_deg"]),
            gap_angle=d2r(r[m + "opening_deg"]), h_in=r[m + "height_inner"],
            h_out=r[m + "height_outer"], gap=gap, flex=flex, dy=dy,
            gap_tibia=r.get("pose.meniscus_gap", MENISCUS_GAP),
            relief_w=r.get(m + "edge_relief_width", EDGE_RELIEF[0]),
            relief_rho=r.get(m + "edge_relief_radius", EDGE_RELIEF[1]),
            horn_taper=d2r(r.get(m + "horn_taper_deg", 0.0)),
            horn_ratio=r.get(m + "horn_height_ratio", 1.0),
        )
    out["pose"] = {"flexion_deg": r["pose.flexion_deg"], "gap": gap, "femur_dy": dy}
    out["contact_xz"] = contact
    return out


def femur_offset(fem: geo.Femur, plateaus, flex: float, gap: float):
    """Translation of the femur along y giving the smallest vertical clearance = gap.

    Returns dy and the (x, z) of the closest point on each plateau (first contact).
    """
    rho, phi = np.meshgrid(np.linspace(0, 1, 161), np.linspace(0, 2 * np.pi, 361), indexing="ij")
    worst, points = -np.inf, []
    for pl in plateaus:
        x = pl.cx + pl.b_ml * rho * np.cos(phi)
        z = pl.cz + pl.a_ap * rho * np.sin(phi)
        d = pl.top_y(x, z) - fem.lower_surface_y(x, z, flex, 0.0)
        i = np.unravel_index(np.argmax(d), d.shape)
        points.append(np.array([x[i], z[i]]))
        worst = max(worst, float(d[i]))
    return gap + worst, points


# ---------------------------------------------------------------- parts


def _femur_part(rec, fem: geo.Femur, pose_R, pose_t):
    ntc, ntt = rec["femur.cells_theta_condyle"], rec["femur.cells_theta_trochlea"]
    nxc, nxn = rec["femur.cells_x_condyle"], rec["femur.cells_x_notch"]
    th = np.concatenate([
        np.linspace(fem.th_post, fem.th_notch, ntc + 1)[:-1],
        np.linspace(fem.th_notch, fem.th_ant, ntt + 1),
    ])
    xb = fem.x_breaks
    x = np.concatenate([
        np.linspace(xb[0], xb[1], nxc + 1)[:-1], np.linspace(xb[1], xb[2], nxn + 1)[:-1],
        np.linspace(xb[2], xb[3], nxc + 1),
    ])
    active = np.ones((len(th) - 1, len(x) - 1), bool)
    active[:ntc, nxc:nxc + nxn] = False  # intercondylar notch
    uv, quads, cell = rect_grid(th, x, active)
    T, X = uv[:, 0], uv[:, 1]
    top = geo.Femur.point(T, X, fem.r_art(T, X)) @ pose_R.T + pose_t
    bot = geo.Femur.point(T, X, fem.r_bone(T, X)) @ pose_R.T + pose_t
    part = cast_layers(top, bot, quads, rec["femur.layers"], name="femoral_cartilage")
    arc = np.stack([np.zeros_like(T), np.sin(T), np.cos(T)], axis=1) @ pose_R.T
    split = _split(rec["femur.split_line"], arc, pose_R, part, "femoral_cartilage")
    tc = 0.5 * (th[cell[:, 0]] + th[cell[:, 0] + 1])
    xc = 0.5 * (x[cell[:, 1]] + x[cell[:, 1] + 1])
    zone = np.where(tc > fem.th_notch, "trochlea", np.where(xc > 0, "medial", "lateral"))
    return part, split, {"zone": zone}


def _split(spec, arc_dir_cols, pose_R, part: LayeredPart, name):
    if isinstance(spec, str):  # "flexion_arc": the sagittal tangent about the flexion axis
        d = arc_dir_cols[part.column]
    else:
        d = pose_R @ np.asarray(spec, float)
    return tangent_field(part.normal, d, name)


def _plateau_part(rec, side, pl: geo.Plateau):
    p = f"tibia.{side}."
    uv, quads, _ = disk_grid(rec[p + "core_cells"], rec[p + "ring_cells"])
    x, z = pl.from_disk(uv)
    top = np.stack([x, pl.top_y(x, z), z], axis=1)
    bot = np.stack([x, pl.bone_y(x, z), z], axis=1)
    name = f"tibial_cartilage_{side}"
    part = cast_layers(top, bot, quads, rec[p + "layers"], name=name)
    return part, tangent_field(part.normal, rec[p + "split_line"], name)


def _patella_part(rec, pat: geo.Patella, pose_R, pose_t):
    uv, quads, _ = disk_grid(rec["patella.core_cells"], rec["patella.ring_cells"])
    X, T = pat.from_disk(uv)
    top = geo.Femur.point(T, X, pat.r_art(T, X)) @ pose_R.T + pose_t
    bot = geo.Femur.point(T, X, pat.r_bone(T, X)) @ pose_R.T + pose_t
    part = cast_layers(top, bot, quads, rec["patella.layers"], name="patellar_cartilage")
    arc = np.stack([np.zeros_like(T), np.sin(T), np.cos(T)], axis=1) @ pose_R.T
    return part, _split(rec["patella.split_line"], arc, pose_R, part, "patellar_cartilage")


def _meniscus_part(rec, side, men: geo.Meniscus):
    m = f"meniscus.{side}."
    nphi, nr = rec[m + "cells_circumferential"], rec[m + "cells_radial"]
    phi = np.linspace(*men.phi_range, nphi + 1)
    r = np.linspace(men.r_in, men.r_out, nr + 1)
    uv, quads, _ = rect_grid(phi, r)
    PH, R = uv[:, 0], uv[:, 1]
    x, z = men.xz(R, PH)
    ybot = men.bottom_y(x, z)
    ytop = men.top_y(x, z, R)
    h = ytop - ybot
    name = f"meniscus_{side}"
    if h.min() < rec[m + "min_height"]:
        i = int(np.argmin(h))
        raise RecipeError(
            f"{rec.get('path', 'recipe')}: [meniscus.{side}] height {h[i]:.3f} mm at "
            f"x={x[i]:.1f}, z={z[i]:.1f} is below min_height {rec[m + 'min_height']}: the "
            "femur is too close there; raise inner_radius or lower the tibial surface"
        )
    top = np.stack([x, ytop, z], axis=1)
    bot = np.stack([x, ybot, z], axis=1)
    part = cast_layers(top, bot, quads, rec[m + "layers"], name=name)
    phn = PH[part.column]
    circ = np.stack([-np.sin(phn), np.zeros_like(phn), np.cos(phn)], axis=1)
    ends = {}
    col_phi = np.isclose(PH, phi[0]), np.isclose(PH, phi[-1])
    for which, sel, sgn in ((0, col_phi[0], -1.0), (1, col_phi[1], 1.0)):
        nodes = np.nonzero(sel[part.column])[0]
        c = part.nodes[nodes].mean(axis=0)
        t = sgn * np.array([-np.sin(phi[[0, -1]][which]), 0.0, np.cos(phi[[0, -1]][which])])
        base = part.nodes[nodes][part.layer_of_node[nodes] == part.n_layers].mean(axis=0)
        ends[which] = (nodes, c, base + rec[m + "horn_attachment_offset"] * t)
    # the horn with the larger z is anterior
    ant = 0 if ends[0][1][2] > ends[1][1][2] else 1
    horns = {"anterior": ends[ant], "posterior": ends[1 - ant]}
    return part, circ, horns


# ---------------------------------------------------------------- assembly


def build_knee(
    rec: dict, check: bool = True, max_aspect: float = MAX_ASPECT, reference: bool = True
) -> KneeModel:
    """Mesh every part of a validated recipe (recipe.load_recipe) into one KneeModel.

    reference=False skips the exact volume/area integrals (most of the build time).
    """
    sh = shapes(rec)
    fem = sh["femur"]
    R = geo.rot_x(geo.flexion_angle(rec["pose.flexion_deg"]))
    t = np.array([0.0, sh["pose"]["femur_dy"], 0.0])

    parts: dict[str, tuple[LayeredPart, np.ndarray, np.ndarray]] = {}
    fpart, fsplit, finfo = _femur_part(rec, fem, R, t)
    parts["femoral_cartilage"] = (fpart, fsplit, None)
    for side in ("medial", "lateral"):
        p, s = _plateau_part(rec, side, sh[f"plateau_{side}"])
        parts[f"tibial_cartilage_{side}"] = (p, s, None)
    p, s = _patella_part(rec, sh["patella"], R, t)
    parts["patellar_cartilage"] = (p, s, None)
    horns = {}
    for side in ("medial", "lateral"):
        p, circ, h = _meniscus_part(rec, side, sh[f"meniscus_{side}"])
        # split_line: the hoop direction in the femoral surface; circumferential: the hoop itself
        parts[f"meniscus_{side}"] = (p, tangent_field(p.normal, circ, f"meniscus_{side}"), circ)
        horns[side] = h

    nodes, elems, depth, normal, split, circ = [], [], [], [], [], []
    node_sets, element_sets, surfaces = {}, {}, {}
    noff = eoff = 0
    offsets = {}
    for name, (p, s, c) in parts.items():
        offsets[name] = (noff, eoff)
        nodes.append(p.nodes)
        elems.append(p.elements + noff)
        depth.append(p.depth)
        normal.append(p.normal)
        split.append(s)
        circ.append(np.zeros_like(p.nodes) if c is None else c)
        element_sets[name] = np.arange(len(p.elements)) + eoff
        node_sets[name] = np.arange(len(p.nodes)) + noff
        noff += len(p.nodes)
        eoff += len(p.elements)

    def faces(name, f):
        return f + np.array([offsets[name][1], 0])

    def nset(name, ids):
        return ids + offsets[name][0]

    # femur
    fp = parts["femoral_cartilage"][0]
    zone_e = finfo["zone"][fp.quad_of_element[fp.articular_faces[:, 0]]]
    surfaces["femoral_articular"] = faces("femoral_cartilage", fp.articular_faces)
    for z in ("medial", "lateral", "trochlea"):
        surfaces[f"femoral_articular_{z}"] = faces("femoral_cartilage", fp.articular_faces[zone_e == z])
    surfaces["femoral_bone"] = faces("femoral_cartilage", fp.bone_faces)
    node_sets["femoral_bone"] = nset("femoral_cartilage", fp.bone_nodes)
    node_sets["femoral_articular"] = nset("femoral_cartilage", fp.articular_nodes)
    # tibia
    for side in ("medial", "lateral"):
        n = f"tibial_cartilage_{side}"
        tp = parts[n][0]
        surfaces[f"tibial_articular_{side}"] = faces(n, tp.articular_faces)
        surfaces[f"tibial_bone_{side}"] = faces(n, tp.bone_faces)
        node_sets[f"tibial_articular_{side}"] = nset(n, tp.articular_nodes)
        node_sets[f"tibial_bone_{side}"] = nset(n, tp.bone_nodes)
        node_sets[f"tibia_{side}"] = node_sets[n]
    node_sets["tibial_bone"] = np.concatenate(
        [node_sets["tibial_bone_medial"], node_sets["tibial_bone_lateral"]]
    )
    # patella
    pp = parts["patellar_cartilage"][0]
    surfaces["patellar_articular"] = faces("patellar_cartilage", pp.articular_faces)
    surfaces["patellar_bone"] = faces("patellar_cartilage", pp.bone_faces)
    node_sets["patellar_bone"] = nset("patellar_cartilage", pp.bone_nodes)
    node_sets["patellar_articular"] = nset("patellar_cartilage", pp.articular_nodes)
    # menisci: top = femoral side, bottom = tibial side
    meniscal_horns = {}
    for side in ("medial", "lateral"):
        n = f"meniscus_{side}"
        mp = parts[n][0]
        surfaces[f"{n}_femoral"] = faces(n, mp.articular_faces)
        surfaces[f"{n}_tibial"] = faces(n, mp.bone_faces)
        node_sets[f"{n}_femoral"] = nset(n, mp.articular_nodes)
        node_sets[f"{n}_tibial"] = nset(n, mp.bone_nodes)
        for which, (ids, _c, pt) in horns[side].items():
            sname = f"{n}_horn_{which}"
            node_sets[sname] = nset(n, ids)
            meniscal_horns[sname] = {"node_set": sname, "tibia": pt}

    mesh = Mesh(
        np.vstack(nodes), np.vstack(elems), node_sets, element_sets, surfaces,
        {
            "depth": np.concatenate(depth),
            "normal": np.vstack(normal),
            "split_line": np.vstack(split),
            "circumferential": np.vstack(circ),
        },
    )
    quality = check_quality(mesh, max_aspect=max_aspect, raise_error=check,
                            source=f"knee {rec['model.name']}")

    o_geo, R_geo = geo.fea_frame(
        rec["frames.medial_epicondyle"], rec["frames.lateral_epicondyle"], rec["frames.hip_centre"]
    )
    frames = {
        "tibia": (np.zeros(3), np.eye(3)),
        "femur": (t.copy(), R.copy()),
        "patella": (t.copy(), R.copy()),
        "tibial_fea_in_geometry": (o_geo, R_geo),
    }
    ligaments = {}
    for name, ends in rec["ligaments"].items():
        ligaments[name] = {
            b: (R @ p + t if b in ("femur", "patella") else np.asarray(p, float))
            for b, p in ends.items()
        }
    load_points = {}
    if "patella.quadriceps_insertion" in rec:
        load_points["patella"] = R @ np.asarray(rec["patella.quadriceps_insertion"], float) + t
    refs = {
        "femoral_cartilage": _ref(fem, "articular"),
        "tibial_cartilage_medial": _ref(sh["plateau_medial"], "articular"),
        "tibial_cartilage_lateral": _ref(sh["plateau_lateral"], "articular"),
        "patellar_cartilage": _ref(sh["patella"], "articular"),
        "meniscus_medial": _ref(sh["meniscus_medial"], "femoral"),
        "meniscus_lateral": _ref(sh["meniscus_lateral"], "femoral"),
    } if reference else {}
    return KneeModel(
        name=rec["model.name"], mesh=mesh, parts=PARTS,
        reference_points={"femur": t.copy(), "patella": t.copy()},
        frames=frames, ligaments=ligaments, meniscal_horns=meniscal_horns,
        ties={"femoral_bone": "femur", "patellar_bone": "patella", "tibial_bone": "fixed"},
        pose=sh["pose"], reference=refs, quality=quality, load_points=load_points,
        thickness={n: column_thickness(p) for n, (p, _s, _c) in parts.items()},
    )


def column_thickness(p: LayeredPart) -> dict[str, float]:
    """Lengths of the node columns from the articular to the bone side."""
    t = np.linalg.norm(p.nodes[p.layer_of_node == 0] - p.nodes[p.layer_of_node == p.n_layers], axis=1)
    return {"min": float(t.min()), "mean": float(t.mean()), "max": float(t.max())}


def _ref(shape, which) -> dict[str, float]:
    return {"volume": shape.reference_volume(), "area": shape.reference_area(which)}
