"""CalculiX runs of msfe-exported decks: Hertz (sphere, cylinder) and two cartilage layers.

They skip (with the reason) only when `ccx` is not on PATH; .ci/run installs calculix-ccx.
"""

import numpy as np
import pytest

from msfe.export.abaqus import InpOptions, write_inp
from msfe.export.ccx import (
    ccx_executable,
    contact_pressure,
    dat_total_force,
    read_dat,
    read_frd,
    run_ccx,
)
from msfe.export.deck import nodal_areas
from msfe.fe.contact import Contact
from msfe.fe.mesh import structured_box
from msfe.fe.model import Block, Model, Prescribed, ReferencePoint, RPLoad, RPPrescribed, Step, ramp
from msfe.verification.cases.v10_hertz import moment_radius
from msfe.verification.contact_models import _grading, combine, cylinder_quarter_slab, sphere_octant

pytestmark = pytest.mark.skipif(ccx_executable() is None,
                                reason="CalculiX (ccx) not on PATH: apt-get install calculix-ccx")

E, NU, E_FLAT = 10.0, 0.3, 1.0e4  # MPa: elastic body on a near-rigid (1000x) flat
TOL = 0.03


def _e_star():
    return 1.0 / ((1 - NU**2) / E + (1 - NU**2) / E_FLAT)


def _run(model, tmp_path, name, **opt):
    rep = write_inp(model, tmp_path / f"{name}.inp", InpOptions(flavour="calculix", **opt))
    run = run_ccx(tmp_path / f"{name}.inp")
    assert run.returncode == 0 and not run.problems, (run.problems, run.log[-2000:])
    return rep, run, read_frd(run.frd), read_dat(run.dat)


def _slave_pressure(mesh, surface, frd):
    ids, p = contact_pressure(frd)
    pm = dict(zip(ids - 1, p, strict=True))
    nodes, area = nodal_areas(mesh, surface)
    return nodes, area, np.array([pm.get(k, 0.0) for k in nodes])


def test_hertz_sphere_on_near_rigid_flat(tmp_path):
    R, delta = 10.0, 0.1
    sph = sphere_octant(R, 6, 6, 0.3)
    g = _grading(8, 0.3 / 4.0)
    flat = structured_box(8, 8, 4, size=(4.0, 4.0, 2.0), origin=(0, 0, -R - 2.0),
                          grading={0: g, 1: g})
    mesh = combine({"sphere": sph, "flat": flat})
    pres = [Prescribed("sphere.xmin", "ux"), Prescribed("sphere.ymin", "uy"),
            Prescribed("sphere.top", "uz", -delta, ramp(0, 1)), Prescribed("flat.xmin", "ux"),
            Prescribed("flat.ymin", "uy")] + [Prescribed("flat.zmin", d) for d in ("ux", "uy", "uz")]
    model = Model(mesh, [Block("sphere", "sphere", "linear_elastic", {"E": E, "nu": NU}),
                         Block("flat", "flat", "linear_elastic", {"E": E_FLAT, "nu": NU})],
                  prescribed=pres, steps=[Step("press", 1.0, 0.25)],
                  interactions=[Contact("c", slave="sphere.sphere", master="flat.zmax")])
    rep, run, frd, dat = _run(model, tmp_path, "sphere", contact_type="node")
    P = 4 * abs(dat_total_force(dat, rep.names["flat.zmin"])[2])  # octant -> full sphere
    a_h = (3 * P * R / (4 * _e_star())) ** (1 / 3)
    p_h = 3 * P / (2 * np.pi * a_h**2)
    nodes, area, p = _slave_pressure(mesh, "sphere.sphere", frd)
    X = mesh.nodes[nodes]
    a = moment_radius(np.hypot(X[:, 0], X[:, 1]), p * area, 3)
    print(f"sphere: P {P:.4g} N, p0 {p.max():.4g} vs {p_h:.4g} MPa, a {a:.4g} vs {a_h:.4g} mm")
    assert abs(p.max() / p_h - 1) < TOL, (p.max(), p_h)
    assert abs(a / a_h - 1) < TOL, (a, a_h)
    assert abs(4 * np.sum(p * area) / P - 1) < 0.05  # pressures carry the load


