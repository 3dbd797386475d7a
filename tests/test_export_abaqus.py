"""Abaqus / CalculiX decks read back: meshio for the mesh, a keyword parser for the rest."""

import json

import meshio
import numpy as np
import pytest

from msfe.export.abaqus import CROSS_PAIRS, InpOptions, dashpot_cross, spring_table, write_inp
from msfe.export.deck import ExportError, num
from msfe.export.sidecar import write_sidecar
from msfe.fe import hex8
from msfe.fe.contact import Contact, RigidPlane
from msfe.fe.mesh import structured_box
from msfe.fe.model import (
    Amplitude,
    Block,
    Model,
    NodalForce,
    Prescribed,
    Pressure,
    ReferencePoint,
    RPLoad,
    RPPrescribed,
    Step,
    Traction,
    ramp,
)
from msfe.fe.springs import Fixed, Node, RPPoint, Spring, Springs, spring_force
from msfe.verification.contact_models import combine

# Abaqus Analysis User's Guide, C3D8 face definitions (1-based element node numbers)
ABAQUS_FACES = {1: (1, 2, 3, 4), 2: (5, 8, 7, 6), 3: (1, 5, 6, 2), 4: (2, 6, 7, 3),
                5: (3, 7, 8, 4), 6: (4, 8, 5, 1)}


def parse_inp(text: str) -> list[tuple[str, dict, list[list[str]]]]:
    """Keyword blocks: (KEYWORD, {PARAM: value}, data lines split at commas)."""
    out = []
    for line in text.splitlines():
        if line.startswith("**"):
            continue
        if line.startswith("*"):
            parts = [p.strip() for p in line[1:].split(",")]
            params = {}
            for p in parts[1:]:
                k, _, v = p.partition("=")
                params[k.strip().upper()] = v.strip()
            out.append((parts[0].upper(), params, []))
        elif out:
            out[-1][2].append([x.strip() for x in line.split(",")])
    return out


def blocks(parsed, kw):
    return [b for b in parsed if b[0] == kw]


def sample_model():
    bot = structured_box(3, 2, 2, size=(3.0, 2.0, 1.0))
    top = structured_box(2, 2, 1, size=(2.0, 2.0, 0.5), origin=(0.5, 0.0, 1.05))
    mesh = combine({"bot": bot, "top": top})
    amp = Amplitude([0.0, 0.5, 1.0, 2.0], [0.0, 0.3, 1.0, 0.8], "gait")
    rp = ReferencePoint("femur", (1.5, 1.0, 3.0), tie=["top.zmax"],
                        loads=[RPLoad("uz", -100.0, amp), RPLoad("ry", 250.0, amp),
                               RPLoad("ux"), RPLoad("uy"), RPLoad("rz")],
                        prescribed=[RPPrescribed("rx", 0.1, ramp(0.0, 1.0, "flex"))],
                        points={"acl": (1.0, 1.0, 2.0)})
    springs = Springs("ligaments", [
        Spring(RPPoint("femur", "acl"), Fixed((1.0, 1.0, -1.0)), k=306.0, prestrain=0.03,
               tension_only=True, name="ACL"),
        Spring(Node(0), Fixed((-1.0, 0.0, 0.0)), k=5.0, name="plain")])
    model = Model(
        mesh,
        [Block("tibia", "bot", "neo_hookean", {"E": 10.0, "nu": 0.3},
               permeability={"law": "strain_dependent", "k0": 2e-3, "M": 5.0}),
         Block("femur", "top", "linear_elastic", {"E": 20.0, "nu": 0.2})],
        prescribed=[Prescribed("bot.zmin", d) for d in ("ux", "uy", "uz")]
        + [Prescribed("bot.xmax", "p")],
        nodal_forces=[NodalForce("bot.xmin", "ux", 0.5, amp)],
        pressures=[Pressure("top.ymax", 0.2, ramp(0.0, 1.0, "press"))],
        tractions=[Traction("bot.ymin", (0.0, 0.1, 0.0))],
        steps=[Step("contact", 1.0, 0.1), Step("stance", 2.0, 0.05)],
        reference_points=[rp],
        interactions=[springs, Contact("tf", slave="top.zmin", master="bot.zmax")],
        name="sample")
    return model


def test_msfe_faces_are_abaqus_s1_to_s6():
    for f in range(6):
        assert set(hex8.FACES[f] + 1) == set(ABAQUS_FACES[f + 1])


