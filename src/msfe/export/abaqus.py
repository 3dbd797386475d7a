"""Abaqus .inp writer for any msfe Model, with a CalculiX flavour (`flavour="calculix"`).

A flat deck (no *PART / *ASSEMBLY): msfe node i is deck node i + 1, element e is e + 1;
reference points, rigid attachment points and fixed spring ends get the next node ids
(ExportReport.node_ids). Element faces 0..5 of msfe.fe.hex8.FACES are Abaqus S1..S6 (same
node sets per face: S1 1-2-3-4, S2 5-8-7-6, S3 1-5-6-2, S4 2-6-7-3, S5 3-7-8-4, S6 4-8-5-1).

Every msfe load or BC is defined once, in the first step, with an amplitude in total time
(msfe's convention, docs/theory.md part H); Abaqus and CalculiX carry them into the later
steps. A load without amplitude in msfe acts at full size from t = 0; it gets the
constant amplitude MSFE_STEP so neither code ramps it over the step.

Each model feature has one writer function below (_nodes, _elements, _sets, _surfaces,
_materials, _reference_points, _springs, _dashpots, _contact, _amplitudes, _boundary,
_loads, _steps). Interactions of an unknown class raise ExportError: nothing is dropped
silently.

Viscous stabilisation of a reference point (msfe.fe.stabilize.RPDamping) becomes DASHPOTA
elements on a cross of six nodes coupled to the RP (dashpot_cross, docs/theory.md part H,
"Export to external FE codes" section 3). CalculiX ignores dashpots in *STATIC, so its steps
in which a damped RP moves under load are *DYNAMIC, ALPHA=-0.3 with a small density. With
InpOptions.damping_as = "springs" the cross carries SPRINGA of stiffness c / stabilise_tau
instead and every step stays *STATIC (a spring to the start position, for static codes).

CalculiX's force criterion is set in msfe's terms for models that judge forces against
the load carried (SolverOptions.force_scale "load": _controls).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from msfe.export.deck import (
    ExportError,
    ExportReport,
    Names,
    amplitudes_of,
    check_known_features,
    dead_traction_forces,
    id_lines,
    num,
    p_wave_modulus,
    point_load_node,
)
from msfe.fe.model import Amplitude, Model, ModelError

U_DOF = {"ux": 1, "uy": 2, "uz": 3, "p": 8}
RP_DOF = {"ux": 1, "uy": 2, "uz": 3, "rx": 4, "ry": 5, "rz": 6}
FRPVE = ("frpve", "frpve_meniscus")
FIBRIL_CONSTANTS = ("E0", "E_eps", "eta", "D", "z_superficial", "z_deep", "rho_surface",
                    "rho_bone", "n_secondary")
# *USER MATERIAL constants per matrix form, then mode; wilson2006 ends with a matrix flag 1
FRPVE_CONSTANTS = ("E_m", "nu_m", *FIBRIL_CONSTANTS)
WILSON_CONSTANTS = ("G_m", "rho_c", "n_f_surface", "n_f_slope", *FIBRIL_CONSTANTS)
# the dashpots of a damped RP run from its cross nodes to fixed nodes this far away (mm), so
# their direction turns by < 1e-3 rad for millimetre motions
DASHPOT_REACH = 1000.0
# CalculiX's *DYNAMIC needs mass: water's density (t/mm^3) for every block, see _steps
CCX_DENSITY = 1e-9
# Hilber-Hughes-Taylor alpha of those steps: the strongest numerical damping of the high
# (inertial) modes, so that the dashpot-damped step behaves as msfe's quasi-static one
CCX_ALPHA = -0.3
# cross node axis a, dashpot direction b (a != b) of the six dashpot pairs
CROSS_PAIRS = ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))
AUX_SDV = ("depth", "normal_x", "normal_y", "normal_z", "split_x", "split_y", "split_z",
           "circ_x", "circ_y", "circ_z")


@dataclass
class InpOptions:
    """flavour: "abaqus" or "calculix". solid_element: element of blocks without
    permeability in the Abaqus flavour (C3D8 or C3D8H). ccx_state: what replaces a
    poroelastic / FRPVE block in CalculiX (no pore-pressure elements): "equilibrium"
    (drained: the solid matrix, E_m and nu_m for FRPVE) or "instantaneous" (undrained:
    the matrix shear modulus with nu = 0.49). contact_penalty: slope K (MPa/mm) of the
    LINEAR pressure-overclosure (always used by CalculiX; in Abaqus HARD contact unless
    given); None: the Contact's penalty_value, else its factor x M/h of the slave elements.
    spring_max_strain: nonlinear spring tables reach l = (1 + this) L_initial.
    void_ratio0: initial void ratio for the Abaqus permeability table (n_f = 0.8 -> 4).
    nlgeom: None decides from the model (finite-strain material, springs or RPs)."""

    flavour: str = "abaqus"
    solid_element: str = "C3D8"
    ccx_state: str = "equilibrium"
    contact_penalty: float | None = None
    spring_max_strain: float = 1.0
    void_ratio0: float = 4.0
    nlgeom: bool | None = None
    source: str | None = None  # the LoadHistory (or other source) named in the heading
    utol: float | None = None  # *SOILS UTOL (MPa); None: fixed increments of Step.dt
    contact_type: str = "surface"  # "surface": SURFACE TO SURFACE; "node": NODE TO SURFACE
    sigma_inf: float = 1e-4  # MPa, tension at large clearance (CalculiX NODE TO SURFACE LINEAR)
    # {rp name: {dof: value}}: reference-point DOFs held by displacement / rotation (ramped
    # over the first step) and released from the second step on (*BOUNDARY, OP=NEW): the
    # paper's displacement-controlled light-contact step, for codes that cannot find
    # equilibrium of a load-controlled body that starts out of contact
    hold_first_step: dict | None = None
    # how a reference point's viscous stabilisation (RPDamping) is written: "dashpots"
    # (DASHPOTA; CalculiX then runs the steps after the first as *DYNAMIC) or "springs"
    # (SPRINGA of stiffness c / stabilise_tau on the same cross, every step *STATIC: a
    # spring to the start position in place of the dashpot, for static codes)
    damping_as: str = "dashpots"
    stabilise_tau: float = 0.2  # s


class _Deck:
    def __init__(self, model: Model, opt: InpOptions, path: Path):
        if opt.flavour not in ("abaqus", "calculix"):
            raise ExportError(f"flavour {opt.flavour!r}: use 'abaqus' or 'calculix'")
        if opt.ccx_state not in ("equilibrium", "instantaneous"):
            raise ExportError(f"ccx_state {opt.ccx_state!r}: use 'equilibrium' or 'instantaneous'")
        if opt.damping_as not in ("dashpots", "springs"):
            raise ExportError(f"damping_as {opt.damping_as!r}: use 'dashpots' or 'springs'")
        if not opt.stabilise_tau > 0:
            raise ExportError(f"stabilise_tau = {opt.stabilise_tau}: give a time > 0 (s)")
        if opt.solid_element not in ("C3D8", "C3D8H"):
            raise ExportError(f"solid_element {opt.solid_element!r}: use C3D8 or C3D8H")
        self.m, self.opt = model, opt
        self.ccx = opt.flavour == "calculix"
        self.rep = ExportReport("calculix" if self.ccx else "abaqus", path)
        self.names = Names()
        self.out: list[str] = []
        self.step_lines: list[str] = []  # loads, written into the first step
        self.bc_lines: list[str] = []  # boundary conditions (rewritten after a release)
        self.print_sets: list[str] = []  # node sets whose reactions are printed (ccx .dat)
        self.next_node = model.mesh.n_nodes + 1
        self.next_elem = model.mesh.n_elements + 1
        self.extra_xyz: list[tuple[int, np.ndarray]] = []
        self.amp_names: dict[int, str] = {}
        self.poro = any(b.permeability is not None for b in model.blocks) and not self.ccx
        self.fixed_ends: list[int] = []
        self.frpve_blocks: list = []  # (block, n_history): initial SDVs written after sections
        self.ratio_blocks: list = []  # blocks needing an initial void ratio
        self.crosses: dict = {}  # rp name -> (L, [(node, fixed far node, c)])
        self.dashpot_ground: list[int] = []  # fixed far ends of the dashpots

    def w(self, *lines: str):
        self.out.extend(lines)

    @property
    def dynamic(self) -> bool:
        """CalculiX steps with dashpots must be *DYNAMIC (it ignores them in *STATIC)."""
        return self.ccx and bool(self.crosses) and self.opt.damping_as == "dashpots"

    def new_node(self, key: str, xyz) -> int:
        nid = self.next_node
        self.next_node += 1
        self.extra_xyz.append((nid, np.asarray(xyz, dtype=float)))
        self.rep.node_ids[key] = nid
        return nid

    def nset(self, ref, what: str) -> str:
        """Deck label of a node set given by name or ids (ids get a new *NSET)."""
        if isinstance(ref, str):
            self.m.nodes_of(ref, what)
            return self.names("set", ref)
        ids = self.m.nodes_of(ref, what)
        label = self.names("set", f"{what}_nodes")
        self.w(f"*NSET, NSET={label}", id_lines(ids + 1))
        return label

    def amp(self, a: Amplitude | None) -> str:
        return self.amp_names[id(a)] if a is not None else "MSFE_STEP"


# ------------------------------------------------------------------ features


def _extra_nodes(d: _Deck):
    m = d.m
    for rp in m.reference_points:
        d.new_node(f"rp:{rp.name}", rp.position)
        for pname, xyz in rp.points.items():
            d.new_node(f"rp:{rp.name}:{pname}", xyz)
    from msfe.fe.springs import Fixed, Springs
    from msfe.fe.stabilize import RPDamping

    for inter in m.interactions:
        if isinstance(inter, RPDamping):
            _cross_nodes(d, inter)
        if isinstance(inter, Springs):
            for i, s in enumerate(inter.springs):
                for end, e in (("a", s.a), ("b", s.b)):
                    if isinstance(e, Fixed):
                        d.new_node(f"spring:{inter.name}:{s.name or i}:{end}", e.xyz)


def _nodes(d: _Deck):
    X = d.m.mesh.nodes
    d.w("*NODE")
    ids = np.arange(1, len(X) + 1)
    d.w(*(f"{i}, {num(x)}, {num(y)}, {num(z)}" for i, (x, y, z) in zip(ids, X, strict=True)))
    for nid, p in d.extra_xyz:
        d.w(f"{nid}, {num(p[0])}, {num(p[1])}, {num(p[2])}")


def _element_type(d: _Deck, block) -> str:
    if d.ccx:
        return "C3D8"
    return "C3D8P" if block.permeability is not None else d.opt.solid_element


def _elements(d: _Deck):
    m = d.m
    owner = np.full(m.mesh.n_elements, -1)
    for k, b in enumerate(m.blocks):
        e = m.elements_of(b.elements, f"block {b.name!r}")
        twice = e[owner[e] >= 0]
        if len(twice):
            raise ExportError(f"element {int(twice[0]) + 1} (msfe {int(twice[0])}) is in block "
                              f"{b.name!r} and in block {m.blocks[owner[twice[0]]].name!r}: "
                              "each element needs exactly one block")
        owner[e] = k
    missing = np.nonzero(owner < 0)[0]
    if len(missing):
        raise ExportError(f"{len(missing)} element(s) (e.g. msfe element {int(missing[0])}) belong "
                          "to no block: a deck needs a section for every element")
    E = m.mesh.elements + 1
    for k, b in enumerate(m.blocks):
        e = np.nonzero(owner == k)[0]
        label = d.names("elset", f"BLOCK_{b.name}")
        d.w(f"*ELEMENT, TYPE={_element_type(d, b)}, ELSET={label}")
        d.w(*(f"{i + 1}, " + ", ".join(str(int(n)) for n in E[i]) for i in e))
    d.rep.counts["elements"] = m.mesh.n_elements


def _sets(d: _Deck):
    mesh = d.m.mesh
    for name, ids in mesh.node_sets.items():
        if len(ids):
            d.w(f"*NSET, NSET={d.names('set', name)}", id_lines(np.asarray(ids) + 1))
            d.rep.names[name] = d.names("set", name)
    for name, ids in mesh.element_sets.items():
        if len(ids):
            d.w(f"*ELSET, ELSET={d.names('elset', name)}", id_lines(np.asarray(ids) + 1))


def _surfaces(d: _Deck):
    for name, faces in d.m.mesh.surfaces.items():
        if not len(faces):
            continue
        d.w(f"*SURFACE, NAME={d.names('surface', name)}, TYPE=ELEMENT")
        d.w(*(f"{int(e) + 1}, S{int(f) + 1}" for e, f in faces))


def _materials(d: _Deck):
    m = d.m
    for b in m.blocks:
        mat = d.names("material", f"MAT_{b.name}")
        d.w(f"*MATERIAL, NAME={mat}")
        orient = None
        if b.material in FRPVE:
            orient = _frpve(d, b)
        elif b.material == "linear_elastic":
            _elastic_or_substitute(d, b, float(b.params["E"]), float(b.params["nu"]))
        elif b.material == "neo_hookean":
            _neo_or_substitute(d, b, float(b.params["E"]), float(b.params["nu"]))
        else:
            raise ExportError(f"block {b.name!r}: material {b.material!r} has no Abaqus/CalculiX "
                              "mapping in msfe.export.abaqus; known: linear_elastic, neo_hookean, "
                              "frpve, frpve_meniscus")
        if b.permeability is not None and not d.ccx:
            _permeability(d, b)
        if d.dynamic:
            d.w("*DENSITY", num(CCX_DENSITY))
        section = f"*SOLID SECTION, ELSET={d.names('elset', f'BLOCK_{b.name}')}, MATERIAL={mat}"
        if orient is not None:
            name, (C, a) = orient
            # cylindrical: points a and b on the axis (C, C + a); 1 radial, 2 hoop, 3 axial
            d.w(f"*ORIENTATION, NAME={name}, SYSTEM=CYLINDRICAL",
                ", ".join(num(v) for v in (*C, *(C + a))))
            section += f", ORIENTATION={name}"
        d.w(section)


def _neo_hooke(d: _Deck, E: float, nu: float):
    mu = E / (2 * (1 + nu))
    K = E / (3 * (1 - 2 * nu))
    d.w("*HYPERELASTIC, NEO HOOKE", f"{num(mu / 2)}, {num(2 / K)}")
    d.rep.approx("neo-Hookean: C10 = mu/2, D1 = 2/K; msfe's volumetric term is lambda/2 (ln J)^2 "
                 "(Bonet & Wood), Abaqus/CalculiX use (J - 1)^2/D1 with a deviatoric I1-bar term: "
                 "identical at small strain, different under large volume change")


def _substitute(d: _Deck, b, E: float, nu: float) -> tuple[float, float]:
    """(E, nu) written for a poroelastic block in CalculiX (no pore pressure there)."""
    if b.permeability is None or not d.ccx:
        return E, nu
    if d.opt.ccx_state == "equilibrium":
        d.rep.approx(f"block {b.name!r}: CalculiX has no pore-pressure element; written as the "
                     f"drained (equilibrium) solid E = {E:g} MPa, nu = {nu:g}")
        return E, nu
    mu = E / (2 * (1 + nu))
    d.rep.approx(f"block {b.name!r}: CalculiX has no pore-pressure element; written as the "
                 f"undrained (instantaneous) solid: shear modulus {mu:g} MPa, nu = 0.49")
    return 2 * mu * 1.49, 0.49


def _elastic_or_substitute(d: _Deck, b, E, nu):
    E, nu = _substitute(d, b, E, nu)
    d.w("*ELASTIC", f"{num(E)}, {num(nu)}")


def _neo_or_substitute(d: _Deck, b, E, nu):
    E, nu = _substitute(d, b, E, nu)
    _neo_hooke(d, E, nu)


def frpve_matrix(b) -> tuple[str, dict]:
    """(matrix form, checked parameters with the material's defaults) of an FRPVE block;
    a bad parameter set raises msfe's MaterialError naming the block and the fix."""
    from msfe.fe.materials import get
    from msfe.fe.materials.frpve import MATRIX_OPTIONAL

    mat = get(b.material)
    mat.check(b.params, f"block {b.name!r}")
    form = b.params.get("matrix", "neo_hookean")
    return form, {**mat.defaults, **MATRIX_OPTIONAL[form], **b.params}


def wilson_small_strain(b, p: dict, depth: float | None = None, target: str = "") -> tuple:
    """(E, nu, text) of Wilson's matrix at F = I (docs/theory.md part D 2.1, small-strain limit):
    G = G_m n_s0 (1 - rho_c), lambda = G n_s0/(1 - n_s0), so nu = n_s0/2, E = 2 G (1 + nu).

    depth None: the block must have one solid fraction (n_f_slope = 0), else ExportError
    naming the fix, since one `target` material cannot vary with depth."""
    slope = float(p["n_f_slope"])
    if depth is None and slope != 0.0:
        raise ExportError(
            f"block {b.name!r}: the wilson2006 matrix has a depth-dependent solid fraction "
            f"(n_f = {float(p['n_f_surface']):g} + {slope:g} z), which one {target} material "
            "cannot hold; set n_f_slope = 0 (a uniform n_f = n_f_surface) in the block's "
            "parameters for this export, or write the Abaqus flavour, whose *USER MATERIAL "
            "carries n_f_surface and n_f_slope")
    ns0 = 1.0 - float(p["n_f_surface"]) - slope * (depth or 0.0)
    G = float(p["G_m"]) * ns0 * (1.0 - float(p["rho_c"]))
    lam = G * ns0 / (1.0 - ns0)
    nu = ns0 / 2.0
    text = (f"wilson2006 matrix at its small-strain limit (n_s0 = {ns0:g}: G = {G:g} MPa, "
            f"lambda = {lam:g} MPa, i.e. E = {2 * G * (1 + nu):g} MPa, nu = {nu:g}); its "
            "compaction stiffening as J -> n_s0 is not carried")
    return 2.0 * G * (1.0 + nu), nu, text


def hoop_axis(d: _Deck, b) -> tuple[np.ndarray, np.ndarray]:
    """Point C (3,) and unit direction a (3,) of the axis about which the block's
    circumferential field turns. a: the direction the element hoop vectors c_e are most
    nearly normal to (least eigenvector of sum c_e c_e^T; global y exactly when the field
    has no y part, as the parametric menisci's; a segmented meniscus's hoop lies in its
    fitted plane, which the plateau's slope tilts); C: the least-squares point, in the
    plane through the origin normal to a, of (X_e - C) . c_e = 0 over the elements (a hoop
    direction is normal to the radius). Refused when the field is missing or is not a hoop
    about one axis."""
    mesh = d.m.mesh
    c = mesh.node_fields.get("circumferential")
    if c is None:
        raise ExportError(f"block {b.name!r}: no circumferential field on the mesh to orient "
                          "the meniscus's hoop stiffness")
    e = d.m.elements_of(b.elements, f"block {b.name!r}")
    X = mesh.nodes[mesh.elements[e]].mean(axis=1)
    cv = np.asarray(c).reshape(mesh.n_nodes, 3)[mesh.elements[e]].mean(axis=1)
    cv /= np.linalg.norm(cv, axis=1, keepdims=True)
    y = np.array([0.0, 1.0, 0.0])
    if np.abs(cv[:, 1]).max() < 1e-9:
        a = y
    else:
        a = np.linalg.eigh(cv.T @ cv)[1][:, 0]
        a = a if a @ y >= 0 else -a
    e1 = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    A = np.column_stack([cv @ e1, cv @ e2])
    rhs = np.einsum("ij,ij->i", cv, X)
    uv, *_ = np.linalg.lstsq(A, rhs, rcond=None)
    C = uv[0] * e1 + uv[1] * e2  # for a = y, e1 and e2 have no y part: C on y = 0
    r = X - C
    r -= np.outer(r @ a, a)
    r /= np.linalg.norm(r, axis=1, keepdims=True)
    hoop = np.cross(a, r)
    off = np.abs(np.einsum("ij,ij->i", hoop, cv))
    if off.min() < 0.98 or np.abs(cv @ a).max() > 0.05:
        raise ExportError(f"block {b.name!r}: its circumferential field is not a hoop about one "
                          f"axis (worst alignment {off.min():.3f}, largest axial part "
                          f"{np.abs(cv @ a).max():.3f}); the CalculiX orthotropic meniscus "
                          "needs one")
    return C, a


def _hoop_orthotropic(d: _Deck, b, p) -> tuple[str, np.ndarray]:
    """An elastic-fibril FRPVE meniscus (E_eps = 0) for CalculiX: linear transversely
    isotropic about the hoop direction in a cylindrical *ORIENTATION about the meniscus's
    axis (hoop_axis; 1 radial, 2 hoop, 3 axial): E1 = E3 = E_m, E2 = E_m + E0 (the fibril adds
    E0 along the hoop in small strain: rho D E0 with rho = D = 1 and no secondary fibrils),
    nu13 = nu21 = nu23 = nu_m, G = E_m / (2 (1 + nu_m)). Returns the orientation's name and
    its axis (point, direction)."""
    Em, nu, E0 = float(p["E_m"]), float(p["nu_m"]), float(p["E0"])
    E2 = Em + E0
    nu12 = nu * Em / E2  # nu_12 / E_1 = nu_21 / E_2 with nu_21 = nu_m (hoop load, radial contraction)
    G = Em / (2 * (1 + nu))
    C, a = hoop_axis(d, b)
    name = d.names("orientation", f"HOOP_{b.name}")
    d.w("*ELASTIC, TYPE=ENGINEERING CONSTANTS",
        ", ".join(num(v) for v in (Em, E2, Em, nu12, nu, nu, G, G)),
        num(G))
    d.rep.approx(f"block {b.name!r}: FRPVE meniscus with elastic fibrils (E_eps = 0) written "
                 f"for CalculiX as linear transversely isotropic about the hoop (cylindrical "
                 f"orientation about the axis through ({C[0]:.2f}, {C[1]:.2f}, {C[2]:.2f}) mm "
                 f"along ({a[0]:.3f}, {a[1]:.3f}, {a[2]:.3f})): E_radial = E_axial = "
                 f"{Em:g} MPa, E_hoop = E_m + E0 = {E2:g} MPa; the fibril's tension-only switch "
                 "and large-strain form are linearised (hoop compression is as stiff as "
                 "tension)")
    return name, (C, a)


def _frpve(d: _Deck, b):
    from msfe.fe.materials import get

    mat = get(b.material)
    pv = mat.check(b.params, f"block {b.name!r}")
    form, p = frpve_matrix(b)
    if (d.ccx and b.material == "frpve_meniscus" and form == "neo_hookean"
            and float(p["E_eps"]) == 0.0 and int(p.get("n_secondary", 7)) == 0
            and float(p.get("rho_surface", 1.0)) == 1.0 and float(p.get("rho_bone", 1.0)) == 1.0
            and float(p["D"]) == 1.0 and b.permeability is None):
        return _hoop_orthotropic(d, b, p)
    if d.ccx:
        if form == "wilson2006":
            E, nu, what = wilson_small_strain(b, p, target="CalculiX")
            what = f"neo-Hookean equivalent of the {what}"
        else:
            E, nu = float(p["E_m"]), float(p["nu_m"])
            what = f"neo-Hookean E_m = {E:g} MPa, nu_m = {nu:g}"
        d.rep.approx(f"block {b.name!r}: FRPVE has no CalculiX counterpart without a user "
                     f"subroutine; the fibril network is omitted and the non-fibrillar matrix "
                     f"({what}) stands for it ({d.opt.ccx_state} state)")
        E, nu = _substitute(d, b, E, nu) if b.permeability is not None else (E, nu)
        _neo_hooke(d, E, nu)
        return
    names = WILSON_CONSTANTS if form == "wilson2006" else FRPVE_CONSTANTS
    consts = [float(p[k]) for k in names] + [0.0 if b.material == "frpve" else 1.0]
    tail = ", mode (0 cartilage, 1 meniscus)"
    if form == "wilson2006":
        consts.append(1.0)
        tail += ", matrix (1 = wilson2006)"
        matrix = ("** MATRIX: wilson2006, Wilson et al. 2006 composition-based: G = G_m n_s0 "
                  "(1 - rho_c),\n**   n_s0 = 1 - n_f_surface - n_f_slope depth "
                  "(docs/theory.md part D 2.1)")
    else:
        matrix = ("** MATRIX: neo_hookean (E_m, nu_m), compressible neo-Hookean "
                  "(docs/theory.md part D 2)")
    nh = int(mat.n_history(pv))
    d.w("** ------------------------------------------------------------------",
        "** FRPVE: THIS MATERIAL NEEDS THE USER'S OWN UMAT (not part of Abaqus or msfe).",
        matrix,
        "** CONSTANTS: " + ", ".join(names) + tail,
        f"** DEPVAR: {nh} fibril viscous strains / max fibril strain (msfe history order), then",
        "**   " + ", ".join(AUX_SDV) + " per element (*INITIAL CONDITIONS, TYPE=SOLUTION below)",
        "** Equations: msfe docs/theory.md part D (Wilson et al. 2004, 2005).",
        "** ------------------------------------------------------------------")
    d.w(f"*USER MATERIAL, CONSTANTS={len(consts)}")
    for i in range(0, len(consts), 8):
        d.w(", ".join(num(c) for c in consts[i:i + 8]))
    d.w(f"*DEPVAR\n{nh + len(AUX_SDV)}")
    d.rep.approx(f"block {b.name!r}: FRPVE written as *USER MATERIAL: the user's own UMAT is "
                 "needed; depth, normal, split-line and hoop directions are element averages in "
                 "the SDVs after the msfe history")
    d.frpve_blocks.append((b, nh))


def _frpve_initial_sdv(d: _Deck):
    """Element-averaged structural fields as initial SDVs (the UMAT's fibril directions)."""
    mesh = d.m.mesh
    for b, nh in d.frpve_blocks:
        e = d.m.elements_of(b.elements, f"block {b.name!r}")
        f = mesh.node_fields
        cols = []
        for key, n in (("depth", 1), ("normal", 3), ("split_line", 3), ("circumferential", 3)):
            v = f.get(key)
            v = np.zeros((mesh.n_nodes, n)) if v is None else np.asarray(v).reshape(mesh.n_nodes, n)
            cols.append(v[mesh.elements[e]].mean(axis=1))
        A = np.hstack(cols)
        d.w("*INITIAL CONDITIONS, TYPE=SOLUTION")
        for k, ei in enumerate(e):
            vals = [0.0] * nh + A[k].tolist()
            first = [str(int(ei) + 1)] + [num(v) for v in vals[:7]]
            d.w(", ".join(first))
            rest = vals[7:]
            for i in range(0, len(rest), 8):
                d.w(", ".join(num(v) for v in rest[i:i + 8]))


def _permeability(d: _Deck, b):
    """Abaqus k is a hydraulic conductivity: k_Abaqus = gamma_w k_Darcy with SPECIFIC=gamma_w.
    Strain-dependent k = k0 J^M as a table over void ratio, 1 + e = J (1 + e0)."""
    perm = b.permeability
    gw = 9.81e-6  # N/mm^3, specific weight of water; only k / gamma_w enters
    e0 = d.opt.void_ratio0
    law = perm.get("law", "constant")
    if law == "constant":
        d.w(f"*PERMEABILITY, SPECIFIC={num(gw)}", f"{num(gw * float(perm['k0']))}")
        return
    if law != "strain_dependent":
        raise ExportError(f"block {b.name!r}: permeability law {law!r} has no Abaqus mapping "
                          "(known: constant, strain_dependent)")
    J = np.linspace(0.3, 1.5, 25)
    e = J * (1 + e0) - 1
    k = float(perm["k0"]) * J ** float(perm["M"])
    d.w(f"*PERMEABILITY, SPECIFIC={num(gw)}")
    d.w(*(f"{num(gw * ki)}, {num(ei)}" for ki, ei in zip(k, e, strict=True)))
    d.rep.approx(f"block {b.name!r}: k = k0 J^M tabulated over J = 0.3..1.5 at void ratio "
                 f"e = J (1 + e0) - 1 with e0 = {e0:g} (*INITIAL CONDITIONS, TYPE=RATIO)")
    d.ratio_blocks.append(b)


def _initial_ratio(d: _Deck):
    for b in d.ratio_blocks:
        e = d.m.elements_of(b.elements, f"block {b.name!r}")
        nodes = np.unique(d.m.mesh.elements[e])
        label = d.names("set", f"RATIO_{b.name}")
        d.w(f"*NSET, NSET={label}", id_lines(nodes + 1))
        d.w("*INITIAL CONDITIONS, TYPE=RATIO", f"{label}, {num(d.opt.void_ratio0)}")


def _reference_points(d: _Deck):
    """Kinematic coupling of the tie sets and attachment points to the RP node."""
    for rp in d.m.reference_points:
        ref = d.rep.node_ids[f"rp:{rp.name}"]
        label = d.names("set", f"RP_{rp.name}")
        d.w(f"*NSET, NSET={label}", str(ref))
        members = [d.m.nodes_of(t, f"reference point {rp.name!r} tie") + 1 for t in rp.tie]
        members += [np.array([d.rep.node_ids[f"rp:{rp.name}:{p}"]]) for p in rp.points]
        if f"rp:{rp.name}:cross0" in d.rep.node_ids:
            members.append(np.array([d.rep.node_ids[f"rp:{rp.name}:cross{k}"] for k in range(6)]))
        if not members:
            continue
        ids = np.unique(np.concatenate(members))
        tie = d.names("set", f"RP_{rp.name}_TIED")
        surf = d.names("surface", f"RP_{rp.name}_TIED_S")
        d.w(f"*NSET, NSET={tie}", id_lines(ids))
        d.w(f"*SURFACE, NAME={surf}, TYPE=NODE", tie)
        d.w(f"*COUPLING, CONSTRAINT NAME={d.names('constraint', 'C_' + rp.name)}, "
            f"REF NODE={ref}, SURFACE={surf}", "*KINEMATIC", "1, 3")
        for ld in rp.loads:
            if ld.dof not in RP_DOF:
                raise ExportError(f"reference point {rp.name!r}: unknown DOF {ld.dof!r}")
            if ld.value != 0.0:
                d.step_lines += [f"*CLOAD, AMPLITUDE={d.amp(ld.amplitude)}",
                                 f"{ref}, {RP_DOF[ld.dof]}, {num(ld.value)}"]
        for pl in rp.point_loads:  # dead force on the coupled attachment-point node
            node, k = point_load_node(d.rep, rp, pl)
            if pl.value != 0.0:
                d.step_lines += [f"*CLOAD, AMPLITUDE={d.amp(pl.amplitude)}",
                                 f"{node}, {k + 1}, {num(pl.value)}"]
        for pr in rp.prescribed:
            k = RP_DOF[pr.dof]
            line = f"{ref}, {k}, {k}, {num(pr.value)}"
            d.bc_lines += ([f"*BOUNDARY, AMPLITUDE={d.amp(pr.amplitude)}"]
                           if pr.value != 0.0 else ["*BOUNDARY"]) + [line]
        if rp.prescribed:
            d.print_sets.append(label)
        if any(p.dof in ("rx", "ry", "rz") and p.value for p in rp.prescribed):
            d.rep.approx(f"reference point {rp.name!r}: prescribed rotations are written as "
                         "DOF 4-6 values, i.e. rotation-vector components as msfe defines them")


def _spring_end(d: _Deck, inter, i, s, end, e) -> int:
    from msfe.fe.springs import Fixed, Node, RPPoint

    where = f"springs {inter.name!r} spring {s.name or i!r} end {end}"
    if isinstance(e, Node):
        ids = d.m.nodes_of(e.node, where) if isinstance(e.node, str) else np.array([int(e.node)])
        if len(ids) != 1:
            raise ExportError(f"{where}: node set {e.node!r} must hold exactly one node")
        return int(ids[0]) + 1
    if isinstance(e, RPPoint):
        key = f"rp:{e.rp}:{e.point}"
        if key not in d.rep.node_ids:
            raise ExportError(f"{where}: reference point {e.rp!r} has no point {e.point!r}")
        return d.rep.node_ids[key]
    if isinstance(e, Fixed):
        nid = d.rep.node_ids[f"spring:{inter.name}:{s.name or i}:{end}"]
        d.bc_lines += ["*BOUNDARY", f"{nid}, 1, 3"]
        d.fixed_ends.append(nid)
        return nid
    raise ExportError(f"{where}: unknown spring end {e!r}")


def _node_xyz(d: _Deck, nid: int) -> np.ndarray:
    if nid <= d.m.mesh.n_nodes:
        return d.m.mesh.nodes[nid - 1]
    return dict(d.extra_xyz)[nid]


def spring_table(k: float, L_init: float, prestrain: float, tension_only: bool, smooth: float,
                 max_strain: float) -> np.ndarray:
    """(force, elongation) rows of an Abaqus/CalculiX nonlinear spring reproducing msfe's law.

    Elongation is measured from the initial length (the codes' convention); with the rest
    length L0 = L_init / (1 + prestrain), N = k (delta + L_init - L0). Tension-only: zero
    below the slack point delta_s = L0 - L_init; the smooth C1 switch is sampled at 9
    points. The table runs from -L_init (full compression) to max_strain * L_init, and the
    codes hold the end values constant beyond it."""
    L0 = L_init / (1 + prestrain)
    off = L_init - L0
    d_lo, d_hi = -0.999 * L_init, max_strain * L_init
    if not tension_only:
        dl = np.array([d_lo, 0.0, d_hi])
        return np.stack([k * (dl + off), dl], axis=1)
    ds = -off
    w = smooth * L0
    if w > 0:
        band = ds + np.linspace(-w / 2, w / 2, 9)
        x = band - ds
        f = k * (x + w / 2) ** 2 / (2 * w)
        dl = np.concatenate([[d_lo], band, [d_hi]])
        fo = np.concatenate([[0.0], f, [k * (d_hi - ds)]])
    else:
        dl = np.array([d_lo, ds, d_hi])
        fo = np.array([0.0, 0.0, k * (d_hi - ds)])
    keep = np.concatenate([[True], np.diff(dl) > 1e-12 * L_init])
    return np.stack([fo[keep], dl[keep]], axis=1)


def _springs(d: _Deck, inter):
    for i, s in enumerate(inter.springs):
        na = _spring_end(d, inter, i, s, "a", s.a)
        nb = _spring_end(d, inter, i, s, "b", s.b)
        L = float(np.linalg.norm(_node_xyz(d, nb) - _node_xyz(d, na)))
        if L <= 0:
            raise ExportError(f"springs {inter.name!r} spring {s.name or i!r}: zero initial length")
        es = d.names("elset", f"SPR_{inter.name}_{s.name or i}")
        d.w(f"*ELEMENT, TYPE=SPRINGA, ELSET={es}", f"{d.next_elem}, {na}, {nb}")
        d.next_elem += 1
        if s.prestrain == 0.0 and not s.tension_only:
            d.w(f"*SPRING, ELSET={es}", "", num(s.k))
            continue
        if s.prestrain < 0.0:
            d.rep.approx(f"spring {s.name or i!r}: negative prestrain {s.prestrain:g} written as "
                         "an offset table (compression at the start)")
        tab = spring_table(s.k, L, s.prestrain, s.tension_only, s.smooth, d.opt.spring_max_strain)
        d.w(f"*SPRING, ELSET={es}, NONLINEAR", "")
        d.w(*(f"{num(f)}, {num(x)}" for f, x in tab))
        d.rep.approx(f"springs {inter.name!r}: prestrain / tension-only as a NONLINEAR force-"
                     f"elongation table up to {d.opt.spring_max_strain:g} x the initial length "
                     "(constant force beyond it)")


def dashpot_cross(c) -> tuple[float, np.ndarray, np.ndarray]:
    """Dashpots that give a rigid body the damping c = (c_x, c_y, c_z, c_rx, c_ry, c_rz)
    (N s/mm, N mm s/rad) about its reference point: nodes at +-L e_a, each with dashpots
    of coefficient c_ab along the two other axes b (CROSS_PAIRS). A pair's dashpots along b
    damp translation along b by 2 c_ab and rotation about the third axis k by 2 L^2 c_ab, and
    being symmetric about the RP they add no translation-rotation coupling. The six
    equations form an even cycle (sum of the translational ones = sum of the rotational
    ones / L^2), so L^2 = sum(c_r) / sum(c_t); c_ab is the least-norm solution, or the
    non-negative least-squares one when that has a negative coefficient. Returns
    (L, c_ab, the damping achieved)."""
    from scipy.optimize import nnls

    c = np.asarray(c, dtype=float)
    ct, cr = c[:3].sum(), c[3:].sum()
    if ct <= 0.0:
        raise ExportError(f"damping {tuple(c)}: rotational damping without translational damping "
                          "has no form in dashpot elements; give translational coefficients too")
    L = float(np.sqrt(cr / ct))
    A = np.zeros((6, 6))
    for j, (a, b) in enumerate(CROSS_PAIRS):
        A[b, j] = 2.0
        A[3 + (3 - a - b), j] = 2.0 * L * L
    cab = np.linalg.lstsq(A, c, rcond=None)[0]
    if cab.min() < -1e-12 * np.abs(cab).max():
        cab = nnls(A, c)[0]
    cab = np.clip(cab, 0.0, None)
    return L, cab, A @ cab


def _cross_nodes(d: _Deck, inter):
    """The cross nodes of a damped RP and the fixed far ends of its dashpots (written with
    the other extra nodes); the elements follow in _dashpots."""
    rp = next((r for r in d.m.reference_points if r.name == inter.rp), None)
    if rp is None:
        raise ExportError(f"damping {inter.name!r}: no reference point {inter.rp!r}")
    if rp.name in d.crosses:
        raise ExportError(f"damping {inter.name!r}: reference point {rp.name!r} is damped twice")
    try:
        c = inter.coefficients()
    except ModelError as exc:
        raise ExportError(str(exc)) from exc
    if not c.any():
        return
    X0 = np.asarray(rp.position, dtype=float)
    if c[3:].sum() == 0.0:  # translation only: the dashpots sit on the RP node itself
        L, got = 0.0, c
        ends = [(d.rep.node_ids[f"rp:{rp.name}"], X0, b, c[b]) for b in range(3) if c[b] > 0]
    else:
        L, cab, got = dashpot_cross(c)
        cross = []
        for k in range(6):
            e = np.zeros(3)
            e[k // 2] = L if k % 2 == 0 else -L
            cross.append((d.new_node(f"rp:{rp.name}:cross{k}", X0 + e), X0 + e))
        ends = [(*cross[2 * a + sgn], b, cv) for (a, b), cv in zip(CROSS_PAIRS, cab, strict=True)
                if cv > 0 for sgn in (0, 1)]
    dashpots = []
    for node, X, b, cv in ends:
        e = np.zeros(3)
        e[b] = DASHPOT_REACH
        g = d.new_node(f"dashpot:{inter.name}:{len(dashpots)}", X + e)
        d.dashpot_ground.append(g)
        dashpots.append((node, g, float(cv)))
    d.crosses[rp.name] = (L, dashpots)
    if not np.allclose(got, c, rtol=1e-9, atol=1e-12 * np.abs(c).max()):
        d.rep.approx(f"damping {inter.name!r}: dashpot elements give {np.round(got, 6).tolist()} "
                     f"for the asked {c.tolist()} (N s/mm, N mm s/rad)")


def _dashpots(d: _Deck, inter):
    """DASHPOTA elements of a damped reference point, one elset per coefficient."""
    if inter.rp not in d.crosses:
        return
    L, dashpots = d.crosses[inter.rp]
    springs = d.opt.damping_as == "springs"
    tau = d.opt.stabilise_tau
    key = [f"{c:.10g}" for _, _, c in dashpots]  # the least-squares c_ab agree to rounding
    for j, k in enumerate(sorted(set(key), key=float)):
        es = d.names("elset", f"{'STAB' if springs else 'DASH'}_{inter.name}_{j}")
        d.w(f"*ELEMENT, TYPE={'SPRINGA' if springs else 'DASHPOTA'}, ELSET={es}")
        for (node, g, _), kc in zip(dashpots, key, strict=True):
            if kc == k:
                d.w(f"{d.next_elem}, {node}, {g}")
                d.next_elem += 1
        if springs:
            d.w(f"*SPRING, ELSET={es}", "", num(float(k) / tau))
        else:
            d.w(f"*DASHPOT, ELSET={es}", "", num(float(k)))
    where = ("on the RP node" if L == 0.0 else
             f"on six nodes at +-{L:.4g} mm from the RP along x, y, z, coupled to it")
    if springs:
        c = inter.coefficients()
        d.rep.approx(
            f"damping {inter.name!r} (msfe's dashpot on the RP DOFs, theory C21) written as a "
            f"static stabilisation: {len(dashpots)} SPRINGA elements {where}, each to a fixed "
            f"node {DASHPOT_REACH:g} mm away, of stiffness c / tau (tau = {tau:g} s: "
            f"{np.round(c / tau, 6).tolist()} N/mm, N mm/rad on the RP). A spring to the start "
            "position in place of a dashpot: it resists displacement, not velocity, so its "
            "force grows with the body's travel; the fixed nodes' reactions (set "
            "DASHPOT_GROUND in the .dat) show what it carries")
        return
    d.rep.approx(
        f"damping {inter.name!r} (msfe's backward-Euler dashpot on the RP DOFs, theory C21) "
        f"written as {len(dashpots)} DASHPOTA elements {where}, each to a fixed node "
        f"{DASHPOT_REACH:g} mm away: exact damping in the reference configuration; as the body "
        "turns, its rotational coefficients change with the cosine squared of the angle (the "
        "dashpots' directions stay fixed in space), and prescribed DOFs (the flexion) are "
        "damped too, the prescription taking that force"
        + ("; CalculiX ignores dashpots in *STATIC: the steps where they act are *DYNAMIC"
           if d.ccx else "; Abaqus integrates dashpots in time-domain procedures: check that "
           "the chosen procedure does (not checked here without Abaqus)"))


def _slave_penalty(d: _Deck, c) -> float:
    """Contact slope K (MPa/mm): option, the Contact's absolute value, or factor x M / h."""
    if d.opt.contact_penalty is not None:
        return float(d.opt.contact_penalty)
    if c.penalty_value is not None:
        return float(c.penalty_value)
    from msfe.fe.contact import face_areas_and_normals
    from msfe.fe.mesh import element_jacobians

    mesh = d.m.mesh
    s = mesh.surface(c.slave)
    vol = element_jacobians(mesh.nodes, mesh.elements[s[:, 0]])[:, :8].sum(axis=1)
    w, _ = face_areas_and_normals(mesh.nodes[mesh.face_nodes(c.slave)])
    M = np.zeros(mesh.n_elements)
    for b in d.m.blocks:
        p = {**b.params}
        if b.material in FRPVE and frpve_matrix(b)[0] == "wilson2006":
            # the penalty only scales contact stiffness: the matrix at the surface (z = 0)
            E, nu, _ = wilson_small_strain(b, frpve_matrix(b)[1], depth=0.0)
            p = {"E": E, "nu": nu}
        M[d.m.elements_of(b.elements, b.name)] = p_wave_modulus(b.material, p)
    return float(c.penalty * np.median(M[s[:, 0]] * w.sum(axis=1) / vol))


def _contact(d: _Deck, c):
    from msfe.fe.contact import RigidPlane

    if isinstance(c.master, RigidPlane):
        raise ExportError(f"contact {c.name!r}: the master is an analytic RigidPlane, which has "
                          "no portable Abaqus/CalculiX form; mesh the flat as a stiff block "
                          "(e.g. E 1000x the slave's) and use its surface as the master")
    sl, ma = d.names("surface", c.slave), d.names("surface", c.master)
    for s in (c.slave, c.master):
        d.m.mesh.surface(s)
    inter = d.names("interaction", f"SI_{c.name}")
    if c.tied:
        d.w(f"*TIE, NAME={d.names('constraint', 'TIE_' + c.name)}, ADJUST=NO", f"{sl}, {ma}")
        return
    d.w(f"*SURFACE INTERACTION, NAME={inter}")
    if d.ccx or d.opt.contact_penalty is not None:
        K = _slave_penalty(d, c)
        line = f"{num(K)}, {num(d.opt.sigma_inf)}" if d.opt.contact_type == "node" else num(K)
        d.w("*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=LINEAR", line)
        d.rep.approx(f"contact {c.name!r}: penalty contact, LINEAR pressure-overclosure with "
                     f"K = {K:.4g} MPa/mm (penetration p/K; msfe augments its penalty)")
    else:
        d.w("*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=HARD")
    if c.integration != "node" and d.opt.contact_type == "node":
        d.rep.approx(f"contact {c.name!r}: msfe's Gauss-point integration written as NODE TO SURFACE")
    kind = {"surface": "SURFACE TO SURFACE", "node": "NODE TO SURFACE"}.get(d.opt.contact_type)
    if kind is None:
        raise ExportError(f"contact_type {d.opt.contact_type!r}: use 'surface' or 'node'")
    d.w(f"*CONTACT PAIR, INTERACTION={inter}, TYPE={kind}", f"{sl}, {ma}")


def _interactions(d: _Deck):
    from msfe.fe.contact import Contact
    from msfe.fe.springs import Springs
    from msfe.fe.stabilize import RPDamping

    for inter in d.m.interactions:
        if isinstance(inter, Springs):
            _springs(d, inter)
        elif isinstance(inter, Contact):
            _contact(d, inter)
        elif isinstance(inter, RPDamping):
            _dashpots(d, inter)
        else:
            raise ExportError(f"interaction {getattr(inter, 'name', inter)!r} of type "
                              f"{type(inter).__name__} has no Abaqus/CalculiX writer; "
                              "msfe.export.abaqus knows Springs, Contact and RPDamping")


def _amplitudes(d: _Deck):
    amps = amplitudes_of(d.m)
    for a in amps:
        d.amp_names[id(a)] = d.names("amplitude", a.name)
    needs_step = any(
        getattr(x, "amplitude", 1) is None and np.any(np.asarray(x.value) != 0)
        for x in [*d.m.prescribed, *d.m.nodal_forces, *d.m.pressures]
        + [ld for rp in d.m.reference_points
           for ld in [*rp.loads, *rp.prescribed, *rp.point_loads]]
    ) or any(t.amplitude is None for t in d.m.tractions)
    table = [(d.amp_names[id(a)], a.time, a.value) for a in amps]
    if needs_step:
        d.names("amplitude", "MSFE_STEP")
        table.append(("MSFE_STEP", np.array([0.0, 1e30]), np.array([1.0, 1.0])))
    if d.opt.hold_first_step and d.m.steps:
        table.append(("MSFE_HOLD", np.array([0.0, d.m.steps[0].t_end, 1e30]),
                      np.array([0.0, 1.0, 1.0])))
    for name, t, v in table:
        d.w(f"*AMPLITUDE, NAME={name}, TIME=TOTAL TIME")
        vals = np.stack([t, v], axis=1).ravel()
        for i in range(0, len(vals), 4):
            d.w(", ".join(num(x) for x in vals[i:i + 4]))
    d.rep.counts["amplitudes"] = len(table)


def _boundary(d: _Deck):
    for i, pr in enumerate(d.m.prescribed):
        if pr.dof not in U_DOF:
            raise ExportError(f"prescribed #{i}: unknown DOF {pr.dof!r}")
        if pr.dof == "p" and d.ccx:
            d.rep.approx("prescribed pore pressures dropped: CalculiX has no pore-pressure DOF")
            continue
        k = U_DOF[pr.dof]
        label = d.nset(pr.nodes, f"prescribed_{i}")
        vals = np.asarray(pr.value, dtype=float)
        if vals.ndim == 0 and float(vals) == 0.0:
            d.bc_lines += ["*BOUNDARY", f"{label}, {k}, {k}"]
        elif vals.ndim == 0:
            d.bc_lines += [f"*BOUNDARY, AMPLITUDE={d.amp(pr.amplitude)}",
                           f"{label}, {k}, {k}, {num(float(vals))}"]
        else:
            ids = d.m.nodes_of(pr.nodes, f"prescribed #{i}")
            d.bc_lines.append(f"*BOUNDARY, AMPLITUDE={d.amp(pr.amplitude)}")
            d.bc_lines += [f"{n + 1}, {k}, {k}, {num(v)}" for n, v in zip(ids, vals, strict=True)]
        if pr.dof != "p" and label not in d.print_sets:
            d.print_sets.append(label)


def _loads(d: _Deck, nlgeom: bool):
    m = d.m
    for i, f in enumerate(m.nodal_forces):
        if f.dof not in ("ux", "uy", "uz"):
            raise ExportError(f"nodal force #{i}: DOF {f.dof!r} must be ux, uy or uz")
        vals = np.asarray(f.value, dtype=float)
        d.step_lines.append(f"*CLOAD, AMPLITUDE={d.amp(f.amplitude)}")
        if vals.ndim == 0:
            d.step_lines.append(f"{d.nset(f.nodes, f'force_{i}')}, {U_DOF[f.dof]}, {num(float(vals))}")
        else:
            ids = m.nodes_of(f.nodes, f"nodal force #{i}")
            d.step_lines += [f"{n + 1}, {U_DOF[f.dof]}, {num(v)}" for n, v in zip(ids, vals, strict=True)]
    for p in m.pressures:
        m.mesh.surface(p.surface)
        d.step_lines += [f"*DSLOAD, AMPLITUDE={d.amp(p.amplitude)}",
                         f"{d.names('surface', p.surface)}, P, {num(p.value)}"]
        if not p.follower and nlgeom:
            d.rep.approx(f"pressure on {p.surface!r}: msfe dead pressure written as *DSLOAD P, "
                         "which follows the deformed surface under NLGEOM")
    for t in m.tractions:
        nodes, F = dead_traction_forces(m, t.surface, t.vector)
        d.step_lines.append(f"*CLOAD, AMPLITUDE={d.amp(t.amplitude)}")
        for n, f in zip(nodes, F, strict=True):
            d.step_lines += [f"{n + 1}, {k + 1}, {num(f[k])}" for k in range(3) if f[k] != 0.0]
        d.rep.approx(f"dead traction on {t.surface!r}: written as its consistent nodal forces "
                     "(exact for a dead load on bilinear faces)")


def _nlgeom(d: _Deck) -> bool:
    if d.opt.nlgeom is not None:
        return bool(d.opt.nlgeom)
    from msfe.fe.materials import get
    from msfe.fe.springs import Springs

    finite = any(not get(b.material).small_strain for b in d.m.blocks)
    return finite or bool(d.m.reference_points) or any(isinstance(i, Springs) for i in d.m.interactions)


def _output(d: _Deck):
    if d.fixed_ends and "SPRING_FIXED_ENDS" not in d.print_sets:
        d.print_sets.append("SPRING_FIXED_ENDS")
    if d.ccx:
        # ccx: a nonlinear calculation with a *DYNAMIC step needs energy output from step 1 on
        d.w("*NODE FILE", "U, RF", "*EL FILE", "S, E, ENER" if d.dynamic else "S, E")
        if any(type(i).__name__ == "Contact" for i in d.m.interactions):
            d.w("*CONTACT FILE", "CDIS, CSTR")
        for s in d.print_sets:
            d.w(f"*NODE PRINT, NSET={s}, TOTALS=YES", "RF")
        for rp in d.m.reference_points:
            label = d.names("set", f"RP_{rp.name}")
            d.w(f"*NODE PRINT, NSET={label}", "U")
            if label not in d.print_sets:
                d.w(f"*NODE PRINT, NSET={label}, TOTALS=YES", "RF")
        return
    node = "U, RF, POR" if d.poro else "U, RF"
    d.w("*OUTPUT, FIELD", "*NODE OUTPUT", node, "*ELEMENT OUTPUT", "S, E, LE")
    if any(type(i).__name__ == "Contact" for i in d.m.interactions):
        d.w("*CONTACT OUTPUT", "CSTRESS, CDISP, CAREA")
    if d.m.reference_points:
        d.w("*OUTPUT, HISTORY")
        for rp in d.m.reference_points:
            d.w(f"*NODE OUTPUT, NSET={d.names('set', f'RP_{rp.name}')}", "U, UR, RF, RM")


def _steps(d: _Deck, nlgeom: bool):
    if not d.m.steps:
        raise ExportError("the model has no steps: add msfe.fe.model.Step(s)")
    for k, (s, t0, t1) in enumerate(d.m.step_ranges()):
        period = t1 - t0
        if period <= 0:
            raise ExportError(f"step {s.name!r}: t_end {t1} must exceed the previous end {t0}")
        dt = min(s.dt, period)
        dmin = s.dt_min if s.dt_min is not None else dt * 1e-5
        # msfe's (and the FEBio deck's) rule: no increment above the step's dt unless dt_max
        # says so; the period as maximum let ccx stride over the stance's load peaks
        dmax = s.dt_max if s.dt_max is not None else dt
        d.w(f"** step {k + 1}: {s.name} (total time {num(t0)} .. {num(t1)} s)")
        inc = max(int(s.max_increments), 1)
        if d.ccx:
            d.w(f"*STEP{', NLGEOM' if nlgeom else ''}, INC={inc}")
        else:
            d.w(f"*STEP, NAME={d.names('step', s.name)}, NLGEOM={'YES' if nlgeom else 'NO'}, "
                f"INC={inc}")
        if d.poro:
            utol = f", UTOL={num(d.opt.utol)}" if d.opt.utol else ""
            d.w(f"*SOILS, CONSOLIDATION, END=PERIOD{utol}",
                f"{num(dt)}, {num(period)}, {num(dmin)}, {num(dmax)}")
        elif d.dynamic and k > 0:
            # the dashpots act only here. The first step stays *STATIC: as a first step,
            # ccx 2.20's *DYNAMIC left every node at rest under its loads
            d.w(f"*DYNAMIC, ALPHA={num(CCX_ALPHA)}",
                f"{num(dt)}, {num(period)}, {num(dmin)}, {num(dmax)}")
        else:
            d.w("*STATIC", f"{num(dt)}, {num(period)}, {num(dmin)}, {num(dmax)}")
        _controls(d, s, t0, t1)
        if k == 0:
            d.w(*d.bc_lines, *_hold_lines(d), *d.step_lines)
        elif k == 1 and d.opt.hold_first_step:
            d.w("** release the first step's reference-point holds: OP=NEW keeps only what follows",
                *_op_new(d.bc_lines))
        _output(d)
        d.w("*END STEP")


def load_scale(model: Model, t0: float, t1: float) -> float:
    """The largest total applied force (N) over [t0, t1]: the sum of each reference point's
    force magnitude (DOF and point loads) and of the nodal forces, at the amplitudes' times."""
    ts = np.unique([t0, t1] + [t for a in amplitudes_of(model) for t in a.time if t0 <= t <= t1])
    total = np.zeros(len(ts))
    for rp in model.reference_points:
        F = np.zeros((len(ts), 3))
        for ld in (*rp.loads, *rp.point_loads):
            if ld.dof in ("ux", "uy", "uz"):
                F[:, "xyz".index(ld.dof[1])] += ld.value * (1.0 if ld.amplitude is None
                                                            else ld.amplitude(ts))
        total += np.linalg.norm(F, axis=1)
    for f in model.nodal_forces:
        n = len(model.nodes_of(f.nodes, "nodal force"))
        v = np.abs(np.broadcast_to(np.asarray(f.value, float), (n,))).sum()
        total += v * np.abs(1.0 if f.amplitude is None else f.amplitude(ts))
    return float(total.max())


def _controls(d: _Deck, s, t0: float, t1: float):
    """CalculiX's force criterion in msfe's terms (SolverOptions.force_scale "load").

    ccx judges the largest residual force against R_n times the average nodal force of the
    increment; for a knee most nodes carry nothing, so that average is ~0.25 N and the
    criterion ~1e-3 N, below the floor that non-smooth contact leaves (a meniscal point on
    a femoral facet edge: ~0.05 N, as in msfe's own solve, part H section 5). *CONTROLS
    gives the average as q_u = the step's largest applied load, R_n = rtol and, after
    ccx's I_P = 9 iterations (msfe's late_iters), R_p = rtol_late; the correction
    criterion C_n is dtol (none without one: msfe's knee has none)."""
    o = d.m.options
    if not d.ccx or o.force_scale != "load":
        return
    q = load_scale(d.m, t0, t1)
    if q <= 0:
        return
    rp = o.rtol_late if o.rtol_late is not None else 0.02
    # no displacement test in msfe: none in ccx either (after cut-backs the increment's
    # largest motion is a few hundredths of a mm, below the contact chatter's corrections)
    cn = o.dtol if o.dtol is not None else 1e30
    d.w("*CONTROLS, PARAMETERS=FIELD",
        f"{num(o.rtol)}, {num(cn)}, 0.01, {num(q)}, {num(rp)}, 1.e-5, 1.e-3, 1.e-8")
    d.rep.approx(f"step {s.name!r}: CalculiX's force criterion relative to the step's largest "
                 f"applied load ({q:.4g} N; msfe: the load carried) instead of the average "
                 f"nodal force: largest residual <= {o.rtol:g} x {q:.4g} N, after 9 iterations "
                 f"{rp:g} x; "
                 + (f"correction criterion {cn:g}" if o.dtol is not None else
                    "no correction criterion (C_n = 1e30), as msfe's")
                 + " (*CONTROLS, PARAMETERS=FIELD)")
    if o.late_iters != 9:
        d.rep.approx(f"late_iters = {o.late_iters}: CalculiX switches to R_p after its own "
                     "I_P = 9 iterations")


def _hold_lines(d: _Deck) -> list[str]:
    if not d.opt.hold_first_step:
        return []
    out = []
    t1 = d.m.steps[0].t_end
    name = d.names("amplitude", "MSFE_HOLD")
    d.hold_amp = (name, t1)
    for rp_name, dofs in d.opt.hold_first_step.items():
        key = f"rp:{rp_name}"
        if key not in d.rep.node_ids:
            raise ExportError(f"hold_first_step: no reference point {rp_name!r}")
        rp = next(r for r in d.m.reference_points if r.name == rp_name)
        taken = {p.dof for p in rp.prescribed}
        for dof, v in dofs.items():
            if dof in taken:
                raise ExportError(f"hold_first_step: {rp_name}.{dof} is already prescribed")
            k = RP_DOF[dof]
            out += [f"*BOUNDARY, AMPLITUDE={name}", f"{d.rep.node_ids[key]}, {k}, {k}, {num(v)}"]
    d.rep.approx("first step: reference-point DOFs " + ", ".join(
        f"{r}.{dof} = {v:g}" for r, dd in d.opt.hold_first_step.items() for dof, v in dd.items())
        + " held by displacement/rotation (light contact), released from the second step on")
    return out


def _op_new(bc_lines: list[str]) -> list[str]:
    """The BCs again, the first card with OP=NEW (it removes every earlier BC; the
    following cards of the step add to it, in Abaqus and CalculiX alike)."""
    out, first = [], True
    for ln in bc_lines:
        if first and ln.startswith("*BOUNDARY"):
            ln, first = ln.replace("*BOUNDARY", "*BOUNDARY, OP=NEW", 1), False
        out.append(ln)
    return out


def write_inp(model: Model, path, options: InpOptions | None = None) -> ExportReport:
    """Write `model` as an Abaqus (or CalculiX-flavoured) input deck and its JSON sidecar
    (PATH.json); returns the report."""
    opt = options or InpOptions()
    path = Path(path)
    check_known_features(model, "Abaqus writer")
    d = _Deck(model, opt, path)
    _extra_nodes(d)
    body_start = len(d.out)  # amplitudes are named before loads refer to them
    _amplitudes(d)
    amp_lines = d.out[body_start:]
    d.out = d.out[:body_start]
    _nodes(d)
    _elements(d)
    _sets(d)
    _surfaces(d)
    _materials(d)
    _initial_ratio(d)
    _frpve_initial_sdv(d)
    _reference_points(d)
    _interactions(d)
    if d.fixed_ends:
        d.w("*NSET, NSET=SPRING_FIXED_ENDS", id_lines(d.fixed_ends))
    if d.dashpot_ground:
        d.w("*NSET, NSET=DASHPOT_GROUND", id_lines(d.dashpot_ground))
        d.bc_lines += ["*BOUNDARY", "DASHPOT_GROUND, 1, 3"]
        d.print_sets.append("DASHPOT_GROUND")
    if d.dynamic:
        d.rep.approx(f"CalculiX *DYNAMIC steps need mass: every block has density {CCX_DENSITY:g} "
                     f"t/mm^3 (water), the reference points none; HHT alpha = {CCX_ALPHA:g} "
                     "damps the inertial modes; the first step stays *STATIC (undamped): as a "
                     "first step, ccx 2.20's *DYNAMIC left the model at rest under its loads")
    nlgeom = _nlgeom(d)
    if nlgeom and any(b.material == "linear_elastic" for b in model.blocks):
        d.rep.approx("linear_elastic under NLGEOM: Abaqus/CalculiX use a finite-rotation "
                     "(co-rotated) small-strain law where msfe's is purely linear")
    _boundary(d)
    _loads(d, nlgeom)
    d.w(*amp_lines)
    _steps(d, nlgeom)
    head = [f"** msfe export ({d.rep.target}) of model {model.name!r}",
            "** units: mm, N, MPa, s (moments N mm); global frame = msfe's (tibial FEA frame "
            "for knee models)",
            f"** source loads: {opt.source or 'the model itself'}",
            "** node ids: msfe node i = deck node i + 1; extra nodes: "
            + ", ".join(f"{k} = {v}" for k, v in d.rep.node_ids.items())]
    if d.rep.approximations:
        head.append("** APPROXIMATIONS for this target:")
        head += [f"**  - {a}" for a in d.rep.approximations]
    title = f"msfe {model.name} ({d.rep.target})"
    text = "\n".join(["*HEADING", title, *head, *d.out]) + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    d.rep.counts.update(nodes=d.next_node - 1, lines=text.count("\n"))
    from msfe.export.sidecar import write_sidecar

    write_sidecar(d.rep, source=opt.source)
    return d.rep