def test_hertz_cylinder_plane_strain(tmp_path):
    R, delta, t = 10.0, 0.05, 0.5
    cyl = cylinder_quarter_slab(R, 10, 10, 0.12, t, up=False, centre=(0.0, R))
    g = _grading(16, 0.12 / 3.0)
    flat = structured_box(16, 4, 1, size=(3.0, 2.0, t), origin=(0, -2.0, 0), grading={0: g})
    mesh = combine({"cyl": cyl, "flat": flat})
    pres = [Prescribed("cyl.xmin", "ux"), Prescribed("cyl.flat", "uy", -delta, ramp(0, 1)),
            Prescribed("flat.xmin", "ux"), Prescribed("flat.ymin", "ux"), Prescribed("flat.ymin", "uy"),
            Prescribed("cyl", "uz"), Prescribed("flat", "uz")]  # plane strain
    model = Model(mesh, [Block("cyl", "cyl", "linear_elastic", {"E": E, "nu": NU}),
                         Block("flat", "flat", "linear_elastic", {"E": E_FLAT, "nu": NU})],
                  prescribed=pres, steps=[Step("press", 1.0, 0.25)],
                  interactions=[Contact("c", slave="cyl.arc", master="flat.ymax")])
    rep, run, frd, dat = _run(model, tmp_path, "cylinder", contact_type="node")
    P = 2 * abs(dat_total_force(dat, rep.names["flat.ymin"])[1]) / t  # per unit length
    b_h = np.sqrt(4 * P * R / (np.pi * _e_star()))
    p_h = 2 * P / (np.pi * b_h)
    nodes, area, p = _slave_pressure(mesh, "cyl.arc", frd)
    b = moment_radius(mesh.nodes[nodes, 0], p * area, 2)
    print(f"cylinder: P {P:.4g} N/mm, p0 {p.max():.4g} vs {p_h:.4g} MPa, b {b:.4g} vs {b_h:.4g} mm")
    assert abs(p.max() / p_h - 1) < TOL, (p.max(), p_h)
    assert abs(b / b_h - 1) < TOL, (b, b_h)


def two_layers(load=1000.0):
    """Curved femoral-like layer (a cylindrical shell cap, its top tied to a reference
    point loaded by `load` N downward) on a flat tibial-like layer fixed at its bottom."""
    tib = structured_box(14, 14, 2, size=(36.0, 36.0, 2.0), origin=(-18.0, -18.0, -2.0))
    fem = structured_box(12, 12, 2, size=(28.0, 28.0, 2.0), origin=(-14.0, -14.0, 0.0))
    Rc = 60.0  # curve the upper layer: z -> z + x^2 / (2 Rc) + a small gap
    X = fem.nodes
    # start 0.05 mm overclosed at the centre: a load-controlled body needs contact
    # stiffness from the first iteration (ccx finds no equilibrium from a gap)
    X[:, 2] += (X[:, 0] ** 2 + X[:, 1] ** 2) / (2 * Rc) - 0.05
    mesh = combine({"tib": tib, "fem": fem})
    # frictionless contact gives no stiffness in x, y and about z: those are held
    rp = ReferencePoint("femur", (0.0, 0.0, 10.0), tie=["fem.zmax"],
                        loads=[RPLoad("uz", -load, ramp(0, 1)), RPLoad("rx", 0.0),
                               RPLoad("ry", 0.0)],
                        prescribed=[RPPrescribed(d, 0.0) for d in ("ux", "uy", "rz")])
    pres = [Prescribed("tib.zmin", d) for d in ("ux", "uy", "uz")]
    mat = {"E": 30.0, "nu": 0.4}
    model = Model(mesh, [Block("tib", "tib", "linear_elastic", mat),
                         Block("fem", "fem", "linear_elastic", mat)],
                  prescribed=pres, steps=[Step("load", 1.0, 0.2)], reference_points=[rp],
                  interactions=[Contact("tf", slave="fem.zmin", master="tib.zmax")])
    return model


def test_two_layers_reaction_balances_load(tmp_path):
    model = two_layers()
    # SURFACE TO SURFACE: ccx's NODE TO SURFACE does not converge for this load-controlled
    # body with free rotations
    rep, run, frd, dat = _run(model, tmp_path, "layers", nlgeom=False)
    F = dat_total_force(dat, rep.names["tib.zmin"])
    assert abs(F[2] / 1000.0 - 1) < 1e-3, F
    assert np.hypot(F[0], F[1]) < 1e-3 * 1000.0
    nodes, area, p = _slave_pressure(model.mesh, "fem.zmin", frd)
    # the contact is closed where the layers first touch (ccx's SURFACE TO SURFACE nodal
    # CPRESS is extrapolated from the faces' integration points: not summed here)
    centre = np.argmin(np.linalg.norm(model.mesh.nodes[nodes, :2], axis=1))
    assert p[centre] > 1.0


