"""`msfe export MODEL --format abaqus|febio|vtu [--flavour calculix] [--loads LH] --out FILE
[--run-ccx]`: write a knee recipe's model (with its loads) for another FE code."""

from __future__ import annotations


def register(sub):
    p = sub.add_parser(
        "export",
        help="write the model and its loads as Abaqus .inp, CalculiX .inp, FEBio .feb or VTU",
        description="msfe export MODEL --format abaqus|febio|vtu [--flavour calculix] "
                    "[--loads LOADHISTORY] --out FILE [--run-ccx]",
    )
    p.add_argument("model", help="knee recipe TOML or its folder (fe_models/<name>)")
    p.add_argument("--format", required=True, choices=("abaqus", "febio", "vtu"))
    p.add_argument("--flavour", default="abaqus", choices=("abaqus", "calculix"),
                   help="dialect of the .inp (calculix: what ccx 2.20 accepts)")
    p.add_argument("--loads", help="LoadHistory (.h5 or .csv); default: the recipe folder's "
                                   "study.toml first trial, else fe_models/gait/default_loads.h5")
    p.add_argument("--materials", help="material_library file with femoral_cartilage, "
                                       "tibial_cartilage, patellar_cartilage, menisci tables "
                                       "(default: the stated elastic assumption, "
                                       "docs/theory.md part H)")
    p.add_argument("--damping", nargs="?", const="dashpots", choices=("none", "dashpots", "springs"),
                   help="the viscous stabilisation of the femur and patella that msfe's own "
                        "solve uses (knee.fe_model.DAMPING), .inp only: as dashpot elements "
                        "(bare --damping; CalculiX then runs the steps after the first as "
                        "*DYNAMIC), as springs of stiffness c / 0.2 s to the start position "
                        "for static steps (the default of --flavour calculix, with which ccx "
                        "runs the knee's stance), or none (the default of --flavour abaqus)")
    p.add_argument("--out", required=True, help="output file (.inp, .feb, .vtu)")
    p.add_argument("--run-ccx", action="store_true",
                   help="run CalculiX on the written deck and report reactions and contact")
    p.set_defaults(func=run)


def default_loads(recipe) -> str:
    import tomllib
    from pathlib import Path

    r = Path(recipe)
    folder = r if r.is_dir() else r.parent
    study = folder / "study.toml"
    if study.exists():
        data = tomllib.loads(study.read_text())
        trials = data.get("trials", [])
        if trials and "loads" in trials[0]:
            return str((folder / trials[0]["loads"]).resolve())
        if trials and "ms" in trials[0]:
            from msfe.export.deck import ExportError

            raise ExportError(
                f"{study}: the first trial ({trials[0].get('name', '?')!r}) gives MS inputs, not "
                "a LoadHistory file; run the study (msfe run) to make <out>/<trial>/loads.h5, "
                "then pass it with --loads")
    return str(Path(__file__).resolve().parents[3] / "fe_models" / "gait" / "default_loads.h5")


def _load_history(path):
    from msfe.loadhistory import LoadHistory

    return LoadHistory.from_csv(path) if str(path).endswith(".csv") else LoadHistory.from_hdf5(path)


def run(args) -> int:
    from pathlib import Path

    from msfe.export.deck import ExportError
    from msfe.export.sidecar import write_sidecar
    from msfe.fe.material_library import LibraryError
    from msfe.knee.fe_model import knee_model
    from msfe.knee.recipe import RecipeError

    if args.run_ccx and args.flavour != "calculix":
        print("msfe export: --run-ccx needs --format abaqus --flavour calculix")
        return 2
    try:
        loads_path = args.loads or default_loads(args.model)
        loads = _load_history(loads_path)
        from msfe.knee.fe_model import knee_at_first_frame

        knee = knee_at_first_frame(args.model, loads)
        mats = None
        if args.materials:
            from msfe.knee.fe_model import materials_from_library

            mats = materials_from_library(args.materials)
        if args.damping is None:
            args.damping = "springs" if (args.format == "abaqus" and args.flavour == "calculix") \
                else "none"
        if args.damping != "none" and args.format != "abaqus":
            raise ExportError(f"--damping: the {args.format} writer has no dashpots; the "
                              "stabilisation is written for --format abaqus (either flavour)")
        from msfe.knee.fe_model import DAMPING

        model, info = knee_model(knee, loads, materials=mats,
                                 damping=DAMPING if args.damping != "none" else None)
        out = Path(args.out)
        if args.format == "abaqus":
            from msfe.export.abaqus import InpOptions, write_inp
            from msfe.knee.fe_model import first_step_hold

            as_ = "springs" if args.damping == "springs" else "dashpots"
            rep = write_inp(model, out, InpOptions(flavour=args.flavour, source=loads_path,
                                                   hold_first_step=first_step_hold(knee),
                                                   damping_as=as_))
        elif args.format == "febio":
            from msfe.export.febio import write_feb

            rep = write_feb(model, out, source=loads_path)
        else:
            from msfe.export.vtk import write_view

            rep = write_view(model, out, source=loads_path)
    except (RecipeError, ExportError, LibraryError, ValueError, OSError) as exc:
        print(f"msfe export: {exc}")
        return 1
    for n in info.notes:
        rep.approx(n)
    frames = {k: {"origin": o.tolist(), "R": R.tolist()} for k, (o, R) in knee.frames.items()}
    side = write_sidecar(rep, source=loads_path, extra={
        "steps": info.times, "model_recipe": str(args.model), "knee_frames": frames,
        "reference_points": {k: v.tolist() for k, v in knee.reference_points.items()}})
    print(f"wrote {out} ({rep.target}; {model.mesh.n_elements} hex8, {len(model.steps)} steps) "
          f"and {side}")
    if rep.approximations:
        print("approximated for this target:")
        for a in rep.approximations:
            print(f"  - {a}")
    if args.run_ccx:
        return _run_ccx(out, rep, model)
    return 0


def _run_ccx(out, rep, model) -> int:
    from msfe.export.ccx import (
        CcxError,
        dat_total_force,
        frd_point_data,
        read_dat,
        read_frd,
        run_ccx,
    )
    from msfe.fe.mesh import write_mesh

    try:
        r = run_ccx(out)
    except CcxError as exc:
        print(f"msfe export: {exc}")
        return 1
    print(f"ccx: return code {r.returncode}; log {out.parent / (out.stem + '.log')}")
    for p in r.problems[:10]:
        print(f"  ccx: {p}")
    if r.dat.exists():
        dat = read_dat(r.dat)
        for s in ("tibial_bone",):
            try:
                print(f"  reaction on {s}: {dat_total_force(dat, rep.names.get(s, s))} N")
            except CcxError as exc:
                print(f"  {exc}")
    if r.frd.exists():
        view = out.parent / (out.stem + ".ccx.vtu")
        write_mesh(model.mesh, view, point_data=frd_point_data(read_frd(r.frd), model.mesh.n_nodes))
        print(f"  ccx results (displacement, contact pressure, ...) on the msfe mesh: {view}")
    return 0 if r.ok else 1