def test_deck_reads_back(tmp_path):
    model = sample_model()
    rep = write_inp(model, tmp_path / "m.inp")
    mesh = model.mesh
    # meshio knows neither C3D8P nor SPRINGA: read a copy with their geometric twins
    text = (tmp_path / "m.inp").read_text()
    (tmp_path / "mesh.inp").write_text(text.replace("TYPE=C3D8P", "TYPE=C3D8")
                                       .replace("TYPE=SPRINGA", "TYPE=T3D2"))
    m = meshio.read(tmp_path / "mesh.inp")
    X = m.points[: mesh.n_nodes]
    assert np.allclose(X, mesh.nodes, atol=1e-9)
    hexes = np.vstack([c.data for c in m.cells if c.type == "hexahedron"])
    assert np.array_equal(hexes, mesh.elements)
    assert np.array_equal(np.sort(m.point_sets["top_zmax"]), np.sort(mesh.node_sets["top.zmax"]))
    P = parse_inp((tmp_path / "m.inp").read_text())
    # element types: poroelastic block C3D8P, solid block C3D8
    types = {b[1]["ELSET"]: b[1]["TYPE"] for b in blocks(P, "ELEMENT")}
    assert types["BLOCK_tibia"] == "C3D8P" and types["BLOCK_femur"] == "C3D8"
    # surfaces: element + S label reproduce the msfe faces
    surf = {b[1]["NAME"]: b[2] for b in blocks(P, "SURFACE")}
    rows = surf["top_zmin"]
    got = np.array([[int(r[0]) - 1, int(r[1][1:]) - 1] for r in rows])
    assert np.array_equal(got, mesh.surfaces["top.zmin"])
    # amplitudes: the gait table, in total time
    amps = {b[1]["NAME"]: b for b in blocks(P, "AMPLITUDE")}
    assert amps["gait"][1]["TIME"] == "TOTAL TIME"
    vals = np.array([float(v) for r in amps["gait"][2] for v in r]).reshape(-1, 2)
    assert np.allclose(vals, [[0, 0], [0.5, 0.3], [1, 1], [2, 0.8]])
    # reference-point loads and prescribed flexion on the RP node, DOFs 4-6 for rotations
    ref = rep.node_ids["rp:femur"]
    cl = [(b[1].get("AMPLITUDE"), r) for b in blocks(P, "CLOAD") for r in b[2]]
    assert ("gait", [str(ref), "3", num(-100.0)]) in cl
    assert ("gait", [str(ref), "5", num(250.0)]) in cl
    bc = [(b[1].get("AMPLITUDE"), r) for b in blocks(P, "BOUNDARY") for r in b[2]]
    assert ("flex", [str(ref), "4", "4", num(0.1)]) in bc
    assert (None, ["bot_xmax", "8", "8"]) in bc  # drained face: pore pressure DOF 8
    # the kinematic coupling ties the bone nodes and the ligament attachment to the RP
    cp = blocks(P, "COUPLING")[0]
    assert cp[1]["REF NODE"] == str(ref)
    nsets = {b[1]["NSET"]: [int(v) for r in b[2] for v in r if v] for b in blocks(P, "NSET")}
    tied = set(nsets["RP_femur_TIED"])
    assert tied == set(mesh.node_sets["top.zmax"] + 1) | {rep.node_ids["rp:femur:acl"]}
    # dead traction as consistent nodal forces: they sum to traction x area (2 x 1 face)
    fy = [float(r[2]) for b in blocks(P, "CLOAD") if b[1].get("AMPLITUDE") == "MSFE_STEP"
          for r in b[2] if r[1] == "2"]
    assert np.isclose(sum(fy), 0.1 * 3.0 * 1.0)
    # steps: consolidation for a poroelastic model, loads only in the first step
    steps = blocks(P, "STEP")
    assert len(steps) == 2 and all(s[1]["NLGEOM"] == "YES" for s in steps)
    soils = blocks(P, "SOILS")
    assert len(soils) == 2 and [float(v) for v in soils[1][2][0][:2]] == [0.05, 1.0]
    # no increment above the step's dt (msfe's rule; the period let ccx skip load peaks)
    assert [float(s[2][0][3]) for s in soils] == [0.1, 0.05]
    assert "POR" in (tmp_path / "m.inp").read_text()
    # permeability table: k / gamma_w is k0 J^M at 1 + e = J (1 + e0)
    perm = blocks(P, "PERMEABILITY")[0]
    gw = float(perm[1]["SPECIFIC"])
    k, e = np.array([[float(x) for x in r] for r in perm[2]]).T
    J = (1 + e) / (1 + 4.0)
    assert np.allclose(k / gw, 2e-3 * J**5.0, rtol=1e-9)
    # contact: surface to surface, slave first
    cpair = blocks(P, "CONTACT PAIR")[0]
    assert cpair[1]["TYPE"] == "SURFACE TO SURFACE" and cpair[2][0] == ["top_zmin", "bot_zmax"]
    # approximations listed in the deck and the sidecar
    side = write_sidecar(rep, source="loads.h5")
    data = json.loads(side.read_text())
    assert data["node_ids"]["rp:femur"] == ref and data["source_loadhistory"] == "loads.h5"
    assert any("neo-Hookean" in a for a in data["approximations"])