def test_calculix_takes_every_card(tmp_path):
    """The full-featured sample deck (RP couplings with moments and a prescribed rotation,
    SPRINGA tables, contact, tractions, two steps): ccx reads every card and parameter."""
    from test_export_abaqus import sample_model

    model = sample_model()
    write_inp(model, tmp_path / "s.inp", InpOptions(flavour="calculix"))
    run = run_ccx(tmp_path / "s.inp", timeout=120)
    bad = [p for p in run.problems if "cutback" not in p and "increment size" not in p]
    assert not bad, bad
    assert "reading" not in run.log.lower() or "*ERROR reading" not in run.log


def internal_forces(nodes, elements, u, E, nu):
    """Small-strain linear-elastic nodal forces f = sum_e int B^T D B u_e (2x2x2 Gauss), the
    forces the elements of a body exert on its nodes, (nn, 3)."""
    from msfe.fe import hex8
    from msfe.fe.materials import lame

    lam, mu = lame(E, nu)
    D = np.zeros((6, 6))
    D[:3, :3] = lam
    D[range(3), range(3)] += 2 * mu
    D[range(3, 6), range(3, 6)] = mu
    f = np.zeros_like(u)
    X, U = nodes[elements], u[elements]
    for g in hex8.GAUSS:
        _, dN = hex8.shape(g)
        J = np.einsum("eai,aj->eij", X, dN)
        dNx = np.einsum("aj,eji->eai", dN, np.linalg.inv(J))
        H = np.einsum("eai,eak->eki", dNx, U)  # du_k / dx_i
        eps = np.stack([H[:, 0, 0], H[:, 1, 1], H[:, 2, 2], H[:, 0, 1] + H[:, 1, 0],
                        H[:, 1, 2] + H[:, 2, 1], H[:, 0, 2] + H[:, 2, 0]], 1)
        s = eps @ D
        S = np.stack([np.stack([s[:, 0], s[:, 3], s[:, 5]], 1),
                      np.stack([s[:, 3], s[:, 1], s[:, 4]], 1),
                      np.stack([s[:, 5], s[:, 4], s[:, 2]], 1)], 1)
        np.add.at(f, elements, np.einsum("eai,eik->eak", dNx, S) * np.linalg.det(J)[:, None, None])
    return f


def test_two_layers_ccx_agrees_with_msfe(tmp_path):
    """Same mesh, same elastic material, same 1000 N: ccx (exported deck) and msfe's own
    solver agree on peak contact pressure and contact area within 5 %.

    ccx's pressure here is its slave nodal contact force over the node's tributary area
    (msfe's definition), the force taken from ccx's displacements as the slave layer's
    element forces at its free contact nodes (ccx's SURFACE TO SURFACE nodal CPRESS is
    extrapolated from integration points and does not sum to the load). The contact
    area compared is that of the Hertz-like distribution with the same second moment of
    the nodal forces (pi a^2, a^2 = sum f r^2 / (0.4 sum f)), and that of the nodes above
    0.05 MPa; the area of nodes above 0.01 MPa differs by the ring of edge nodes onto which
    ccx's face integration spreads a little load (printed)."""
    from msfe.export.ccx import frd_last
    from msfe.fe.results import read_results
    from msfe.fe.solver import solve

    model = two_layers()
    write_inp(model, tmp_path / "l.inp", InpOptions(flavour="calculix", nlgeom=False))
    run = run_ccx(tmp_path / "l.inp")
    assert run.returncode == 0 and not run.problems
    d = frd_last(read_frd(run.frd), "DISP")
    u = np.zeros((model.mesh.n_nodes, 3))
    own = d.nodes <= model.mesh.n_nodes
    u[d.nodes[own] - 1] = d.values[own]
    f = internal_forces(model.mesh.nodes, model.mesh.elements[model.mesh.element_sets["fem"]],
                        u, 30.0, 0.4)
    nodes, area = nodal_areas(model.mesh, "fem.zmin")
    p_ccx = f[nodes, 2] / area
    assert abs(np.sum(f[nodes, 2]) / 1000.0 - 1) < 1e-3
    solve(two_layers(), str(tmp_path / "l.h5"))
    p_ms = read_results(tmp_path / "l.h5")["interactions"]["tf"]["pressure"][-1]
    r = np.hypot(*model.mesh.nodes[nodes, :2].T)

    def hertz_area(p):
        return np.pi * np.sum(p * area * r**2) / np.sum(p * area) / 0.4

    print(f"peak: ccx {p_ccx.max():.4g}, msfe {p_ms.max():.4g} MPa; area (moment): ccx "
          f"{hertz_area(p_ccx):.4g}, msfe {hertz_area(p_ms):.4g} mm^2; area (p > 0.01): ccx "
          f"{area[p_ccx > 0.01].sum():.4g}, msfe {area[p_ms > 0.01].sum():.4g} mm^2")
    assert abs(p_ccx.max() / p_ms.max() - 1) < 0.05
    assert abs(hertz_area(p_ccx) / hertz_area(p_ms) - 1) < 0.05
    # the area of nodes above 0.05 MPa (0.6 % of the peak) is the same 45 nodes, 246.4 mm^2,
    # in both; at 0.01 MPa the ring at r = 9.6 mm (0.016 MPa in ccx, 0.006 in msfe: 0.1-0.2 %
    # of the peak) falls on either side of the threshold (313 vs 268 mm^2)
    a_ccx, a_ms = area[p_ccx > 0.05].sum(), area[p_ms > 0.05].sum()
    assert abs(a_ccx / a_ms - 1) < 0.05


