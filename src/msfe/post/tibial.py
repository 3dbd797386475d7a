"""Tibial metrics over stance from a results file (the quantities of the paper's Table 2).

Per increment and tibial compartment (medial, lateral):
- peak and mean contact pressure over the tibial articular nodes (mean weighted by the
  tributary areas of the nodes with p > 0.01 MPa), contact area (tributary area of those
  nodes), over the contact pairs in which the tibial surface is the slave (results
  /interactions/<pair>/pressure, one value per node in np.unique(face nodes) order) and,
  for a pair it is the master of, its slave's nodes (the same contact from the other
  side); the pressure map of such a pair is the master's nodal pressure (/master_pressure);
- maximum principal stress and strain in the tibial cartilage (Gauss points; Cauchy stress
  of the solid minus p, Green-Lagrange strain), fluid pressure at the tibial surface;
- the largest primary-fibril log strain at the tibial surface: ln sqrt(1 + 2 a.E.a) of each
  primary fibril's reference direction a (the FRPVE material's own directions, rebuilt from
  the node fields and block parameters the results file keeps) and the Green-Lagrange
  strain E at the 4 Gauss points of each articular-surface face's element next to that
  face; NaN for a block without fibrils (or a results file without those data);
- the summed reaction force (y, compressive positive) under the plateau's bone nodes;
- cartilage deformation: the largest compression of the surface along its normal,
  relative to the resting thickness, in % (displacement of articular nodes relative to
  the fixed bone, projected on the initial normal).
"""

from __future__ import annotations

from dataclasses import dataclass

import h5py
import numba as nb
import numpy as np

from msfe.fe.materials import frpve

CONTACT_THRESHOLD = 0.01  # MPa, as in the paper


@dataclass
class Compartment:
    name: str  # "medial" / "lateral"
    block: str  # element block of the tibial cartilage
    surface: str  # tibial articular surface
    bone_nodes: str  # node set fixed to the tibia
    pairs: list[str]  # contact pairs with `surface` as slave
    thickness: float  # resting thickness (mm), for deformation in %
    master_pairs: tuple[str, ...] = ()  # contact pairs with `surface` as master


def principal(voigt: np.ndarray) -> np.ndarray:
    """Eigenvalues (..., 3), ascending, of symmetric tensors in Voigt order xx,yy,zz,xy,yz,xz."""
    v = np.asarray(voigt, dtype=float)
    T = np.empty(v.shape[:-1] + (3, 3))
    T[..., 0, 0], T[..., 1, 1], T[..., 2, 2] = v[..., 0], v[..., 1], v[..., 2]
    T[..., 0, 1] = T[..., 1, 0] = v[..., 3]
    T[..., 1, 2] = T[..., 2, 1] = v[..., 4]
    T[..., 0, 2] = T[..., 2, 0] = v[..., 5]
    return np.linalg.eigvalsh(T)