def test_spring_table_reproduces_msfe_law():
    L, k, ps = 20.0, 306.0, 0.03
    tab = spring_table(k, L, ps, True, 0.0, 1.0)
    L0 = L / (1 + ps)
    d = np.linspace(-0.9 * L, 0.9 * L, 41)  # elongation from the initial length
    ref, _ = spring_force(d + L - L0, L0, k, True, 0.0)
    assert np.allclose(np.interp(d, tab[:, 1], tab[:, 0]), ref, atol=1e-9)
    sm = spring_table(k, L, ps, True, 0.05, 1.0)
    ref_s, _ = spring_force(d + L - L0, L0, k, True, 0.05)
    assert np.max(np.abs(np.interp(d, sm[:, 1], sm[:, 0]) - ref_s)) < 0.01 * k * 0.05 * L0


def test_calculix_flavour(tmp_path):
    model = sample_model()
    rep = write_inp(model, tmp_path / "c.inp", InpOptions(flavour="calculix"))
    text = (tmp_path / "c.inp").read_text()
    P = parse_inp(text)
    assert {b[1]["TYPE"] for b in blocks(P, "ELEMENT")} == {"C3D8", "SPRINGA"}
    assert not blocks(P, "SOILS") and len(blocks(P, "STATIC")) == 2
    assert not blocks(P, "PERMEABILITY")
    sb = blocks(P, "SURFACE BEHAVIOR")[0]
    assert sb[1]["PRESSURE-OVERCLOSURE"] == "LINEAR" and float(sb[2][0][0]) > 0
    for b in blocks(P, "SPRING"):  # every table number has a decimal point
        for r in b[2]:
            assert all("." in v for v in r if v)
    assert any("pore-pressure" in a for a in rep.approximations)
    assert "8, 8" not in text  # no pore-pressure DOF


def test_frpve_user_material(tmp_path):
    mesh = structured_box(2, 2, 2)
    mesh.node_fields.update(depth=1 - mesh.nodes[:, 2], normal=np.tile([0, 0, 1.0], (mesh.n_nodes, 1)),
                            split_line=np.tile([1.0, 0, 0], (mesh.n_nodes, 1)))
    par = {"E_m": 0.3, "nu_m": 0.42, "E0": 4.0, "E_eps": 1000.0, "eta": 1000.0, "D": 12.0}
    model = Model(mesh, [Block("cart", "all", "frpve", par, {"law": "constant", "k0": 3e-3})],
                  prescribed=[Prescribed("zmin", "uz")], steps=[Step("s", 1.0, 0.1)])
    write_inp(model, tmp_path / "f.inp")
    text = (tmp_path / "f.inp").read_text()
    assert "NEEDS THE USER'S OWN UMAT" in text
    P = parse_inp(text)
    um = blocks(P, "USER MATERIAL")[0]
    consts = [float(v) for r in um[2] for v in r]
    assert int(um[1]["CONSTANTS"]) == len(consts) == 12
    assert consts[:6] == [0.3, 0.42, 4.0, 1000.0, 1000.0, 12.0]
    nsdv = int(blocks(P, "DEPVAR")[0][2][0][0])
    ic = blocks(P, "INITIAL CONDITIONS")[0]
    row = [float(v) for r in ic[2][:3] for v in r]  # id + 7 values, then 8 a line
    assert len(row) == 1 + nsdv and row[0] == 1.0
    assert row[-10 + 1:-10 + 4] == [0.0, 0.0, 1.0]  # element-averaged normal
    rep = write_inp(model, tmp_path / "c.inp", InpOptions(flavour="calculix"))
    cc = parse_inp((tmp_path / "c.inp").read_text())
    assert not blocks(cc, "USER MATERIAL")
    mu, K = 0.3 / (2 * 1.42), 0.3 / (3 * (1 - 0.84))  # the matrix (equilibrium state)
    assert np.allclose([float(v) for v in blocks(cc, "HYPERELASTIC")[0][2][0]], [mu / 2, 2 / K])
    assert any("fibril network is omitted" in a for a in rep.approximations)