def test_run_ccx_brings_results_back(tmp_path, capsys):
    """`msfe export --run-ccx`'s last stage: ccx's results on the msfe mesh (VTU)."""
    import meshio

    from msfe.export.commands import _run_ccx

    model = two_layers()
    rep = write_inp(model, tmp_path / "two.layers.inp", InpOptions(flavour="calculix", nlgeom=False))
    assert _run_ccx(tmp_path / "two.layers.inp", rep, model) == 0
    m = meshio.read(tmp_path / "two.layers.ccx.vtu")
    assert m.point_data["ccx:DISP"].shape == (model.mesh.n_nodes, 3)
    assert m.point_data["ccx:CPRESS"].max() > 1.0
    assert "ccx: return code 0" in capsys.readouterr().out


def damped_block(damp: bool, n: int = 50):
    """An elastic block (fixed at its base) whose top is tied to an RP loaded by a ramped
    shear force F_y and torque M_z from t0 on, other RP DOFs held: an unloaded first step
    (ccx needs a static first step, abaqus._steps), then the ramp over T. damp: RPDamping
    on the RP."""
    from msfe.fe.stabilize import RPDamping

    mesh = structured_box(4, 4, 2, (10.0, 10.0, 4.0), origin=(-5.0, -5.0, 0.0))
    a = ramp(DAMP_T0, DAMP_T0 + DAMP_T)
    rp = ReferencePoint("rp", (0.0, 0.0, 4.0), tie=["zmax"],
                        loads=[RPLoad("uy", DAMP_F, a), RPLoad("rz", DAMP_M, a)],
                        prescribed=[RPPrescribed(d) for d in ("ux", "uz", "rx", "ry")])
    c = (DAMP_C, DAMP_C, DAMP_C, DAMP_CR, DAMP_CR, DAMP_CR)
    return Model(mesh, [Block("b", "all", "neo_hookean", {"E": 10.0, "nu": 0.3})],
                 prescribed=[Prescribed("zmin", d) for d in ("ux", "uy", "uz")],
                 reference_points=[rp], interactions=[RPDamping("damp", "rp", c)] if damp else [],
                 steps=[Step("rest", DAMP_T0, DAMP_T0), Step("ramp", DAMP_T0 + DAMP_T, DAMP_T / n)])


DAMP_C, DAMP_CR, DAMP_T0, DAMP_T, DAMP_F, DAMP_M = 10.0, 130.0, 0.01, 1.0, 10.0, 20.0


