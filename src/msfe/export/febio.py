"""FEBio 4 (.feb, febio_spec 4.0) writer for an msfe Model.

Mapping (docs/theory.md part H): hex8 in the same node order; element-face surfaces as
quad4 facets in msfe's outward order; neo-Hookean -> "neo-Hookean" (the same energy);
linear_elastic -> "isotropic elastic" (FEBio's is St Venant-Kirchhoff: equal at small
strain); blocks with permeability -> "biphasic" with that solid and "perm-const-iso" or
"perm-Holmes-Mow" (M = 0, alpha = msfe's M, phi0 = 0 gives exactly k0 J^M); FRPVE ->
biphasic neo-Hookean matrix (fibrils omitted, listed as approximated); Wilson's
composition-based matrix (matrix = "wilson2006") as the neo-Hookean of its small-strain
moduli (one solid fraction per block: n_f_slope = 0, else refused), its parameters in a
comment before the material.

Reference points become rigid bodies: a rigid material whose one element is a 1 mm
cube centred at the reference point, with center_of_mass set there, and its tie sets
(and attachment points) joined to it by a "rigid" boundary condition. FEBio applies
rigid_force at and rigid_moment about the body's centre of mass; msfe's loads act at /
about the reference point, so moments are re-referenced, M_c = M_r + (r_r - r_c) x F
(rereference_moment), which is the identity here because the centre of mass is put at
the reference point; the file says so.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from msfe.export.abaqus import frpve_matrix, wilson_small_strain
from msfe.export.deck import (
    ExportError,
    ExportReport,
    Names,
    amplitudes_of,
    check_known_features,
    num,
    point_load_node,
)
from msfe.fe import hex8
from msfe.fe.model import Amplitude, Model

RIGID_FORCE_DOF = {"ux": "Rx", "uy": "Ry", "uz": "Rz"}
RIGID_MOMENT_DOF = {"rx": "Ru", "ry": "Rv", "rz": "Rw"}
CUBE = 0.5  # mm, half edge of the rigid body's carrier element


def rereference_moment(F, M_ref, r_ref, r_c):
    """Moment about r_c equivalent to force F at r_ref plus moment M_ref (arrays (..., 3))."""
    return np.asarray(M_ref) + np.cross(np.asarray(r_ref) - np.asarray(r_c), np.asarray(F))


def _sub(parent, tag, text=None, **attrib):
    e = ET.SubElement(parent, tag, {k: str(v) for k, v in attrib.items()})
    if text is not None:
        e.text = str(text)
    return e


def _vec(v) -> str:
    return ",".join(num(x) for x in v)


class _Feb:
    def __init__(self, model: Model, path: Path):
        self.m = model
        self.rep = ExportReport("febio", path)
        self.names = Names()
        self.root = ET.Element("febio_spec", version="4.0")
        self.lc: dict[int, int] = {}
        self.step_lc: int | None = None
        self.next_node = model.mesh.n_nodes + 1
        self.next_elem = model.mesh.n_elements + 1
        self.extra_nodes: list[tuple[int, np.ndarray]] = []
        self.rigid_sets: dict[str, list[int]] = {}
        self.poro = any(b.permeability is not None for b in model.blocks)

    def node(self, key, xyz) -> int:
        nid = self.next_node
        self.next_node += 1
        self.extra_nodes.append((nid, np.asarray(xyz, float)))
        self.rep.node_ids[key] = nid
        return nid

    def curve(self, a: Amplitude | None) -> str:
        if a is None:
            if self.step_lc is None:
                self.step_lc = len(self.lc) + 1
                self.lc[-1] = self.step_lc
            return str(self.step_lc)
        return str(self.lc[id(a)])

    def nodeset(self, ref, what: str) -> str:
        if isinstance(ref, str):
            self.m.nodes_of(ref, what)
            return self.names("set", ref)
        ids = self.m.nodes_of(ref, what)
        name = self.names("set", f"{what}_nodes")
        self.new_sets[name] = ids + 1
        return name


def _materials(f: _Feb, mats):
    for k, b in enumerate(f.m.blocks):
        name = f.names("material", f"MAT_{b.name}")
        p = b.params
        note = None
        if b.material in ("frpve", "frpve_meniscus"):
            form, p = frpve_matrix(b)
            if form == "wilson2006":
                E, nu, what = wilson_small_strain(b, p, target="FEBio")
                solid = "neo-Hookean"
                keys = ("G_m", "rho_c", "n_f_surface", "n_f_slope")
                note = (f" block {b.name}: FRPVE, matrix = wilson2006 ("
                        + ", ".join(f"{k} = {num(float(p[k]))}" for k in keys)
                        + f"), written as the neo-Hookean equivalent of its {what} ")
                f.rep.approx(f"block {b.name!r}: FRPVE written as the neo-Hookean equivalent of "
                             f"its {what}; the fibril network has no built-in FEBio equivalent "
                             "in this writer")
            else:
                solid, E, nu = "neo-Hookean", p["E_m"], p["nu_m"]
                note = f" block {b.name}: FRPVE, matrix = neo_hookean (E_m, nu_m), fibrils omitted "
                f.rep.approx(f"block {b.name!r}: FRPVE written as its neo-Hookean matrix (E_m, "
                             "nu_m); the fibril network has no built-in FEBio equivalent in this "
                             "writer")
        elif b.material == "neo_hookean":
            solid, E, nu = "neo-Hookean", p["E"], p["nu"]
        elif b.material == "linear_elastic":
            solid, E, nu = "isotropic elastic", p["E"], p["nu"]
            f.rep.approx(f"block {b.name!r}: linear_elastic -> FEBio 'isotropic elastic' (St Venant-"
                         "Kirchhoff): the same at small strain")
        else:
            raise ExportError(f"block {b.name!r}: material {b.material!r} has no FEBio mapping")
        if note is not None:
            mats.append(ET.Comment(note))
        if b.permeability is None:
            m = _sub(mats, "material", id=k + 1, name=name, type=solid)
            _sub(m, "density", "1.")
            _sub(m, "E", num(E))
            _sub(m, "v", num(nu))
            continue
        m = _sub(mats, "material", id=k + 1, name=name, type="biphasic")
        _sub(m, "phi0", "0.")
        _sub(m, "fluid_density", "1.")
        s = _sub(m, "solid", type=solid)
        _sub(s, "density", "1.")
        _sub(s, "E", num(E))
        _sub(s, "v", num(nu))
        law = b.permeability.get("law", "constant")
        if law == "constant":
            pm = _sub(m, "permeability", type="perm-const-iso")
            _sub(pm, "perm", num(b.permeability["k0"]))
        elif law == "strain_dependent":
            pm = _sub(m, "permeability", type="perm-Holmes-Mow")
            _sub(pm, "perm", num(b.permeability["k0"]))
            _sub(pm, "M", "0.")
            _sub(pm, "alpha", num(b.permeability["M"]))
        else:
            raise ExportError(f"block {b.name!r}: permeability law {law!r} has no FEBio mapping")


def _rigid_bodies(f: _Feb, mats, mesh_el, domains):
    """One rigid material + carrier cube per reference point."""
    n0 = len(f.m.blocks)
    for k, rp in enumerate(f.m.reference_points):
        name = f.names("material", f"RIGID_{rp.name}")
        c = np.asarray(rp.position, float)
        m = _sub(mats, "material", id=n0 + k + 1, name=name, type="rigid body")
        _sub(m, "density", "1.")
        _sub(m, "center_of_mass", _vec(c))
        ids = [f.node(f"rp:{rp.name}:cube{i}", c + CUBE * hex8.XI[i]) for i in range(8)]
        f.rep.node_ids[f"rp:{rp.name}"] = ids[0]
        part = f.names("part", f"RIGID_{rp.name}")
        el = _sub(mesh_el, "Elements", type="hex8", name=part)
        _sub(el, "elem", ",".join(map(str, ids)), id=f.next_elem)
        f.next_elem += 1
        _sub(domains, "SolidDomain", name=part, mat=name)
        tied = [f.m.nodes_of(t, f"reference point {rp.name!r} tie") + 1 for t in rp.tie]
        for p, xyz in rp.points.items():
            tied.append(np.array([f.node(f"rp:{rp.name}:{p}", xyz)]))
        f.rigid_sets[rp.name] = sorted(set(np.concatenate(tied).tolist())) if tied else []


def _rigid_controls(f: _Feb, rigid, boundary):
    for rp in f.m.reference_points:
        rb = f.names("material", f"RIGID_{rp.name}")
        if f.rigid_sets[rp.name]:
            _sub(boundary, "bc", name=f"tie_{rp.name}", type="rigid",
                 node_set=f.names("set", f"RP_{rp.name}_TIED")).append(_el("rb", rb))
        loads = {ld.dof: ld for ld in rp.loads}
        # the carrier's centre of mass is the reference point, so msfe's moments about it
        # need no re-referencing (rereference_moment with r_c = r_ref is the identity)
        for dof, ld in loads.items():
            if ld.value == 0.0:
                continue
            if dof in RIGID_FORCE_DOF:
                r = _sub(rigid, "rigid_load", type="rigid_force")
                _sub(r, "rb", rb)
                _sub(r, "dof", RIGID_FORCE_DOF[dof])
                _sub(r, "value", num(ld.value), lc=f.curve(ld.amplitude))
                _sub(r, "load_type", "0")
            else:
                r = _sub(rigid, "rigid_load", type="rigid_moment")
                _sub(r, "rb", rb)
                _sub(r, "dof", RIGID_MOMENT_DOF[dof])
                _sub(r, "value", num(ld.value), lc=f.curve(ld.amplitude))
        for pr in rp.prescribed:
            if pr.dof in RIGID_FORCE_DOF:
                r = _sub(rigid, "rigid_bc", type="rigid_displacement")
                _sub(r, "rb", rb)
                _sub(r, "dof", {"ux": "x", "uy": "y", "uz": "z"}[pr.dof])
            else:
                r = _sub(rigid, "rigid_bc", type="rigid_rotation")
                _sub(r, "rb", rb)
                _sub(r, "dof", RIGID_MOMENT_DOF[pr.dof])
            _sub(r, "value", num(pr.value), lc=f.curve(pr.amplitude))
            _sub(r, "relative", "0")
        if rp.loads or rp.prescribed:
            rigid.insert(0, ET.Comment(
                f" rigid body {rb}: centre of mass = msfe reference point {rp.name} at "
                f"({_vec(rp.position)}) mm; FEBio applies rigid forces at and moments about the "
                "centre of mass, so msfe's moments about the reference point are re-referenced "
                "M_c = M_r + (r_r - r_c) x F, which is M_r here "))


def _el(tag, text):
    e = ET.Element(tag)
    e.text = str(text)
    return e


def _springs(f: _Feb, inter, mesh_el, discrete, mats_discrete, boundary):
    from msfe.fe.springs import Fixed, Node, RPPoint

    for i, s in enumerate(inter.springs):
        ends = []
        for end, e in (("a", s.a), ("b", s.b)):
            where = f"springs {inter.name!r} spring {s.name or i!r} end {end}"
            if isinstance(e, Node):
                ids = f.m.nodes_of(e.node, where) if isinstance(e.node, str) else np.array([e.node])
                if len(ids) != 1:
                    raise ExportError(f"{where}: node set {e.node!r} must hold exactly one node")
                ends.append((int(ids[0]) + 1, f.m.mesh.nodes[int(ids[0])]))
            elif isinstance(e, RPPoint):
                key = f"rp:{e.rp}:{e.point}"
                if key not in f.rep.node_ids:
                    raise ExportError(f"{where}: reference point {e.rp!r} has no point {e.point!r}")
                ends.append((f.rep.node_ids[key], dict(f.extra_nodes)[f.rep.node_ids[key]]))
            elif isinstance(e, Fixed):
                nid = f.node(f"spring:{inter.name}:{s.name or i}:{end}", e.xyz)
                f.fixed_nodes.append(nid)
                ends.append((nid, np.asarray(e.xyz, float)))
            else:
                raise ExportError(f"{where}: unknown spring end {e!r}")
        L = float(np.linalg.norm(ends[1][1] - ends[0][1]))
        dset = f.names("discrete", f"SPR_{inter.name}_{s.name or i}")
        ds = _sub(mesh_el, "DiscreteSet", name=dset)
        _sub(ds, "delem", f"{ends[0][0]},{ends[1][0]}")
        mid = len(mats_discrete) + 1
        if s.prestrain == 0.0 and not s.tension_only:
            dm = _sub(discrete, "discrete_material", id=mid, name=dset, type="linear spring")
            _sub(dm, "E", num(s.k))
        else:
            from msfe.export.abaqus import spring_table

            tab = spring_table(s.k, L, s.prestrain, s.tension_only, s.smooth, 1.0)
            dm = _sub(discrete, "discrete_material", id=mid, name=dset, type="nonlinear spring")
            _sub(dm, "scale", "1.")
            _sub(dm, "measure", "elongation")
            fo = _sub(dm, "force", type="point")
            _sub(fo, "interpolate", "linear")
            _sub(fo, "extend", "constant")
            pts = _sub(fo, "points")
            for force, dl in tab:
                _sub(pts, "pt", f"{num(dl)},{num(force)}")
            f.rep.approx(f"springs {inter.name!r}: prestrain / tension-only as a nonlinear force-"
                         "elongation curve (elongation from the initial length)")
        mats_discrete.append(dset)
        _sub(discrete, "discrete", dmat=mid, discrete_set=dset)


def _contact(f: _Feb, c, mesh_el, contact):
    from msfe.fe.contact import RigidPlane

    if isinstance(c.master, RigidPlane):
        raise ExportError(f"contact {c.name!r}: master is an analytic RigidPlane; FEBio needs a "
                          "meshed surface: mesh the flat as a (rigid or stiff) block")
    pair = f.names("pair", c.name)
    sp = _sub(mesh_el, "SurfacePair", name=pair)
    _sub(sp, "primary", f.names("surface", c.slave))
    _sub(sp, "secondary", f.names("surface", c.master))
    if c.tied:
        ct = _sub(contact, "contact", name=c.name, type="tied-elastic", surface_pair=pair)
        _sub(ct, "penalty", "1.")
        _sub(ct, "auto_penalty", "1")
        return
    poro = {b.name for b in f.m.blocks if b.permeability is not None}
    owner = {}
    for b in f.m.blocks:
        for e in f.m.elements_of(b.elements, b.name):
            owner[int(e)] = b.name
    both = all(owner[int(f.m.mesh.surface(s)[0, 0])] in poro for s in (c.slave, c.master))
    ct = _sub(contact, "contact", name=c.name, type="sliding-biphasic" if both else "sliding-elastic",
              surface_pair=pair)
    for tag, val in (("laugon", "1" if c.augmented else "0"), ("tolerance", "0.2"),
                     ("penalty", num(c.penalty_value if c.penalty_value else c.penalty)),
                     ("auto_penalty", "0" if c.penalty_value else "1"), ("two_pass", "0"),
                     ("symmetric_stiffness", "0"), ("search_tol", "0.01")):
        _sub(ct, tag, val)
    if both:
        _sub(ct, "pressure_penalty", "1.")
        f.rep.approx(f"contact {c.name!r}: sliding-biphasic; msfe's contact surfaces are "
                     "impermeable, set the FEBio flow across the interface accordingly")


def write_feb(model: Model, path, source: str | None = None) -> ExportReport:
    """Write `model` as an FEBio 4 input file and its JSON sidecar (PATH.json, naming the
    `source` loads); returns the report (node ids, approximations)."""
    path = Path(path)
    check_known_features(model, "FEBio writer")
    f = _Feb(model, path)
    f.new_sets: dict[str, np.ndarray] = {}
    f.fixed_nodes: list[int] = []
    r = f.root
    r.append(ET.Comment(f" msfe export of model {model.name!r}: units mm, N, MPa, s (moments N mm); "
                        "global frame = msfe's (tibial FEA frame for knee models) "))
    _sub(r, "Module", type="biphasic" if f.poro else "solid")
    glob = _sub(r, "Globals")
    const = _sub(glob, "Constants")
    for k, v in (("T", "0"), ("R", "0"), ("Fc", "0")):
        _sub(const, k, v)
    mats = _sub(r, "Material")
    _materials(f, mats)
    mesh_el = _sub(r, "Mesh")
    domains = _sub(r, "MeshDomains")
    for a in amplitudes_of(model):
        f.lc[id(a)] = len(f.lc) + 1
    _rigid_bodies(f, mats, mesh_el, domains)
    # nodes (mesh, rigid carriers, attachment and fixed spring-end nodes added below)
    nodes_el = ET.Element("Nodes", name="nodes")
    mesh_el.insert(0, nodes_el)
    for k, b in enumerate(model.blocks):
        part = f.names("part", b.name)
        el = ET.Element("Elements", type="hex8", name=part)
        mesh_el.insert(1 + k, el)
        for e in model.elements_of(b.elements, f"block {b.name!r}"):
            _sub(el, "elem", ",".join(str(int(n) + 1) for n in model.mesh.elements[e]), id=int(e) + 1)
        domains.insert(k, ET.Element("SolidDomain", name=part,
                                     mat=f.names("material", f"MAT_{b.name}")))
    for name, ids in model.mesh.node_sets.items():
        if len(ids):
            _sub(mesh_el, "NodeSet", ",".join(str(int(i) + 1) for i in ids), name=f.names("set", name))
    for name, faces in model.mesh.surfaces.items():
        if not len(faces):
            continue
        s = _sub(mesh_el, "Surface", name=f.names("surface", name))
        fn = model.mesh.face_nodes(name) + 1
        for j, q in enumerate(fn):
            _sub(s, "quad4", ",".join(map(str, q)), id=j + 1)
    boundary = _sub(r, "Boundary")
    rigid = _sub(r, "Rigid")
    loads = _sub(r, "Loads")
    contact = _sub(r, "Contact")
    discrete = _sub(r, "Discrete")
    mats_discrete: list[str] = []
    from msfe.fe.contact import Contact
    from msfe.fe.springs import Springs

    for inter in model.interactions:
        if isinstance(inter, Springs):
            _springs(f, inter, mesh_el, discrete, mats_discrete, boundary)
        elif isinstance(inter, Contact):
            _contact(f, inter, mesh_el, contact)
        else:
            raise ExportError(f"interaction {getattr(inter, 'name', inter)!r} of type "
                              f"{type(inter).__name__} has no FEBio writer (known: Springs, Contact)")
    for rp in model.reference_points:
        if f.rigid_sets[rp.name]:
            f.new_sets[f.names("set", f"RP_{rp.name}_TIED")] = np.array(f.rigid_sets[rp.name])
    _rigid_controls(f, rigid, boundary)
    if f.fixed_nodes:
        f.new_sets[f.names("set", "SPRING_FIXED_ENDS")] = np.array(f.fixed_nodes)
        bc = _sub(boundary, "bc", name="spring_fixed_ends", type="zero displacement",
                  node_set=f.names("set", "SPRING_FIXED_ENDS"))
        for d in ("x_dof", "y_dof", "z_dof"):
            _sub(bc, d, "1")
    _boundary(f, boundary)
    _loads(f, loads)
    _point_loads(f, loads)
    for name, ids in f.new_sets.items():
        _sub(mesh_el, "NodeSet", ",".join(str(int(i)) for i in ids), name=name)
    X = model.mesh.nodes
    for i, x in enumerate(X):
        _sub(nodes_el, "node", _vec(x), id=i + 1)
    for nid, x in f.extra_nodes:
        _sub(nodes_el, "node", _vec(x), id=nid)
    _load_data(f, r)
    _steps(f, r)
    _output(f, r)
    if f.rep.approximations:
        r.insert(1, ET.Comment(" APPROXIMATIONS for FEBio: " + " | ".join(f.rep.approximations) + " "))
    ET.indent(r)
    path.parent.mkdir(parents=True, exist_ok=True)
    ET.ElementTree(r).write(path, encoding="ISO-8859-1", xml_declaration=True)
    f.rep.counts.update(nodes=f.next_node - 1, elements=f.next_elem - 1, load_curves=len(f.lc))
    from msfe.export.sidecar import write_sidecar

    write_sidecar(f.rep, source=source)
    return f.rep


def _boundary(f: _Feb, boundary):
    zero: dict[str, set] = {}
    for i, pr in enumerate(f.m.prescribed):
        if np.ndim(pr.value):
            raise ExportError(f"prescribed #{i} ({pr.dof}): per-node values are not written by the "
                              "FEBio writer; give one value per node set")
        ns = f.nodeset(pr.nodes, f"prescribed_{i}")
        if pr.value == 0.0 and pr.dof != "p":
            zero.setdefault(ns, set()).add(pr.dof)
            continue
        if pr.dof == "p":
            if pr.value == 0.0:
                _sub(boundary, "bc", name=f"p{i}", type="zero fluid pressure", node_set=ns)
                continue
            bc = _sub(boundary, "bc", name=f"p{i}", type="prescribed fluid pressure", node_set=ns)
        else:
            bc = _sub(boundary, "bc", name=f"u{i}", type="prescribed displacement", node_set=ns)
            _sub(bc, "dof", pr.dof[1])
        _sub(bc, "value", num(pr.value), lc=f.curve(pr.amplitude))
        _sub(bc, "relative", "0")
    for ns, dofs in zero.items():
        bc = _sub(boundary, "bc", name=f"fix_{ns}", type="zero displacement", node_set=ns)
        for d in ("x", "y", "z"):
            _sub(bc, f"{d}_dof", "1" if f"u{d}" in dofs else "0")


def _loads(f: _Feb, loads):
    m = f.m
    for i, nf in enumerate(m.nodal_forces):
        if np.ndim(nf.value):
            raise ExportError(f"nodal force #{i}: per-node values are not written by the FEBio "
                              "writer; give one value per node set")
        v = np.zeros(3)
        v["xyz".index(nf.dof[1])] = float(nf.value)
        el = _sub(loads, "nodal_load", name=f"force{i}", type="nodal_force",
                  node_set=f.nodeset(nf.nodes, f"force_{i}"))
        _sub(el, "value", _vec(v), lc=f.curve(nf.amplitude))
    for i, p in enumerate(m.pressures):
        m.mesh.surface(p.surface)
        el = _sub(loads, "surface_load", name=f"pressure{i}", type="pressure",
                  surface=f.names("surface", p.surface))
        _sub(el, "pressure", num(p.value), lc=f.curve(p.amplitude))
        _sub(el, "linear", "0" if p.follower else "1")
        _sub(el, "symmetric_stiffness", "1")
    for i, t in enumerate(m.tractions):
        m.mesh.surface(t.surface)
        el = _sub(loads, "surface_load", name=f"traction{i}", type="traction",
                  surface=f.names("surface", t.surface))
        _sub(el, "scale", "1.", lc=f.curve(t.amplitude))
        _sub(el, "traction", _vec(t.vector))


def _point_loads(f: _Feb, loads):
    """RPPointLoad: a nodal force on the attachment point's node, which is a node of the
    rigid body; FEBio carries the force of a rigid node to its body (force, and moment
    about the centre of mass with the current lever arm), as msfe does."""
    for rp in f.m.reference_points:
        for pl in rp.point_loads:
            node, k = point_load_node(f.rep, rp, pl)
            if pl.value == 0.0:
                continue
            name = f.names("set", f"RP_{rp.name}_{pl.point}")
            f.new_sets[name] = np.array([node])
            v = np.zeros(3)
            v[k] = float(pl.value)
            el = _sub(loads, "nodal_load", name=f"{rp.name}_{pl.point}_{pl.dof}",
                      type="nodal_force", node_set=name)
            _sub(el, "value", _vec(v), lc=f.curve(pl.amplitude))


def _load_data(f: _Feb, r):
    ld = _sub(r, "LoadData")
    amps = {id(a): a for a in amplitudes_of(f.m)}
    for key, lcid in sorted(f.lc.items(), key=lambda kv: kv[1]):
        if key == -1:
            t, v, name = np.array([0.0, f.m.steps[-1].t_end]), np.array([1.0, 1.0]), "msfe_step"
        else:
            a = amps[key]
            t, v, name = a.time, a.value, a.name
        c = _sub(ld, "load_controller", id=lcid, name=f.names("lc", name), type="loadcurve")
        _sub(c, "interpolate", "LINEAR")
        _sub(c, "extend", "CONSTANT")
        pts = _sub(c, "points")
        for ti, vi in zip(t, v, strict=True):
            _sub(pts, "pt", f"{num(min(ti, 1e12))},{num(vi)}")


def _steps(f: _Feb, r):
    if not f.m.steps:
        raise ExportError("the model has no steps: add msfe.fe.model.Step(s)")
    st = _sub(r, "Step")
    for k, (s, t0, t1) in enumerate(f.m.step_ranges()):
        step = _sub(st, "step", id=k + 1, name=s.name)
        c = _sub(step, "Control")
        _sub(c, "analysis", "TRANSIENT" if f.poro else "STATIC")
        dt = min(s.dt, t1 - t0)
        _sub(c, "time_steps", str(int(np.ceil((t1 - t0) / dt - 1e-9))))
        _sub(c, "step_size", num(dt))
        ts = _sub(c, "time_stepper", type="default")
        _sub(ts, "max_retries", "10")
        _sub(ts, "opt_iter", "10")
        _sub(ts, "dtmin", num(s.dt_min if s.dt_min is not None else dt * 1e-5))
        _sub(ts, "dtmax", num(s.dt_max if s.dt_max is not None else dt))
        sol = _sub(c, "solver", type="biphasic" if f.poro else "solid")
        _sub(sol, "symmetric_stiffness", "0" if f.poro else "1")


def _output(f: _Feb, r):
    out = _sub(r, "Output")
    pf = _sub(out, "plotfile", type="febio")
    vars_ = ["displacement", "stress", "Lagrange strain", "reaction forces"]
    if f.m.interactions:
        vars_ += ["contact pressure", "contact gap"]
    if f.poro:
        vars_ += ["effective fluid pressure", "fluid flux"]
    for v in vars_:
        _sub(pf, "var", type=v)
    if f.m.reference_points:
        lf = _sub(out, "logfile")
        for rp in f.m.reference_points:
            _sub(lf, "rigid_body_data", data="x;y;z;Fx;Fy;Fz;Mx;My;Mz",
                 name=f.names("material", f"RIGID_{rp.name}"))
