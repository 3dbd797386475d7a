"""The study's tables, summary figures and report (Markdown + PNGs) from run_study's summary."""

from __future__ import annotations

import math
from pathlib import Path

from msfe.post.cohort import cohort_table
from msfe.post.tables import table2, write_table

MEASURES = {"peak_N": "peak (N)", "impulse_Ns": "stance impulse (N s)"}


def table2_values(trials: dict) -> dict:
    """{trial: {"medial"|"lateral": {"first"|"second": peak pressure MPa or None}}} from the
    FE records of a subject's trials (None where the FE did not reach that peak)."""
    out = {}
    for name, t in trials.items():
        at = ((t.get("fe") or {}).get("metrics") or {}).get("at_peaks") or {}
        out[name] = {side: {pk: (at[pk][side]["peak_pressure"] if at.get(pk) and side in at[pk]
                                 else None) for pk in ("first", "second")}
                     for side in ("medial", "lateral")}
    return out


def medial_force_values(summary: dict, source: str) -> dict:
    """{subject: {trial: {"peak_N", "impulse_Ns"} or None}}; source "loads" (two-point
    estimate over the whole stance) or "fe" (summed medial plateau reaction of trials whose
    FE run finished)."""
    out = {}
    for subj, s in summary["subjects"].items():
        per = {}
        for name, t in s["trials"].items():
            if source == "loads":
                per[name] = t.get("medial_force_loads")
            else:
                fe = t.get("fe") or {}
                ok = fe.get("status") in ("done", "skipped") and fe.get("complete")
                per[name] = ((fe.get("metrics") or {}).get("fe_medial_force") if ok else None)
        out[subj] = per
    return out


