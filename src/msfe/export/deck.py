"""What every writer shares: name sanitising, number formatting, the model walk, the report.

Writers (abaqus.py, febio.py) turn an msfe Model into a target code's input. Each model
feature is written by one small function; a feature a writer does not know (a new
interaction class, a contact against an analytic RigidPlane, ...) raises ExportError
naming it, so no deck silently drops part of the model. What a target can only represent
approximately is collected in ExportReport.approximations and written into the deck's
comments and the JSON sidecar (sidecar.py).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from msfe.fe.model import Amplitude, Model


class ExportError(ValueError):
    """A model feature the target cannot represent; the message names it and the fix."""


@dataclass
class ExportReport:
    target: str  # "abaqus", "calculix", "febio", "vtu"
    path: Path
    approximations: list[str] = field(default_factory=list)
    node_ids: dict[str, int] = field(default_factory=dict)  # extra nodes: RPs, spring ends
    names: dict[str, str] = field(default_factory=dict)  # msfe set name -> deck name
    counts: dict[str, int] = field(default_factory=dict)

    def approx(self, text: str):
        if text not in self.approximations:
            self.approximations.append(text)


def num(x: float) -> str:
    """A float that Fortran and C readers take as a real: always with a decimal point."""
    x = float(x)
    if not np.isfinite(x):
        raise ExportError(f"cannot write the non-finite number {x!r} into a deck")
    s = f"{x:.12g}"
    if "." not in s:
        s = s.replace("e", ".e") if "e" in s else s + "."
    return s


def id_lines(ids, per_line: int = 8) -> str:
    """Integer ids, `per_line` to a line, comma separated (ccx reads <= 132 columns)."""
    ids = np.asarray(ids, dtype=np.int64).ravel()
    out = []
    for i in range(0, len(ids), per_line):
        out.append(", ".join(str(int(v)) for v in ids[i:i + per_line]))
    return "\n".join(out)


class Names:
    """msfe names -> deck labels: letters, digits and '_' only, a leading letter, <= 80
    characters, unique ignoring case (CalculiX upper-cases every label) within one kind
    (node sets, element sets, surfaces, ... have separate namespaces in both codes)."""

    def __init__(self, maxlen: int = 80):
        self.maxlen = maxlen
        self.map: dict[tuple[str, str], str] = {}
        self.used: dict[str, set[str]] = {}

    def __call__(self, kind: str, name: str) -> str:
        key = (kind, name)
        if key in self.map:
            return self.map[key]
        s = re.sub(r"[^A-Za-z0-9_]", "_", str(name))
        if not s or not s[0].isalpha():
            s = "S_" + s
        s = s[: self.maxlen]
        used = self.used.setdefault(kind, set())
        base, k = s, 1
        while s.upper() in used:
            k += 1
            tail = f"_{k}"
            s = base[: self.maxlen - len(tail)] + tail
        used.add(s.upper())
        self.map[key] = s
        return s


KNOWN_MODEL_FIELDS = {"mesh", "blocks", "prescribed", "nodal_forces", "pressures", "tractions",
                      "steps", "options", "interactions", "reference_points", "name"}


def check_known_features(model: Model, writer: str):
    """Refuse a Model that carries a feature (a non-empty field) the writers predate."""
    from dataclasses import fields

    extra = [f.name for f in fields(model) if f.name not in KNOWN_MODEL_FIELDS
             and getattr(model, f.name) not in (None, [], {}, ())]
    if extra:
        raise ExportError(f"{writer}: the model uses {extra}, which this writer does not know; "
                          "it would be dropped from the deck: extend msfe.export first")


def point_load_node(rep, rp, pl) -> tuple[int, int]:
    """(id of the attachment point's node in the written file, force component 0..2) of an
    RPPointLoad of reference point rp; refused with the fix when it names no attachment
    point or not a force DOF."""
    if pl.dof not in ("ux", "uy", "uz") or pl.point not in rp.points:
        raise ExportError(f"reference point {rp.name!r}: point load on {pl.point!r} {pl.dof!r}: "
                          "needs one of the reference point's attachment points and ux/uy/uz")
    return rep.node_ids[f"rp:{rp.name}:{pl.point}"], ("ux", "uy", "uz").index(pl.dof)


def amplitudes_of(model: Model) -> list[Amplitude]:
    """Every distinct Amplitude object the model uses (loads, BCs, RP controls, planes)."""
    seen: dict[int, Amplitude] = {}
    items = [*model.prescribed, *model.nodal_forces, *model.pressures, *model.tractions]
    for rp in model.reference_points:
        items += [*rp.loads, *rp.prescribed, *rp.point_loads]
    for it in items:
        a = getattr(it, "amplitude", None)
        if a is not None:
            seen.setdefault(id(a), a)
    return list(seen.values())


def p_wave_modulus(material: str, params: dict) -> float:
    """c_11 = E (1 - nu) / ((1 + nu)(1 - 2 nu)) of the (matrix) material at F = I, MPa."""
    E = params.get("E", params.get("E_m"))
    nu = params.get("nu", params.get("nu_m"))
    if E is None or nu is None:
        raise ExportError(f"material {material!r}: no E/nu (or E_m/nu_m) to size a contact penalty; "
                          "give the Contact a penalty_value (MPa/mm)")
    E, nu = float(E), float(nu)
    return E * (1 - nu) / ((1 + nu) * (1 - 2 * nu))


def dead_traction_forces(model: Model, surface: str, vector) -> tuple[np.ndarray, np.ndarray]:
    """Consistent nodal forces of a dead traction t (MPa) on a surface's reference area:
    f_a = sum over faces of int N_a t dA (2x2 Gauss, exact for bilinear faces).
    Returns (node ids, forces (k, 3))."""
    from msfe.fe import hex8

    fn = model.mesh.face_nodes(surface)
    X = model.mesh.nodes[fn]  # (nf, 4, 3)
    w = np.zeros(fn.shape)
    for s, t in hex8.QUAD_GAUSS:
        N, dN = hex8.quad_shape(s, t)
        a1 = np.einsum("b,fbk->fk", dN[:, 0], X)
        a2 = np.einsum("b,fbk->fk", dN[:, 1], X)
        w += np.linalg.norm(np.cross(a1, a2), axis=1)[:, None] * N[None, :]
    nodes, inv = np.unique(fn, return_inverse=True)
    area = np.bincount(inv.ravel(), w.ravel(), minlength=len(nodes))
    return nodes, area[:, None] * np.asarray(vector, dtype=float)[None, :]


def nodal_areas(mesh, surface: str) -> tuple[np.ndarray, np.ndarray]:
    """Tributary (consistent) area of every node of a surface: (node ids, area mm^2)."""
    from msfe.fe.model import Model as _M

    m = _M(mesh, [])
    nodes, f = dead_traction_forces(m, surface, (1.0, 0.0, 0.0))
    return nodes, f[:, 0]
