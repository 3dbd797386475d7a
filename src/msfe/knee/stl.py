"""Subject cartilage and menisci from segmented surfaces (STL/OBJ/PLY via trimesh).

Route (docs/theory.md part G): load and repair each surface (duplicate vertices, degenerate
and duplicate faces, inconsistent winding), bring it to mm, map it to a projection domain
(a fitted plane for tibial/patellar cartilage and menisci, a cylinder about the flexion axis
for femoral cartilage), rasterise the articular and bone-side heights over that domain,
take the footprint where the thickness is at least t_min, build a boundary-fitted quad grid
(O-grid for a disk-like footprint, a polar strip for a C- or O-shaped meniscus), cast it
through the thickness into layered hexahedra and check the quality.

Inputs per part: a closed surface (articular faces = those facing the articular side, bone
faces = those facing away), or an articular surface plus a bone surface (the bone side is
the bone surface below the articular one), or an articular surface and an assumed constant
thickness (stated by the user).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from msfe.fe.mesh import Mesh, MeshError, check_quality
from msfe.knee.layered import cast_layers, disk_grid, rect_grid, surface_names, tangent_field


class StlError(ValueError):
    """A surface the builder cannot use: names the file, what is wrong and the fix."""


# ---------------------------------------------------------------- loading and repair


@dataclass
class Surface:
    mesh: object  # trimesh.Trimesh in mm
    path: str
    scale: float  # factor applied to reach mm
    repairs: list[str] = field(default_factory=list)

    @property
    def closed(self) -> bool:
        return bool(self.mesh.is_watertight)


def load_surface(path, units: str = "auto") -> Surface:
    """Load a triangle surface, convert to mm and mend what trimesh can mend.

    units: "mm", "m" or "auto" (metres if the largest extent is below 1, as knee parts in
    mm are never that small).
    """
    import trimesh

    path = Path(path)
    if not path.exists():
        raise StlError(f"{path}: no such surface file")
    try:
        m = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for bad files
        raise StlError(f"{path}: cannot read the surface ({exc}); give STL, OBJ or PLY") from exc
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
        raise StlError(f"{path}: holds no triangles")
    ext = float(np.max(m.extents))
    if units == "auto":
        scale = 1000.0 if ext < 1.0 else 1.0
    elif units in ("m", "mm"):
        scale = 1000.0 if units == "m" else 1.0
    else:
        raise StlError(f"units must be 'auto', 'm' or 'mm', got {units!r}")
    repairs = []
    if scale != 1.0:
        m.apply_scale(scale)
        repairs.append(f"scaled x{scale:g} to mm (largest extent {ext:g} in file units)")
    nv = len(m.vertices)
    m.merge_vertices()
    if len(m.vertices) < nv:
        repairs.append(f"merged {nv - len(m.vertices)} duplicate vertices")
    nf = len(m.faces)
    m.update_faces(m.nondegenerate_faces())
    m.update_faces(m.unique_faces())
    m.remove_unreferenced_vertices()
    if len(m.faces) < nf:
        repairs.append(f"removed {nf - len(m.faces)} degenerate or duplicate faces")
    if not m.is_winding_consistent:
        trimesh.repair.fix_winding(m)
        repairs.append("made the face winding consistent")
    if m.is_watertight:
        if m.volume < 0:
            m.invert()
            repairs.append("inverted the surface (normals pointed inward)")
    else:
        before = len(m.faces)
        trimesh.repair.fill_holes(m)
        if m.is_watertight:
            repairs.append(f"filled holes with {len(m.faces) - before} faces")
            if m.volume < 0:
                m.invert()
    return Surface(m, str(path), scale, repairs)


def boundary_loops(mesh) -> int:
    from trimesh import grouping

    e = mesh.edges_sorted[grouping.group_rows(mesh.edges_sorted, require_count=1)]
    if not len(e):
        return 0
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    nv = len(mesh.vertices)
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(nv, nv))
    _, lab = connected_components(g, directed=False)
    return len(np.unique(lab[np.unique(e)]))


# ---------------------------------------------------------------- projection domains


@dataclass
class Projection:
    """Map xyz <-> (u, v, w): a plane (origin, e1, e2, n) or a cylinder about an axis.

    For the plane, w is the height along n; for the cylinder, u = R_ref * angle about the
    axis, v = position along the axis, w = radius. (u, v, w) is right-handed in both, so a
    face whose outward normal points to +w runs counter-clockwise in (u, v).
    """

    kind: str
    origin: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    n: np.ndarray  # plane normal, or the cylinder axis
    R_ref: float = 1.0
    angle0: float = 0.0

    def to_uvw(self, X):
        d = np.asarray(X, float) - self.origin
        if self.kind == "plane":
            return np.stack([d @ self.e1, d @ self.e2, d @ self.n], axis=-1)
        a, b = d @ self.e1, d @ self.e2
        ang = np.mod(np.arctan2(b, a) - self.angle0 + np.pi, 2 * np.pi) - np.pi
        return np.stack([self.R_ref * ang, d @ self.n, np.hypot(a, b)], axis=-1)

    def to_xyz(self, U):
        U = np.asarray(U, float)
        if self.kind == "plane":
            return self.origin + U[..., :1] * self.e1 + U[..., 1:2] * self.e2 + U[..., 2:] * self.n
        ang = U[..., :1] / self.R_ref + self.angle0
        radial = np.cos(ang) * self.e1 + np.sin(ang) * self.e2
        return self.origin + U[..., 1:2] * self.n + U[..., 2:] * radial


def fit_plane(points, weights, articular_direction) -> Projection:
    """Least-squares plane (area-weighted PCA); its normal oriented along articular_direction."""
    w = weights / weights.sum()
    c = w @ points
    d = points - c
    cov = (d * w[:, None]).T @ d
    vals, vecs = np.linalg.eigh(cov)
    n = vecs[:, 0]
    if np.dot(n, articular_direction) < 0:
        n = -n
    e1 = vecs[:, 2]
    e2 = np.cross(n, e1)
    return Projection("plane", c, e1, e2, n)


def cylinder_about(axis_point, axis_dir, points, weights) -> Projection:
    """Cylinder projection about a given axis (e.g. the epicondylar/flexion axis)."""
    a = np.asarray(axis_dir, float)
    a = a / np.linalg.norm(a)
    p = np.asarray(axis_point, float)
    d = points - p
    radial = d - np.outer(d @ a, a)
    rr = np.linalg.norm(radial, axis=1)
    w = weights / weights.sum()
    mean_dir = w @ (radial / rr[:, None])
    if np.linalg.norm(mean_dir) < 1e-6:
        raise StlError("the surface wraps all around the cylinder axis; cannot unroll it")
    e1 = mean_dir / np.linalg.norm(mean_dir)
    e2 = np.cross(a, e1)
    return Projection("cylinder", p, e1, e2, a, R_ref=float(w @ rr), angle0=0.0)


# ---------------------------------------------------------------- rasterising


def _raster_kernel():
    import numba

    @numba.njit(cache=True)
    def raster(T, u0, v0, h, nu, nv, fmax, fmin, bmax, bmin, nf, nb):
        for t in range(T.shape[0]):
            u1, v1, w1 = T[t, 0, 0], T[t, 0, 1], T[t, 0, 2]
            u2, v2, w2 = T[t, 1, 0], T[t, 1, 1], T[t, 1, 2]
            u3, v3, w3 = T[t, 2, 0], T[t, 2, 1], T[t, 2, 2]
            det = (v2 - v3) * (u1 - u3) + (u3 - u2) * (v1 - v3)
            if abs(det) < 1e-14:
                continue
            front = det > 0
            i0 = max(0, int(np.ceil((min(u1, u2, u3) - u0) / h)))
            i1 = min(nu - 1, int(np.floor((max(u1, u2, u3) - u0) / h)))
            j0 = max(0, int(np.ceil((min(v1, v2, v3) - v0) / h)))
            j1 = min(nv - 1, int(np.floor((max(v1, v2, v3) - v0) / h)))
            for i in range(i0, i1 + 1):
                pu = u0 + i * h
                for j in range(j0, j1 + 1):
                    pv = v0 + j * h
                    l1 = ((v2 - v3) * (pu - u3) + (u3 - u2) * (pv - v3)) / det
                    l2 = ((v3 - v1) * (pu - u3) + (u1 - u3) * (pv - v3)) / det
                    l3 = 1.0 - l1 - l2
                    if l1 < 0.0 or l2 < 0.0 or l3 < 0.0:
                        continue
                    w = l1 * w1 + l2 * w2 + l3 * w3
                    if front:
                        fmax[i, j] = max(fmax[i, j], w)
                        fmin[i, j] = min(fmin[i, j], w)
                        nf[i, j] += 1
                    else:
                        bmax[i, j] = max(bmax[i, j], w)
                        bmin[i, j] = min(bmin[i, j], w)
                        nb[i, j] += 1

    return raster


_RASTER = None


@dataclass
class Raster:
    u0: float
    v0: float
    h: float
    fmax: np.ndarray
    fmin: np.ndarray
    bmax: np.ndarray
    bmin: np.ndarray
    nf: np.ndarray
    nb: np.ndarray


def rasterise(tri_uvw: np.ndarray, box, h: float) -> Raster:
    """Heights of the faces over pixel centres: max/min and counts of front/back faces."""
    global _RASTER
    if _RASTER is None:
        _RASTER = _raster_kernel()
    (ulo, vlo), (uhi, vhi) = box
    # an irrational offset keeps pixel centres off the edges of structured triangulations
    u0, v0 = ulo - 2 * h + 0.31830988 * h, vlo - 2 * h + 0.27182818 * h
    nu = int(np.ceil((uhi - u0) / h)) + 3
    nv = int(np.ceil((vhi - v0) / h)) + 3
    shape = (nu, nv)
    r = Raster(
        u0, v0, h, np.full(shape, -np.inf), np.full(shape, np.inf), np.full(shape, -np.inf),
        np.full(shape, np.inf), np.zeros(shape, np.int64), np.zeros(shape, np.int64),
    )
    _RASTER(np.ascontiguousarray(tri_uvw, dtype=np.float64), u0, v0, h, nu, nv,
            r.fmax, r.fmin, r.bmax, r.bmin, r.nf, r.nb)
    return r


def _sample(field_, valid, r: Raster, uv):
    """Bilinear interpolation of a pixel field at points uv, invalid pixels filled nearest."""
    from scipy import ndimage

    f = np.array(field_, float)
    if not valid.all():
        idx = ndimage.distance_transform_edt(~valid, return_distances=False, return_indices=True)
        f = f[idx[0], idx[1]]
    return ndimage.map_coordinates(
        f, [(uv[:, 0] - r.u0) / r.h, (uv[:, 1] - r.v0) / r.h], order=1, mode="nearest"
    )


def _steep_removed(tri, min_cos=0.02):
    """Drop faces within ~1 deg of parallel to the projection direction: seen edge-on they
    add sliver pixels with partial heights and no volume."""
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    nrm = np.cross(e1, e2)
    c = np.abs(nrm[:, 2]) / np.maximum(np.linalg.norm(nrm, axis=1), 1e-300)
    return tri[c >= min_cos]


# ---------------------------------------------------------------- footprint grids


def _polar_profile(mask, r: Raster, centre, n_ang=720):
    """For each ray from centre: inside samples (n_ang, n_rad) and the radii sampled."""
    from scipy import ndimage

    rmax = r.h * np.hypot(*mask.shape)
    rad = np.arange(0.0, rmax, 0.25 * r.h)
    ang = np.linspace(0, 2 * np.pi, n_ang, endpoint=False)
    U = centre[0] + np.outer(np.cos(ang), rad)
    V = centre[1] + np.outer(np.sin(ang), rad)
    inside = ndimage.map_coordinates(
        mask.astype(float), [(U - r.u0) / r.h, (V - r.v0) / r.h], order=1, mode="constant"
    ) >= 0.5
    return ang, rad, inside


def _smooth_periodic(y, k=5):
    ker = np.ones(k) / k
    pad = np.concatenate([y[-k:], y, y[:k]])
    return np.convolve(pad, ker, mode="same")[k:-k]


def disk_footprint(mask, r: Raster, centre, n_core, n_ring, cluster=1.8):
    """O-grid over a star-shaped footprint: unit-disk grid scaled by the boundary radius."""
    ang, rad, inside = _polar_profile(mask, r, centre)
    first_out = np.argmax(~inside, axis=1)
    if np.any(first_out == 0):
        raise StlError("the footprint is not star-shaped about its centroid (a ray starts outside)")
    rb = _smooth_periodic(rad[first_out - 1] + 0.125 * r.h)
    uv, quads, _ = disk_grid(n_core, n_ring, cluster=cluster)
    phi = np.mod(np.arctan2(uv[:, 1], uv[:, 0]), 2 * np.pi)
    rho = np.hypot(uv[:, 0], uv[:, 1])
    R = np.interp(phi, np.append(ang, 2 * np.pi), np.append(rb, rb[0]))
    pts = centre + (rho * R)[:, None] * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    return pts, quads


def circle_centre(mask, r: Raster):
    """Centre of the least-squares circle through the footprint pixels (Kasa fit)."""
    ij = np.argwhere(mask)
    P = np.array([r.u0, r.v0]) + r.h * ij
    A = np.column_stack([2 * P, np.ones(len(P))])
    sol = np.linalg.lstsq(A, (P**2).sum(axis=1), rcond=None)[0]
    return sol[:2]


def strip_footprint(mask, r: Raster, centre, h_target, min_width_frac=0.35):
    """Polar strip over a C-shaped footprint about centre: inner/outer radius per angle.

    Angles where the radial width is below min_width_frac of the median width (the tips
    of tapering horns) are left out.
    """
    ang, rad, inside = _polar_profile(mask, r, centre)
    has = inside.any(axis=1)
    first_in = np.argmax(inside, axis=1)
    # end of the first inside run
    after = np.where(np.arange(len(rad))[None] >= first_in[:, None], ~inside, False)
    first_out = np.where(after.any(axis=1), np.argmax(after, axis=1), len(rad))
    r_in = rad[first_in] - 0.125 * r.h
    r_out = rad[first_out - 1] + 0.125 * r.h
    width = np.where(has, r_out - r_in, 0.0)
    ok = has & (width >= min_width_frac * np.median(width[has]))
    if ok.all():  # closed ring
        raise StlError(
            "the footprint is a closed ring; split it (e.g. at the horns) or give a C-shaped part"
        )
    if not ok.any():
        raise StlError("no ray from the footprint centroid crosses the part")
    # the longest run of covered angles (cyclic)
    k = np.argmin(ok)  # start scanning after a gap
    okr = np.roll(ok, -k)
    runs, start = [], None
    for i, v in enumerate(np.append(okr, False)):
        if v and start is None:
            start = i
        if not v and start is not None:
            runs.append((start, i))
            start = None
    s0, s1 = max(runs, key=lambda t: t[1] - t[0])
    idx = (np.arange(s0, s1) + k) % len(ang)
    a = np.unwrap(ang[idx])
    ri = _smooth_open(r_in[idx])
    ro = _smooth_open(r_out[idx])
    mean_r = 0.5 * (ri + ro).mean()
    nphi = max(4, int(round((a[-1] - a[0]) * mean_r / h_target)))
    nr = max(1, int(round((ro - ri).mean() / h_target)))
    phi = np.linspace(a[0], a[-1], nphi + 1)
    # half uniform, half cosine spacing across the strip: resolves the rounded inner and
    # outer rims without flat slivers at the edges of wide strips
    u = np.arange(nr + 1) / nr
    s = 0.5 * u + 0.25 * (1 - np.cos(np.pi * u))
    uv, quads, _ = rect_grid(phi, s)
    Ri = np.interp(uv[:, 0], a, ri)
    Ro = np.interp(uv[:, 0], a, ro)
    rr = Ri + uv[:, 1] * (Ro - Ri)
    pts = centre + rr[:, None] * np.stack([np.cos(uv[:, 0]), np.sin(uv[:, 0])], axis=1)
    return pts, quads, uv[:, 0]


def _smooth_open(y, k=5):
    pad = np.concatenate([np.full(k, y[0]), y, np.full(k, y[-1])])
    return np.convolve(pad, np.ones(k) / k, mode="same")[k:-k]


def _unsupported(src, name, kind, projection, detail):
    return StlError(
        f"{src} ({name}): the {kind} grid {detail} over the fitted {projection}: the footprint "
        "is neither star-shaped about its centroid nor a C-shaped strip about one centre; "
        "split the surface into such pieces"
    )


def _check_cover(uv, quads, mask_area, kind, src, name, projection, min_coverage):
    """The 2-D grid must not fold (one orientation) and must cover the footprint."""
    P = uv[quads]
    x, y = P[..., 0], P[..., 1]
    signed = 0.5 * np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1)
    if not (np.all(signed > 0) or np.all(signed < 0)):
        raise _unsupported(src, name, kind, projection,
                           f"folds ({int(min((signed > 0).sum(), (signed < 0).sum()))} cells)")
    cover = np.abs(signed).sum() / mask_area
    if cover < min_coverage:
        raise _unsupported(src, name, kind, projection, f"covers only {100 * cover:.0f} % of it")


# ---------------------------------------------------------------- one part


@dataclass
class StlPart:
    name: str
    mesh: Mesh
    projection: Projection
    thickness: dict[str, float]  # min / mean / max over the columns
    volume: float  # mesh volume
    reference_volume: float | None  # enclosed volume of the repaired surface, when closed
    footprint: str  # "disk" or "strip"
    raster_volume: float  # column integral of the height maps over the footprint pixels
    repairs: list[str]
    quality: object


def mesh_part(
    name: str,
    surface: Surface,
    *,
    bone: Surface | None = None,
    thickness: float | None = None,
    articular_direction=None,
    projection: str = "plane",
    axis: tuple | None = None,
    element_size: float = 1.0,
    layers: int = 4,
    t_min: float = 0.5,
    pixel: float | None = None,
    split_line=(0.0, 0.0, 1.0),
    max_aspect: float = 40.0,
    min_coverage: float = 0.95,
) -> StlPart:
    """Layered hex8 mesh of one cartilage or meniscus from its surface(s); see module doc."""
    from scipy import ndimage

    m = surface.mesh
    src = surface.path
    if bone is None and thickness is None and not surface.closed:
        raise StlError(
            f"{src}: the surface is open ({boundary_loops(m)} boundary loop(s)) and trimesh "
            "could not close it; a closed surface is needed to find the bone side. Give the "
            "bone surface (--bone), an assumed constant thickness (--thickness), or close it"
        )
    centres = m.triangles_center
    areas = m.area_faces
    if projection == "plane":
        if articular_direction is None:
            if bone is None:
                raise StlError(
                    f"{src}: give the articular side (articular_direction, e.g. 0 1 0 for "
                    "tibial cartilage in the tibial frame) or a bone surface"
                )
            articular_direction = centres.T @ areas / areas.sum() - bone.mesh.centroid
        proj = fit_plane(centres, areas, np.asarray(articular_direction, float))
    elif projection == "cylinder":
        if axis is None:
            raise StlError(f"{src}: the cylinder projection needs the flexion axis (point, direction)")
        proj = cylinder_about(axis[0], axis[1], centres, areas)
    else:
        raise StlError(f"projection must be 'plane' or 'cylinder', got {projection!r}")

    tri = _steep_removed(proj.to_uvw(m.triangles.reshape(-1, 3)).reshape(-1, 3, 3))
    h = pixel or min(0.125, element_size / 8)
    box = (tri[..., :2].reshape(-1, 2).min(0), tri[..., :2].reshape(-1, 2).max(0))
    ra = rasterise(tri, box, h)
    if bone is not None:
        btri = _steep_removed(proj.to_uvw(bone.mesh.triangles.reshape(-1, 3)).reshape(-1, 3, 3))
        rb = rasterise(btri, box, h)
        top = np.maximum(ra.fmax, ra.bmax)
        bot = np.where(rb.fmax <= top, rb.fmax, -np.inf)  # bone surface facing the cartilage
        valid = np.isfinite(top) & np.isfinite(bot)
    elif thickness is not None and not surface.closed:
        top = np.maximum(ra.fmax, ra.bmax)
        bot = top - float(thickness)
        valid = np.isfinite(top)
    else:
        top, bot = ra.fmax, ra.bmin
        valid = np.isfinite(top) & np.isfinite(bot)
        multi = (ra.nf > 1) | (ra.nb > 1) | ((ra.nf > 0) != (ra.nb > 0))
        if multi.sum() > 0.01 * valid.sum():
            i, j = np.argwhere(multi)[0]
            p = proj.to_xyz(np.array([ra.u0 + i * h, ra.v0 + j * h, 0.0]))
            raise StlError(
                f"{src}: {int(multi.sum())} of {int(valid.sum())} projection pixels cross the "
                f"surface more than twice (e.g. near {p.round(1).tolist()} mm): the surface "
                f"folds over the fitted {projection} or self-intersects; clean the "
                "segmentation or split the part"
            )
    with np.errstate(invalid="ignore"):
        t = np.where(valid, top - bot, 0.0)
    mask = ndimage.binary_opening(t >= t_min, iterations=1)
    lab, nlab = ndimage.label(mask)
    if nlab == 0:
        raise StlError(
            f"{src}: nowhere is the part at least t_min = {t_min} mm thick; check the units and "
            "the bone side"
        )
    vols = ndimage.sum(t, lab, index=np.arange(1, nlab + 1))
    keep = int(np.argmax(vols))
    if vols.sum() - vols[keep] > 0.02 * vols.sum():
        raise StlError(
            f"{src}: the surface has {nlab} separate pieces over the fitted {projection} "
            f"(the largest holds {100 * vols[keep] / vols.sum():.0f} % of the volume); mesh "
            "each piece as its own part (split = [...] in the STL spec)"
        )
    mask = lab == (1 + keep)
    filled = ndimage.binary_fill_holes(mask)
    hole_area = float((filled & ~mask).sum()) * h * h
    if hole_area > max(4.0, 0.02 * filled.sum() * h * h):
        raise StlError(
            f"{src}: zero-thickness region(s) of {hole_area:.1f} mm^2 inside the footprint "
            f"(thickness below t_min = {t_min} mm): the articular and bone sides touch; "
            "repair the segmentation there"
        )
    ij = np.argwhere(mask)
    centre = np.array([ra.u0, ra.v0]) + h * ij.mean(axis=0)
    ci, cj = np.round((centre - [ra.u0, ra.v0]) / h).astype(int)
    if filled[ci, cj]:
        radius = np.sqrt(filled.sum() * h * h / np.pi)
        n_ring = max(1, int(round(0.5 * radius / element_size)))
        n_core = max(2, int(round(radius / element_size)))
        uv, quads = disk_footprint(filled, ra, centre, n_core, n_ring)
        kind, phi = "disk", None
    else:
        uv, quads, phi = strip_footprint(filled, ra, circle_centre(filled, ra), element_size)
        kind = "strip"
    _check_cover(uv, quads, float(filled.sum()) * h * h, kind, src, name, projection, min_coverage)
    inside = valid & filled  # only footprint pixels feed the interpolation
    ttop = _sample(top, inside, ra, uv)
    tbot = _sample(bot, inside, ra, uv)
    tbot = np.minimum(tbot, ttop - t_min)  # keep every column at least t_min thick
    top_xyz = proj.to_xyz(np.column_stack([uv, ttop]))
    bot_xyz = proj.to_xyz(np.column_stack([uv, tbot]))
    part = cast_layers(top_xyz, bot_xyz, quads, layers, name=name)
    art, bon = surface_names(name)
    mesh = Mesh(
        part.nodes, part.elements,
        node_sets={art: part.articular_nodes, bon: part.bone_nodes,
                   name: np.arange(len(part.nodes))},
        element_sets={name: np.arange(len(part.elements))},
        surfaces={art: part.articular_faces, bon: part.bone_faces},
        node_fields={"depth": part.depth, "normal": part.normal},
    )
    if phi is not None:  # menisci: circumferential = tangent of the strip's angle
        tang = proj.to_xyz(np.column_stack([-np.sin(phi), np.cos(phi), np.zeros_like(phi)]))
        tang = tang - proj.to_xyz(np.zeros(3))
        # the hoop itself, in the fitted plane, as the parametric builder's: projected onto
        # the articular tangent plane it turned up to 60 deg out of the plane where that
        # surface faces along the hoop (horn ends, the steep inner edge)
        mesh.node_fields["circumferential"] = tang[part.column] / np.linalg.norm(
            tang[part.column], axis=1, keepdims=True)
        mesh.node_fields["split_line"] = tangent_field(part.normal, tang[part.column], name)
    else:
        mesh.node_fields["split_line"] = tangent_field(part.normal, split_line, name)
    try:
        q = check_quality(mesh, max_aspect=max_aspect, source=f"{src} ({name})")
    except MeshError as exc:
        raise StlError(str(exc)) from exc
    from msfe.fe.mesh import element_jacobians

    vol = float(element_jacobians(mesh.nodes, mesh.elements)[:, :8].sum())
    raster_vol = float(np.sum(t[filled & valid].clip(min=0.0)) * h * h)
    if vol < min_coverage * raster_vol:
        raise _unsupported(src, name, kind, projection,
                           f"holds only {100 * vol / raster_vol:.0f} % of the part's volume")
    col_t = np.linalg.norm(top_xyz - bot_xyz, axis=1)
    return StlPart(
        name=name, mesh=mesh, projection=proj,
        thickness={"min": float(col_t.min()), "mean": float(col_t.mean()), "max": float(col_t.max())},
        volume=vol, reference_volume=float(m.volume) if surface.closed and bone is None else None,
        footprint=kind, raster_volume=raster_vol, repairs=list(surface.repairs), quality=q,
    )


# ---------------------------------------------------------------- several parts


def split_components(surface: Surface, names, axis, min_fraction=0.05) -> dict[str, Surface]:
    """Split a surface holding several parts (e.g. both tibial plateaus) into connected
    components, named in order of their centroid along axis."""
    comps = [c for c in surface.mesh.split(only_watertight=False)
             if len(c.faces) >= min_fraction * len(surface.mesh.faces)]
    if len(comps) != len(names):
        raise StlError(
            f"{surface.path}: {len(comps)} connected part(s) found, but split names "
            f"{list(names)} need {len(names)}; fix the split list or the segmentation"
        )
    a = np.asarray(axis, float)
    comps.sort(key=lambda c: float(c.centroid @ a))
    return {n: Surface(c, surface.path, surface.scale, list(surface.repairs))
            for n, c in zip(names, comps, strict=True)}


def combine(parts: dict[str, Mesh]) -> Mesh:
    """One Mesh from several part meshes: sets, surfaces and fields carried with offsets;
    a field missing in a part is zero there."""
    names = list(parts)
    fields = sorted({k for m in parts.values() for k in m.node_fields})
    nodes, elems, nsets, esets, surfs = [], [], {}, {}, {}
    noff = eoff = 0
    cols = {k: [] for k in fields}
    for n in names:
        m = parts[n]
        nodes.append(m.nodes)
        elems.append(m.elements + noff)
        for k, v in m.node_sets.items():
            nsets[k] = v + noff
        for k, v in m.element_sets.items():
            esets[k] = v + eoff
        for k, v in m.surfaces.items():
            surfs[k] = v + np.array([eoff, 0])
        for k in fields:
            width = next(mm.node_fields[k] for mm in parts.values() if k in mm.node_fields)
            shape = (m.n_nodes,) + width.shape[1:]
            cols[k].append(m.node_fields.get(k, np.zeros(shape)))
        noff += m.n_nodes
        eoff += m.n_elements
    return Mesh(np.vstack(nodes), np.vstack(elems), nsets, esets, surfs,
                {k: np.concatenate(v) for k, v in cols.items()})


_PART_KEYS = {"surface", "bone", "thickness", "articular_direction", "projection", "axis_point",
              "axis_direction", "split", "split_axis", "element_size", "layers", "t_min",
              "split_line"}


def read_spec(path) -> dict:
    """The TOML of an STL spec, or StlError naming the file."""
    import tomllib

    path = Path(path)
    if not path.exists():
        raise StlError(f"{path}: no such STL spec file")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise StlError(f"{path}: not valid TOML ({exc})") from exc


@dataclass
class StlModel:
    mesh: Mesh  # all parts, in the tibial FEA frame when the spec gives [frames]
    parts: dict[str, StlPart]  # each part in the surfaces' frame (mm)
    frame: tuple[np.ndarray, np.ndarray] | None  # FEA origin and axes in the surfaces' frame


def build_from_spec(path) -> StlModel:
    """Mesh every part listed in an STL spec TOML (see fe_models/knee_healthy_smith2019/stl.toml).

    Paths in the spec are relative to its folder. An optional [frames] table
    (medial_epicondyle, lateral_epicondyle, hip_centre in mm in the surfaces' frame) moves
    the combined mesh into the tibial FEA frame (DESIGN.md section 4) and gives the default
    cylinder axis (through the epicondyles) for femoral parts.
    """
    path = Path(path)
    spec = read_spec(path)
    if "stl" not in spec or "parts" not in spec["stl"] or not spec["stl"]["parts"]:
        raise StlError(f"{path}: needs a [stl] table with [stl.parts.<name>] entries")
    g = spec["stl"]
    root = path.parent
    frame = None
    if "frames" in spec:
        from msfe.knee.geometry import fea_frame

        fr = spec["frames"]
        keys = ("medial_epicondyle", "lateral_epicondyle", "hip_centre")
        missing = [k for k in keys if k not in fr]
        if missing:
            raise StlError(f"{path}: [frames] missing {missing} (3-vectors in mm)")
        try:
            frame = fea_frame(*(np.asarray(fr[k], float).reshape(3) for k in keys))
        except ValueError as exc:
            raise StlError(f"{path}: [frames] {exc}") from exc
    out: dict[str, StlPart] = {}
    for name, p in g["parts"].items():
        bad = sorted(set(p) - _PART_KEYS)
        if bad:
            raise StlError(f"{path}: [stl.parts.{name}] unknown key(s) {bad}; allowed {sorted(_PART_KEYS)}")
        if "surface" not in p:
            raise StlError(f"{path}: [stl.parts.{name}] needs surface = \"file.stl\"")
        units = g.get("units", "auto")
        surf = load_surface(root / p["surface"], units)
        bone = load_surface(root / p["bone"], units) if "bone" in p else None
        kw = dict(
            bone=bone, thickness=p.get("thickness"),
            articular_direction=p.get("articular_direction", g.get("articular_direction")),
            projection=p.get("projection", "plane"),
            element_size=float(p.get("element_size", g.get("element_size", 1.0))),
            layers=int(p.get("layers", g.get("layers", 4))),
            t_min=float(p.get("t_min", g.get("t_min", 0.5))),
            split_line=p.get("split_line", g.get("split_line", (0.0, 0.0, 1.0))),
        )
        if kw["projection"] == "cylinder":
            if "axis_point" in p and "axis_direction" in p:
                kw["axis"] = (p["axis_point"], p["axis_direction"])
            elif frame is not None:
                kw["axis"] = (frame[0], frame[1][:, 0])  # the epicondylar axis
            else:
                raise StlError(
                    f"{path}: [stl.parts.{name}] projection = \"cylinder\" needs axis_point and "
                    "axis_direction, or a [frames] table with the epicondyles"
                )
        pieces = (
            split_components(surf, p["split"], p.get("split_axis", (1.0, 0.0, 0.0)))
            if "split" in p else {name: surf}
        )
        for pname, s in pieces.items():
            out[pname] = mesh_part(pname, s, **kw)
    mesh = combine({n: sp.mesh for n, sp in out.items()})
    if frame is not None:
        o, R = frame
        mesh.nodes = (mesh.nodes - o) @ R  # components along the FEA axes
        for k, v in mesh.node_fields.items():
            if v.ndim == 2 and v.shape[1] == 3:
                mesh.node_fields[k] = v @ R
    return StlModel(mesh, out, frame)