def test_rp_damping_as_dashpots_in_a_calculix_dynamic_step(tmp_path):
    """msfe's RP dashpots (RPDamping, c = 10 N s/mm and 130 N mm s/rad) as exported to
    CalculiX (DASHPOTA on a cross of coupled nodes, *DYNAMIC): ccx's shear and torsion of
    the damped block follow the first-order law c q' + k q = F(t), whose stiffnesses k come
    from ccx's own undamped (static) run of the same deck. The time constants c / k are
    0.1-0.15 s, so the response lags the static one visibly."""
    from scipy.integrate import solve_ivp

    from test_export_abaqus import blocks, parse_inp

    mesh = damped_block(False).mesh
    top = mesh.node_sets["zmax"]
    X = mesh.nodes[top]
    runs = {}
    for tag, damp in (("static", False), ("damped", True)):
        rep, _, frd, _ = _run(damped_block(damp), tmp_path, tag)
        disp = [b for b in frd if b.name == "DISP"]
        t, uy, rz = [], [], []
        for b in disp:
            u = dict(zip(b.nodes.tolist(), b.values[:, :3], strict=True))
            U = np.array([u.get(int(n) + 1, np.zeros(3)) for n in top])
            t.append(b.time)
            uy.append(U[:, 1].mean())  # the tied top moves rigidly: u = uy e_y + rz e_z x r
            rz.append(np.sum(X[:, 0] * U[:, 1] - X[:, 1] * U[:, 0]) / np.sum(X[:, 0]**2 + X[:, 1]**2))
        runs[tag] = np.array(t), np.array(uy), np.array(rz)
    P = parse_inp((tmp_path / "damped.inp").read_text())
    assert len(blocks(P, "DYNAMIC")) == 1 and len(blocks(P, "STATIC")) == 1
    assert len([b for b in blocks(P, "ELEMENT") if b[1]["TYPE"] == "DASHPOTA"]) >= 1
    assert any("DASHPOTA" in a for a in rep.approximations)
    t, uy_s, rz_s = runs["static"]
    F = np.clip((t - DAMP_T0) / DAMP_T, 0, 1)
    k, k_r = DAMP_F / uy_s[-1], DAMP_M / rz_s[-1]
    late = t > 0.2
    assert np.allclose(uy_s[late] * k, DAMP_F * F[late], rtol=2e-3)  # linear at these loads
    assert np.allclose(rz_s[late] * k_r, DAMP_M * F[late], rtol=2e-3)
    td, uy_d, rz_d = runs["damped"]
    keep = td >= DAMP_T0

    def first_order(c, kk, load):
        sol = solve_ivp(lambda tt, q: (load * (tt - DAMP_T0) / DAMP_T - kk * q) / c,
                        (DAMP_T0, td[-1]),
                        [0.0], t_eval=td[keep], rtol=1e-10, atol=1e-14)
        return sol.y[0]

    for got, c, kk, load in ((uy_d, DAMP_C, k, DAMP_F), (rz_d, DAMP_CR, k_r, DAMP_M)):
        ref = first_order(c, kk, load)
        err = np.abs(got[keep] - ref).max() / ref.max()
        print(f"c/k = {c / kk:.3f} s: ccx vs first order, largest difference {err:.2e} of the peak")
        assert err < 1e-3  # measured 1.3e-4 (shear), 1.6e-4 (torsion)
        assert got[-1] < 0.95 * load / kk  # the damping visibly delays the response


def test_rp_damping_as_static_springs_in_calculix(tmp_path):
    """The same damped block with the stabilisation written as springs (damping_as
    "springs": SPRINGA of c / tau on the dashpots' cross, every step *STATIC): at the end of
    the ramp ccx's block carries the load with its own stiffness plus c / tau in shear and
    c_r / tau in torsion, its own stiffness taken from ccx's undamped run; the springs'
    grounded ends take the difference."""
    from test_export_abaqus import blocks, parse_inp

    tau = 0.1
    mesh = damped_block(False).mesh
    top = mesh.node_sets["zmax"]
    X = mesh.nodes[top]
    end = {}
    for tag, damp in (("plain", False), ("springs", True)):
        rep, _, frd, dat = _run(damped_block(damp, n=4), tmp_path, tag, damping_as="springs",
                                stabilise_tau=tau)
        b = [b for b in frd if b.name == "DISP"][-1]
        u = dict(zip(b.nodes.tolist(), b.values[:, :3], strict=True))
        U = np.array([u[int(n) + 1] for n in top])
        end[tag] = (U[:, 1].mean(),
                    np.sum(X[:, 0] * U[:, 1] - X[:, 1] * U[:, 0]) / np.sum(X[:, 0]**2 + X[:, 1]**2))
    P = parse_inp((tmp_path / "springs.inp").read_text())
    assert not blocks(P, "DYNAMIC") and len(blocks(P, "STATIC")) == 2
    assert not [b for b in blocks(P, "ELEMENT") if b[1]["TYPE"] == "DASHPOTA"]
    assert any("static stabilisation" in a for a in rep.approximations)
    k, k_r = DAMP_F / end["plain"][0], DAMP_M / end["plain"][1]
    uy, rz = end["springs"]
    print(f"k = {k:.4g} N/mm, k_r = {k_r:.4g} N mm/rad; stabilised: {DAMP_F / uy:.4g}, "
          f"{DAMP_M / rz:.4g} (expected {k + DAMP_C / tau:.4g}, {k_r + DAMP_CR / tau:.4g})")
    assert DAMP_F / uy == pytest.approx(k + DAMP_C / tau, rel=2e-3)
    assert DAMP_M / rz == pytest.approx(k_r + DAMP_CR / tau, rel=2e-3)
    ground = dat_total_force(dat, "DASHPOT_GROUND")
    assert ground[1] == pytest.approx(-DAMP_C / tau * uy, rel=5e-3)