def write_report(study, summary: dict, out: Path) -> dict:
    from msfe.post.figures import _plt
    from msfe.studies.study import subject_dir

    out = Path(out)
    files = {}
    lines = [f"# Study {summary['study']}", ""]
    lines += ["| stage | status |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in summary["stages"].items()]
    if summary.get("options"):
        lines += ["", "Options: " + ", ".join(f"{k} = {v}" for k, v in summary["options"].items())]
    for sub in study.subjects:
        s = summary["subjects"][sub.name]
        sdir = subject_dir(study, out, sub)
        head = f"## Subject {sub.name}" if study.cohort else "## Trials"
        lines += ["", head, "", f"Reference trial: {sub.reference}", "",
                  "| trial | frames | stance (s) | peak axial (N) | peak axial (BW) | peaks "
                  "(stance %) | medial force peak, loads (N) | medial impulse, loads (N s) |",
                  "|---|---|---|---|---|---|---|---|"]
        for name, t in s["trials"].items():
            where = ", ".join(f"{v[1]:.0f} % ({v[2]:.0f} N)" for v in t["peaks"].values())
            mf = t.get("medial_force_loads") or {}
            lines.append(f"| {name} | {t['frames']} | {t['stance_s']:.3f} | "
                         f"{t['peak_axial_N']:.0f} | {t['peak_axial_BW']:.2f} | {where} | "
                         f"{_f(mf.get('peak_N'), 0)} | {_f(mf.get('impulse_Ns'), 1)} |")
        for name, t in s["trials"].items():
            lines.append(f"\n![loads {name}]({rel_to(t['figure'], out)})\n")
        if "knee" in s:
            k = s["knee"]
            lines += ["", f"### Knee model {k['name']}", "",
                      f"{k['elements']} hexahedra, {k['nodes']} nodes", ""]
            lines += [f"- {p}: {n} elements" for p, n in k["parts"].items()]
            lines.append(f"\n![knee]({rel_to(k['figure'], out)})\n")
        fig = _medial_force_figure(_plt(), s, sdir / "medial_force.png",
                                   f"{sub.name}: medial tibial contact force (two-point, loads)")
        if fig:
            files[f"{sub.name}/medial_force"] = str(fig)
            lines.append(f"\n![medial force]({rel_to(fig, out)})\n")
        # FE per trial
        fe = {n: t["fe"] for n, t in s["trials"].items() if "fe" in t}
        if fe:
            lines += ["", "### FE stance simulation", "",
                      "| trial | status | increments | model time reached (s) | frames simulated |",
                      "|---|---|---|---|---|"]
            for n, r in fe.items():
                lines.append(f"| {n} | {r['status']} | {r.get('increments', 0)} | "
                             f"{_f(r.get('t_reached'), 4)} of {_f(r.get('t_end'), 4)} | "
                             f"{r.get('frames_simulated', 'n/a')} of {r.get('frames_total', 'n/a')} |")
            for n, r in fe.items():
                if (r.get("metrics") or {}).get("time"):
                    lines += ["", f"#### {n}: tibial metrics", ""] + metrics_table(r["metrics"])
                    lines += stabilisation_lines(r["metrics"].get("stabilisation"))
                if r.get("diagnosis") and r["status"] == "failed":
                    lines += ["", f"**{n} failed**: {r['diagnosis']}"]
                if r.get("post_error"):
                    lines += ["", f"**{n}**: {r['post_error']}"]
                for key in ("pressure_maps", "metric_curves"):
                    if key in r.get("files", {}):
                        lines.append(f"\n![{n} {key}]({rel_to(r['files'][key], out)})\n")
                if r.get("files", {}).get("xdmf"):
                    lines.append(f"\n{n}: ParaView series `{rel_to(r['files']['xdmf'], out)}`\n")
            vals = table2_values(s["trials"])
            header, rows = table2(vals, sub.reference)
            md, csv = write_table(header, rows, sdir / "table2.md", sdir / "table2.csv")
            files[f"{sub.name}/table2"] = str(md)
            lines += ["", "### Table 2: peak tibial contact pressure at the axial force peaks",
                      "", md.read_text(), f"(CSV: `{rel_to(csv, out)}`; n/a: the FE run did not reach "
                      "that peak)"]
    # medial contact force per subject and alteration
    lines += ["", "## Medial tibial contact force per subject and alteration", "",
              "Loads: two-point estimate from the LoadHistory over its whole stance "
              "(docs/theory.md part I, S3); FE: summed medial plateau reaction of finished runs "
              "(over the simulated stance). Best = lowest; the group mean covers the "
              "alterations every subject has."]
    best_all = {}
    for source in ("loads", "fe"):
        vals = medial_force_values(summary, source)
        if not any(v for per in vals.values() for v in per.values()):
            lines += ["", f"{source}: no values (no FE run finished)"]
            continue
        for key, what in MEASURES.items():
            header, rows, best = cohort_table(vals, study.reference, key,
                                              {sb.name: sb.reference for sb in study.subjects})
            stem = f"medial_force_{source}_{key.split('_')[0]}"
            md, csv = write_table(header, rows, out / f"{stem}.md", out / f"{stem}.csv")
            files[stem] = str(md)
            best_all[f"{source} {key}"] = best
            lines += ["", f"### {source}: medial force {what}", "", md.read_text()]
    summary["best_alteration"] = best_all
    (out / "report.md").write_text("\n".join(lines) + "\n")
    files["report"] = str(out / "report.md")
    return files


def metrics_table(m: dict) -> list[str]:
    """Markdown rows: every tibial metric, medial and lateral, at the two axial force peaks
    and its largest value over the simulated stance (n/a where not reached)."""
    from msfe.post.stance import METRICS, SIDES

    sides = [sd for sd in SIDES if sd in m]
    cols = [(pk, sd) for pk in ("first", "second") for sd in sides]
    head = ["metric"] + [f"{sd} at {pk} peak" for pk, sd in cols] + \
           [f"{sd} max over stance" for sd in sides]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for k, unit in METRICS.items():
        v = [((m["at_peaks"].get(pk) or {}).get(sd) or {}).get(k) for pk, sd in cols]
        v += [m["peak_over_stance"][sd][k] for sd in sides]
        rows.append(f"| {k} ({unit}) | " + " | ".join(_g(x) for x in v) + " |")
    return rows


def stabilisation_lines(st: dict | None) -> list[str]:
    """Markdown: the share of the femur's applied load its viscous stabilisation carries
    (docs/theory.md part H section 5); shares above ~10 % mean that component is not
    quasi-static there."""
    from msfe.post.stance import STABILISED

    if not st:
        return []
    rows = ["", "Femur's viscous stabilisation (share of the applied component; docs/theory.md "
            "part H section 5):", "",
            "| component | largest damping | largest share | share at first peak | "
            "share at second peak |", "|---|---|---|---|---|"]
    for k, v in st.items():
        unit = "N m" if STABILISED[k][0] == "M_femur" else "N"
        rows.append(f"| {k} | {_g(v['max'])} {unit} | {_pct(v['max_share'])} | "
                    f"{_pct(v.get('first'))} | {_pct(v.get('second'))} |")
    return rows


def _pct(x) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{100 * x:.1f} %"


def _g(x) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.4g}"


def rel_to(p, base: Path) -> Path:
    return Path(p).resolve().relative_to(Path(base).resolve())


def _f(x, nd):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.{nd}f}"


def _medial_force_figure(plt, s: dict, path: Path, title: str):
    tr = {n: t["medial_force_loads"] for n, t in s["trials"].items() if t.get("medial_force_loads")}
    if not tr:
        return None
    fig, ax = plt.subplots(figsize=(7, 4))
    for n, m in tr.items():
        ax.plot(m["stance_pct"], m["force_N"], label=n)
    for n, t in s["trials"].items():
        fe = (t.get("fe") or {}).get("metrics") or {}
        if fe.get("stance_pct"):
            ax.plot(fe["stance_pct"], fe["medial"]["reaction_y"], "o", ms=3, label=f"{n} FE")
    ax.set_xlabel("stance (%)")
    ax.set_ylabel("medial contact force (N)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