def test_refusals(tmp_path):
    mesh = structured_box(1, 1, 1)
    base = dict(prescribed=[Prescribed("zmin", "uz")], steps=[Step("s", 1.0, 0.5)])
    blk = [Block("b", "all", "linear_elastic", {"E": 1.0, "nu": 0.3})]
    plane = Contact("p", slave="zmin", master=RigidPlane((0, 0, 0), (0, 0, 1)))
    with pytest.raises(ExportError, match="RigidPlane"):
        write_inp(Model(mesh, blk, interactions=[plane], **base), tmp_path / "a.inp")

    class Glue:
        name = "glue"
    with pytest.raises(ExportError, match="Glue"):
        write_inp(Model(mesh, blk, interactions=[Glue()], **base), tmp_path / "b.inp")
    from dataclasses import dataclass, field

    @dataclass
    class FutureModel(Model):
        body_loads: list = field(default_factory=list)
    future = FutureModel(mesh, blk, body_loads=["gravity"], **base)
    with pytest.raises(ExportError, match="body_loads"):
        write_inp(future, tmp_path / "f.inp")
    with pytest.raises(ExportError, match="no block"):
        write_inp(Model(mesh, [Block("b", [], "linear_elastic", {"E": 1.0, "nu": 0.3})], **base),
                  tmp_path / "c.inp")


def _cross_damping(pos, dirs, c):
    """Damping matrix (6x6, about the origin) of dashpots c_i along fixed unit directions
    d_i at points r_i of a rigid body: f = -c (d . v) d with v = u + w x r."""
    C = np.zeros((6, 6))
    for r, d, ci in zip(pos, dirs, c, strict=True):
        g = np.concatenate([d, np.cross(r, d)])  # d . (u + w x r) = d . u + (r x d) . w
        C += ci * np.outer(g, g)
    return C


def test_dashpot_cross_reproduces_the_rp_damping():
    """The cross of dashpots written for an RPDamping has the asked translational and
    rotational damping and no translation-rotation coupling, checked on the 6x6 damping
    matrix assembled from the dashpots themselves; anisotropic coefficients too, and the
    cases without a dashpot form are refused or reported."""
    for c in ((1.0, 1.0, 1.0, 1000.0, 1000.0, 1000.0), (1.0, 2.0, 3.0, 100.0, 250.0, 150.0)):
        L, cab, got = dashpot_cross(c)
        assert np.allclose(got, c, rtol=1e-12) and L == pytest.approx(np.sqrt(sum(c[3:]) / sum(c[:3])))
        assert cab.min() >= 0.0
        pos, dirs, cc = [], [], []
        for (a, b), ci in zip(CROSS_PAIRS, cab, strict=True):
            for sgn in (1.0, -1.0):
                pos.append(sgn * L * np.eye(3)[a])
                dirs.append(np.eye(3)[b])
                cc.append(ci)
        C = _cross_damping(pos, dirs, cc)
        assert np.allclose(C, np.diag(c), atol=1e-12 * max(c))
    assert np.allclose(dashpot_cross((1.0,) * 3 + (1000.0,) * 3)[1], 0.25)
    # translation along x needs dashpots along x, which also damp rotation about y and z:
    # with little damping asked there, no exact non-negative cross (the closest is written
    # and reported, test below)
    L, cab, got = dashpot_cross((10.0, 0.1, 0.1, 100.0, 0.1, 0.1))
    assert cab.min() >= 0.0 and not np.allclose(got, (10.0, 0.1, 0.1, 100.0, 0.1, 0.1), rtol=0.1)
    with pytest.raises(ExportError, match="rotational damping without translational"):
        dashpot_cross((0.0, 0.0, 0.0, 1.0, 1.0, 1.0))


