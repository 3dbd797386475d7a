"""`msfe mesh`: build a knee model from a recipe or from segmented surfaces and write it."""

from __future__ import annotations


def register(sub):
    p = sub.add_parser(
        "mesh",
        help="build a knee FE mesh (HDF5 + VTU) from a recipe or from STL surfaces",
        description="msfe mesh RECIPE --out DIR | msfe mesh --from-stl SPEC.toml --out DIR",
    )
    p.add_argument("recipe", nargs="?", help="knee recipe TOML or its folder (fe_models/<name>)")
    p.add_argument("--from-stl", metavar="SPEC", help="STL spec TOML listing the part surfaces")
    p.add_argument("--out", required=True, help="output folder for knee.h5 and knee.vtu")
    p.add_argument("--stl", action="store_true",
                   help="with a RECIPE: also write its parts as STL surfaces and a complete "
                        "STL spec (OUT/stl/knee_stl.toml), a template for a subject's own")
    p.set_defaults(func=run)


def run(args) -> int:
    import time

    from msfe.fe.mesh import MeshError
    from msfe.knee.recipe import RecipeError
    from msfe.knee.stl import StlError

    if bool(args.recipe) == bool(args.from_stl):
        print("msfe mesh: give either a RECIPE or --from-stl SPEC (not both)")
        return 2
    if args.stl and not args.recipe:
        print("msfe mesh: --stl writes a RECIPE's parts as STL; it needs a RECIPE")
        return 2
    t0 = time.perf_counter()
    try:
        if args.recipe:
            return _recipe(args, t0)
        return _stl(args, t0)
    except (RecipeError, StlError, MeshError, ValueError) as exc:
        print(f"msfe mesh: {exc}")
        return 1


def _recipe(args, t0) -> int:
    import time

    from msfe.knee.build import build_knee
    from msfe.knee.output import write_knee
    from msfe.knee.recipe import load_recipe

    model = build_knee(load_recipe(args.recipe))
    paths = write_knee(model, args.out)
    print(f"knee {model.name}: {model.mesh.n_elements} hex8, {model.mesh.n_nodes} nodes "
          f"(built in {time.perf_counter() - t0:.1f} s)")
    from msfe.fe.mesh import element_jacobians

    J = element_jacobians(model.mesh.nodes, model.mesh.elements)[:, :8].sum(axis=1)
    print(f"{'part':<26}{'elements':>9}{'thickness min/mean/max (mm)':>30}"
          f"{'volume (mm^3)':>15}{'vs exact':>10}")
    for p, n in model.counts().items():
        t = model.thickness[p]
        v = float(J[model.mesh.element_sets[p]].sum())
        err = v / model.reference[p]["volume"] - 1
        print(f"{p:<26}{n:>9}{t['min']:>12.2f}{t['mean']:>8.2f}{t['max']:>8.2f}"
              f"{v:>15.1f}{100 * err:>9.2f}%")
    _quality(model.quality)
    print(f"start pose: flexion {model.pose['flexion_deg']} deg, gap {model.pose['gap']} mm, "
          f"femur moved {model.pose['femur_dy']:.3f} mm along y")
    print(f"wrote {paths['h5']} and {paths['vtu']}")
    if args.stl:
        from pathlib import Path

        from msfe.knee.stl_knee import write_stl_spec

        spec = write_stl_spec(args.recipe, Path(args.out) / "stl")
        print(f"wrote the parts as STL and the spec {spec} (msfe mesh --from-stl {spec} "
              "meshes them again; a study takes it as its knee)")
    return 0


def _stl(args, t0) -> int:
    import time

    from msfe.knee.output import write_stl_model
    from msfe.knee.stl import build_from_spec

    model = build_from_spec(args.from_stl)
    mesh, parts = model.mesh, model.parts
    knee = None
    if _has_knee_table(args.from_stl):
        from msfe.knee.output import write_knee
        from msfe.knee.stl_knee import knee_from_spec

        knee = knee_from_spec(args.from_stl, stl_model=model)  # landmarks, sets, start pose
        paths = write_knee(knee, args.out)
    else:
        paths = write_stl_model(mesh, args.out)
    print(f"knee from {args.from_stl}: {mesh.n_elements} hex8, {mesh.n_nodes} nodes "
          f"(built in {time.perf_counter() - t0:.1f} s)")
    print(f"{'part':<26}{'elements':>9}{'thickness min/mean/max (mm)':>30}"
          f"{'volume (mm^3)':>15}{'surface volume':>16}")
    for n, p in parts.items():
        t = p.thickness
        ref = f"{p.reference_volume:16.1f}" if p.reference_volume else f"{'(open)':>16}"
        print(f"{n:<26}{p.mesh.n_elements:>9}{t['min']:>12.2f}{t['mean']:>8.2f}{t['max']:>8.2f}"
              f"{p.volume:>15.1f}{ref}")
        for r in p.repairs:
            print(f"    repaired: {r}")
        _quality(p.quality, indent="    ")
    if model.frame is None:
        print("no [frames] in the spec: the mesh stays in the surfaces' frame (mm)")
    else:
        print("mesh written in the tibial FEA frame from the spec's [frames] landmarks")
    if knee is not None:
        print(f"knee model {knee.name} ([knee] table): start pose flexion "
              f"{knee.pose['flexion_deg']} deg, gap {knee.pose['gap']} mm, femur moved "
              f"{knee.pose['femur_dy']:.3f} mm along y, menisci lifted "
              f"{knee.pose['meniscus_medial_lift']:.3f} / {knee.pose['meniscus_lateral_lift']:.3f} "
              f"mm; {len(knee.ligaments)} ligaments; a study can run it (knee = this spec)")
    print(f"wrote {paths['h5']} and {paths['vtu']}")
    return 0


def _has_knee_table(path) -> bool:
    from msfe.knee.stl import read_spec

    return "knee" in read_spec(path)


def _quality(q, indent=""):
    print(f"{indent}quality: min Jacobian {q.min_jacobian:.3g}, min Jacobian ratio "
          f"{q.min_jacobian_ratio:.3f}, max aspect ratio {q.max_aspect_ratio:.1f}")