def node_areas(nodes: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(unique face nodes, tributary area of each) for bilinear faces (nf, 4)."""
    X = nodes[faces]
    a = 0.5 * np.linalg.norm(np.cross(X[:, 2] - X[:, 0], X[:, 3] - X[:, 1]), axis=1)
    ids, inv = np.unique(faces, return_inverse=True)
    return ids, np.bincount(inv.ravel(), np.repeat(a / 4, 4), minlength=len(ids))


def normals(nodes: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(unique face nodes, area-weighted unit outward normal at each)."""
    X = nodes[faces]
    n = 0.5 * np.cross(X[:, 2] - X[:, 0], X[:, 3] - X[:, 1])
    ids, inv = np.unique(faces, return_inverse=True)
    acc = np.zeros((len(ids), 3))
    np.add.at(acc, inv.ravel(), np.repeat(n, 4, axis=0))
    return ids, acc / np.linalg.norm(acc, axis=1, keepdims=True)


@nb.njit(cache=True)
def _primary_directions(params, aux):
    """(n, n_primary, 3) reference directions of the primary fibrils, built by the FRPVE
    material's own frame and direction functions from each point's aux vector."""
    npri = 2 if params[frpve.P_MODE] == frpve.MODE_CARTILAGE else 1
    out = np.zeros((aux.shape[0], npri, 3))
    for k in range(aux.shape[0]):
        fr = frpve.local_frame(params, aux[k])
        for i in range(npri):
            x0, x1, x2, _ = frpve.fibril_direction(params, fr, i)
            out[k, i, 0] = x0
            out[k, i, 1] = x1
            out[k, i, 2] = x2
    return out


def fibril_log_strain(E_voigt: np.ndarray, a: np.ndarray) -> np.ndarray:
    """ln sqrt(1 + 2 a.E.a): log strain of the fibril of reference direction a (unit) under
    the Green-Lagrange strain E (Voigt xx,yy,zz,xy,yz,xz, tensor shear components).
    E_voigt (..., 6), a (..., 3) broadcast against each other."""
    E = np.asarray(E_voigt, dtype=float)
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    aEa = (E[..., 0] * ax * ax + E[..., 1] * ay * ay + E[..., 2] * az * az
           + 2.0 * (E[..., 3] * ax * ay + E[..., 4] * ay * az + E[..., 5] * ax * az))
    return 0.5 * np.log1p(2.0 * aEa)


def surface_primary_fibril_strain(f: h5py.File, block: str, surface: str) -> np.ndarray:
    """(n,) largest primary-fibril log strain over the Gauss points next to `surface` in
    `block`, per increment; NaN when the block has no fibrils."""
    from msfe.fe import hex8
    from msfe.fe.system import gauss_aux

    n = f["time"].shape[0]
    g = f[f"blocks/{block}"]
    if g.attrs.get("material") not in ("frpve", "frpve_meniscus") or "mesh/node_fields" not in f:
        return np.full(n, np.nan)
    elements = f["mesh/elements"][()]
    s = f[f"mesh/surfaces/{surface}"][()]
    local = np.full(len(elements), -1)
    local[g["elements"][()]] = np.arange(len(g["elements"]))
    s = s[local[s[:, 0]] >= 0]
    if not len(s):
        raise KeyError(f"{f.filename}: no face of surface {surface!r} belongs to block {block!r}")
    # Gauss point q sits next to node q (hex8.GAUSS = XI / sqrt 3): a face's Gauss points
    # are the indices of its nodes
    gps = hex8.FACES[s[:, 1]]
    fields = {k: v[()] for k, v in f["mesh/node_fields"].items()}
    mesh = _FieldMesh(len(f["mesh/nodes"]), fields)
    aux = gauss_aux(mesh, elements[s[:, 0]])[np.arange(len(s))[:, None], gps]  # (nf, 4, NAUX)
    a = _primary_directions(np.asarray(g.attrs["params"], dtype=float),
                            aux.reshape(-1, aux.shape[-1]))
    a = a.reshape(len(s), 4, -1, 3)
    strain = g["strain"][()][:, local[s[:, 0]][:, None], gps]  # (n, nf, 4, 6)
    eps = fibril_log_strain(strain[:, :, :, None, :], a[None])
    return eps.reshape(n, -1).max(axis=1) if n else np.zeros(0)


@dataclass
class _FieldMesh:  # what gauss_aux reads of a mesh
    n_nodes: int
    node_fields: dict


def _surface_faces(f: h5py.File, elements: np.ndarray, name: str) -> np.ndarray:
    """(nf, 4) node ids of the faces of the named surface of a results file."""
    from msfe.fe import hex8

    s = f[f"mesh/surfaces/{name}"][()]
    return elements[s[:, 0][:, None], hex8.FACES[s[:, 1]]]


def tibial_metrics(results_path, compartments: list[Compartment]) -> dict:
    """Metric time series {compartment: {metric: (n,) array}} plus "time"."""
    out = {}
    with h5py.File(results_path, "r") as f:
        nodes = f["mesh/nodes"][()]
        elements = f["mesh/elements"][()]
        out["time"] = f["time"][()]
        n = len(out["time"])
        for c in compartments:
            faces = _surface_faces(f, elements, c.surface)
            ids, area = node_areas(nodes, faces)
            _, nrm = normals(nodes, faces)
            # contact pressure at the surface's nodes: the largest over the pairs it is the
            # slave of; the metrics of a pair it is the master of are those of its slave's
            # nodes (the same contact seen from the other side: the master's nodal
            # pressure, C23, spreads a slave's edge over a whole master facet, so its
            # p > 0.01 MPa area grows with the master's facet size), its map the master's
            p = np.zeros((n, len(ids)))
            for pair in c.pairs:
                g = f.get(f"interactions/{pair}/pressure")
                if g is None:
                    raise KeyError(f"{results_path}: no contact output for pair {pair!r}")
                p = np.maximum(p, g[()])
            on = p > CONTACT_THRESHOLD
            peak, force, onarea = p.max(axis=1), (p * on * area).sum(axis=1), (on * area).sum(axis=1)
            field = p.copy()
            for pair in c.master_pairs:
                g, gm = f.get(f"interactions/{pair}/pressure"), f.get(f"interactions/{pair}/master_pressure")
                slave = f[f"interactions/{pair}"].attrs.get("slave") if g is not None else None
                if gm is None or slave is None:
                    raise KeyError(f"{results_path}: pair {pair!r} has no master_pressure or no "
                                   "recorded slave surface (written before msfe recorded them): "
                                   "rerun the trial")
                _, a_s = node_areas(nodes, _surface_faces(f, elements, slave))
                ps = g[()]
                on_s = ps > CONTACT_THRESHOLD
                peak = np.maximum(peak, ps.max(axis=1))
                force = force + (ps * on_s * a_s).sum(axis=1)
                onarea = onarea + (on_s * a_s).sum(axis=1)
                field = np.maximum(field, gm[()])
            m = {
                "peak_pressure": peak,
                # area-weighted: the contact force over the contact area
                "mean_pressure": np.where(onarea > 0, force / np.maximum(onarea, 1e-300), 0.0),
                "contact_area": onarea,
            }
            blk = f[f"blocks/{c.block}"]
            sig = blk["stress"][()].astype(float)
            sig[..., :3] -= blk["p"][()][..., None]
            m["max_principal_stress"] = principal(sig).max(axis=(1, 2, 3))
            m["max_principal_strain"] = principal(blk["strain"][()].astype(float)).max(axis=(1, 2, 3))
            m["max_fibril_strain"] = surface_primary_fibril_strain(f, c.block, c.surface)
            m["surface_fluid_pressure"] = f["p"][:, ids].max(axis=1)
            bone = f[f"mesh/node_sets/{c.bone_nodes}"][()]
            m["reaction_y"] = f["reaction"][:, bone, 1].sum(axis=1)  # support pushes +y
            u = f["u"][:, ids, :]
            compress = -(u * nrm[None]).sum(axis=2)  # towards the bone: positive
            m["deformation_pct"] = 100.0 * compress.max(axis=1) / c.thickness
            m["pressure_nodes"] = ids
            m["pressure_field"] = field
            out[c.name] = m
    return out


def at_peaks(metrics: dict, times_of_peaks: dict[str, float], key="peak_pressure") -> dict:
    """The metric of each compartment at the increments closest to the given times."""
    t = metrics["time"]
    res = {}
    for comp, m in metrics.items():
        if comp == "time":
            continue
        res[comp] = {pk: float(m[key][int(np.argmin(np.abs(t - tp)))]) for pk, tp in times_of_peaks.items()}
    return res