def test_rp_damping_in_the_decks(tmp_path):
    """RPDamping: DASHPOTA elements to fixed far nodes, the cross nodes in the RP's
    coupling; CalculiX gets *DYNAMIC steps (not the first) with densities and energy output,
    Abaqus keeps its procedures and says what it did not check."""
    from msfe.fe.stabilize import RPDamping

    model = sample_model()
    model.interactions.append(RPDamping("femur_damping", "femur", (1.0, 1.0, 1.0, 1000.0, 1000.0,
                                                                    1000.0)))
    model.steps.append(Step("more", 3.0, 0.5))
    rep = write_inp(model, tmp_path / "c.inp", InpOptions(flavour="calculix"))
    P = parse_inp((tmp_path / "c.inp").read_text())
    dash = [r for b in blocks(P, "ELEMENT") if b[1]["TYPE"] == "DASHPOTA" for r in b[2]]
    assert len(dash) == 12
    ground = {int(r[2]) for r in dash}
    fixed = {b[2][0][0] for b in blocks(P, "NSET") if b[1]["NSET"] == "DASHPOT_GROUND"}
    assert fixed and len(ground) == 12
    cross = {rep.node_ids[f"rp:femur:cross{k}"] for k in range(6)}
    assert {int(r[1]) for r in dash} == cross
    tied = [b for b in blocks(P, "NSET") if b[1]["NSET"] == "RP_femur_TIED"][0]
    assert cross <= {int(v) for r in tied[2] for v in r if v}
    assert [float(b[2][1][0]) for b in blocks(P, "DASHPOT")] == [0.25]
    assert [b[0] for b in P if b[0] in ("STATIC", "DYNAMIC")] == ["STATIC", "DYNAMIC", "DYNAMIC"]
    assert float(blocks(P, "DYNAMIC")[0][1]["ALPHA"]) == -0.3
    assert len(blocks(P, "DENSITY")) == len(model.blocks)
    assert blocks(P, "EL FILE")[0][2][0] == ["S", "E", "ENER"]
    assert any("*DYNAMIC" in a for a in rep.approximations)
    rep = write_inp(model, tmp_path / "a.inp")
    P = parse_inp((tmp_path / "a.inp").read_text())
    assert not blocks(P, "DYNAMIC") and not blocks(P, "DENSITY") and blocks(P, "DASHPOT")
    assert any("not checked here without Abaqus" in a for a in rep.approximations)
    # translation only: three dashpots on the RP node itself, no cross
    model.interactions[-1] = RPDamping("femur_damping", "femur", (2.0, 0.0, 1.0, 0.0, 0.0, 0.0))
    rep = write_inp(model, tmp_path / "t.inp", InpOptions(flavour="calculix"))
    P = parse_inp((tmp_path / "t.inp").read_text())
    dash = [r for b in blocks(P, "ELEMENT") if b[1]["TYPE"] == "DASHPOTA" for r in b[2]]
    assert [int(r[1]) for r in dash] == [rep.node_ids["rp:femur"]] * 2
    assert "rp:femur:cross0" not in rep.node_ids


WILSON = {"E0": 4.0, "E_eps": 1000.0, "eta": 1000.0, "D": 12.0, "matrix": "wilson2006",
          "G_m": 0.7, "rho_c": 0.2, "n_f_surface": 0.8, "n_f_slope": -0.15}


def wilson_model(params):
    mesh = structured_box(2, 2, 2)
    mesh.node_fields.update(depth=1 - mesh.nodes[:, 2], normal=np.tile([0, 0, 1.0], (mesh.n_nodes, 1)),
                            split_line=np.tile([1.0, 0, 0], (mesh.n_nodes, 1)))
    return Model(mesh, [Block("cart", "all", "frpve", params, {"law": "constant", "k0": 3e-3})],
                 prescribed=[Prescribed("zmin", "uz")], steps=[Step("s", 1.0, 0.1)])


def _matrix_at_identity(G, ns0):
    """(shear, bulk modulus) of the solver's own Wilson tangent at F = I."""
    from msfe.fe.materials import wilson_matrix

    s, c = np.zeros(6), np.zeros((6, 6))
    wilson_matrix.point(np.eye(3), G, ns0, s, c)
    assert np.allclose(s, 0.0, atol=1e-14)
    return c[3, 3], c[0, 1] + 2.0 / 3.0 * c[3, 3]


def test_frpve_wilson_matrix_user_material_and_calculix_equivalent(tmp_path):
    write_inp(wilson_model(WILSON), tmp_path / "w.inp")
    text = (tmp_path / "w.inp").read_text()
    assert "** MATRIX: wilson2006" in text
    assert "** CONSTANTS: G_m, rho_c, n_f_surface, n_f_slope, E0," in text
    um = blocks(parse_inp(text), "USER MATERIAL")[0]
    consts = [float(v) for r in um[2] for v in r]
    assert int(um[1]["CONSTANTS"]) == len(consts) == 15
    assert consts[:8] == [0.7, 0.2, 0.8, -0.15, 4.0, 1000.0, 1000.0, 12.0]
    assert consts[-2:] == [0.0, 1.0]  # cartilage, wilson2006
    # CalculiX: one material per block cannot follow n_f(z): refused with the fix
    with pytest.raises(ExportError, match="n_f_slope = 0"):
        write_inp(wilson_model(WILSON), tmp_path / "c.inp", InpOptions(flavour="calculix"))
    uniform = {**WILSON, "n_f_slope": 0.0}
    ns0 = 1 - 0.8
    mu, K = _matrix_at_identity(0.7 * ns0 * (1 - 0.2), ns0)
    assert mu / K == pytest.approx(3 * (1 - 2 * 0.1) / (2 * (1 + 0.1)))  # nu = n_s0 / 2
    for state in ("equilibrium", "instantaneous"):
        rep = write_inp(wilson_model(uniform), tmp_path / f"{state}.inp",
                        InpOptions(flavour="calculix", ccx_state=state))
        cc = parse_inp((tmp_path / f"{state}.inp").read_text())
        assert not blocks(cc, "USER MATERIAL")
        C10, D1 = (float(v) for v in blocks(cc, "HYPERELASTIC")[0][2][0])
        # drained: the matrix's own small-strain moduli; undrained: its shear modulus, nu 0.49
        K_ref = K if state == "equilibrium" else 2 * mu * 1.49 / (3 * (1 - 0.98))
        assert C10 == pytest.approx(mu / 2, rel=1e-5) and D1 == pytest.approx(2 / K_ref, rel=1e-5)
        assert any("wilson2006" in a and "fibril network is omitted" in a
                   for a in rep.approximations)


def test_wilson_block_sizes_the_contact_penalty_from_its_matrix(tmp_path):
    bot = structured_box(2, 2, 1, size=(2.0, 2.0, 1.0))
    top = structured_box(2, 2, 1, size=(2.0, 2.0, 1.0), origin=(0.0, 0.0, 1.0))
    mesh = combine({"bot": bot, "top": top})
    mesh.node_fields.update(depth=np.zeros(mesh.n_nodes),
                            normal=np.tile([0, 0, 1.0], (mesh.n_nodes, 1)),
                            split_line=np.tile([1.0, 0, 0], (mesh.n_nodes, 1)))
    # the Wilson matrix (n_s0 = 0.2) as an elastic solid, E and nu from the solver's
    # tangent at F = I, must give the same CalculiX penalty (factor x M / h)
    mu, K = _matrix_at_identity(0.7 * 0.2 * (1 - 0.2), 0.2)
    E, nu = 9 * K * mu / (3 * K + mu), (3 * K - 2 * mu) / (2 * (3 * K + mu))
    found = {}
    for name, blk in (("wilson", Block("top", "top", "frpve", {**WILSON, "n_f_slope": 0.0})),
                      ("elastic", Block("top", "top", "linear_elastic", {"E": E, "nu": nu}))):
        m = Model(mesh, [Block("bot", "bot", "linear_elastic", {"E": 1.0, "nu": 0.3}), blk],
                  interactions=[Contact("tf", slave="top.zmin", master="bot.zmax")],
                  prescribed=[Prescribed("bot.zmin", "uz")], steps=[Step("s", 1.0, 0.5)])
        write_inp(m, tmp_path / f"{name}.inp", InpOptions(flavour="calculix"))
        sb = blocks(parse_inp((tmp_path / f"{name}.inp").read_text()), "SURFACE BEHAVIOR")[0]
        found[name] = float(sb[2][0][0])
    assert found["wilson"] == pytest.approx(found["elastic"], rel=1e-6) and found["wilson"] > 0
