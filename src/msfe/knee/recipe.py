"""Knee recipes (TOML): loading and validation with errors naming the file, key and fix.

A recipe is a nested dict. SCHEMA lists every key: (kind, low, high, required) with kind
"float", "int", "str", "vec2", "vec3" or "dir" (a 3-vector or the keyword
"flexion_arc"). Units: mm and degrees. See fe_models/default_knee/knee.toml.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np


class RecipeError(ValueError):
    """A recipe that cannot be built: the message names the file, the key and the fix."""


F, I, S, V2, V3, D = "float", "int", "str", "vec2", "vec3", "dir"
INF = float("inf")

_PLATEAU = {
    "centre_xz": (V2, -INF, INF, True),
    "semi_axis_ap": (F, 5.0, 60.0, True),
    "semi_axis_ml": (F, 5.0, 60.0, True),
    "bone_y": (F, -200.0, 50.0, True),
    "slope_deg": (F, -20.0, 20.0, True),
    "curvature_sagittal": (F, -0.5, 0.5, True),
    "curvature_frontal": (F, -0.5, 0.5, True),
    "thickness": (F, 0.3, 8.0, True),
    "taper": (F, 0.0, 0.9, True),
    "layers": (I, 1, 50, True),
    "core_cells": (I, 1, 200, True),
    "ring_cells": (I, 1, 200, True),
    "split_line": (D, None, None, True),
}
_MENISCUS = {
    "centre_xz": (V2, -INF, INF, False),
    "inner_radius": (F, 1.0, 60.0, True),
    "outer_radius": (F, 2.0, 80.0, True),
    "opening_direction_deg": (F, -360.0, 360.0, True),
    "opening_deg": (F, 1.0, 300.0, True),
    "height_inner": (F, 0.2, 15.0, True),
    "height_outer": (F, 0.5, 20.0, True),
    "min_height": (F, 0.05, 10.0, True),
    "layers": (I, 1, 50, True),
    "cells_circumferential": (I, 4, 2000, True),
    "cells_radial": (I, 1, 200, True),
    "horn_attachment_offset": (F, 0.0, 50.0, True),
    "edge_relief_width": (F, 0.0, 20.0, False),
    "edge_relief_radius": (F, 0.5, 100.0, False),
    "horn_taper_deg": (F, 0.0, 120.0, False),
    "horn_height_ratio": (F, 0.05, 1.0, False),
}
SCHEMA = {
    "model": {
        "name": (S, None, None, True),
        "side": (S, None, None, True),
        "description": (S, None, None, False),
    },
    "frames": {
        "medial_epicondyle": (V3, -INF, INF, True),
        "lateral_epicondyle": (V3, -INF, INF, True),
        "hip_centre": (V3, -INF, INF, True),
    },
    "pose": {"flexion_deg": (F, -10.0, 120.0, True), "gap": (F, 0.0, 5.0, True),
             "meniscus_gap": (F, 0.0, 5.0, False)},
    "femur": {
        "radius": (F, 5.0, 60.0, True),
        "thickness": (F, 0.3, 8.0, True),
        "frontal_radius": (F, 5.0, 500.0, True),
        "condyle_centre_x": (F, 1.0, 60.0, True),
        "condyle_half_width": (F, 1.0, 40.0, True),
        "condyle_outer_half_width": (F, 1.0, 60.0, False),
        "theta_posterior_deg": (F, -170.0, 0.0, True),
        "theta_notch_deg": (F, -90.0, 90.0, True),
        "theta_anterior_deg": (F, 0.0, 170.0, True),
        "blend_deg": (F, 0.5, 45.0, True),
        "groove_depth": (F, 0.0, 15.0, True),
        "groove_width": (F, 1.0, 40.0, True),
        "layers": (I, 1, 50, True),
        "cells_theta_condyle": (I, 1, 500, True),
        "cells_theta_trochlea": (I, 1, 500, True),
        "cells_x_condyle": (I, 1, 500, True),
        "cells_x_notch": (I, 1, 500, True),
        "split_line": (D, None, None, True),
    },
    "tibia.medial": _PLATEAU,
    "tibia.lateral": _PLATEAU,
    "patella": {
        "semi_axis_ml": (F, 3.0, 40.0, True),
        "semi_axis_pd": (F, 3.0, 40.0, True),
        "centre_theta_deg": (F, -180.0, 180.0, True),
        "thickness": (F, 0.3, 10.0, True),
        "taper": (F, 0.0, 0.9, True),
        "layers": (I, 1, 50, True),
        "core_cells": (I, 1, 200, True),
        "ring_cells": (I, 1, 200, True),
        "split_line": (D, None, None, True),
        "quadriceps_insertion": (V3, -INF, INF, False),
    },
    "meniscus.medial": _MENISCUS,
    "meniscus.lateral": _MENISCUS,
}
LIGAMENT_BODIES = ("femur", "tibia", "patella")


def _get(d: dict, dotted: str):
    for part in dotted.split("."):
        if not isinstance(d, dict) or part not in d:
            return None
        d = d[part]
    return d


def _check_value(path, where, kind, lo, hi, val):
    def bad(msg):
        raise RecipeError(f"{path}: [{where}] {msg}")

    if kind == S:
        if not isinstance(val, str) or not val:
            bad(f"must be a non-empty string, got {val!r}")
        return val
    if kind in (F, I):
        if isinstance(val, bool) or not isinstance(val, int | float):
            bad(f"must be a number, got {val!r}")
        if kind == I and not isinstance(val, int):
            bad(f"must be an integer, got {val!r}")
        if not (lo <= val <= hi):
            bad(f"= {val} is outside the allowed range [{lo}, {hi}]; check the value and unit")
        return val
    if kind == D:
        if val == "flexion_arc":
            return val
        kind = V3
    n = 2 if kind == V2 else 3
    if not isinstance(val, list) or len(val) != n or not all(
        isinstance(v, int | float) and not isinstance(v, bool) for v in val
    ):
        extra = ' or the keyword "flexion_arc"' if kind == V3 and where.endswith("split_line") else ""
        bad(f"must be a list of {n} numbers{extra}, got {val!r}")
    arr = np.asarray(val, float)
    if where.endswith("split_line") and np.linalg.norm(arr) == 0:
        bad("must be a non-zero direction")
    return arr


def validate(raw: dict, path="recipe") -> dict:
    """Check every key of SCHEMA; returns a flat dict "section.key" -> value (numpy vectors)."""
    out: dict = {}
    for section, keys in SCHEMA.items():
        sec = _get(raw, section)
        if sec is None or not isinstance(sec, dict):
            raise RecipeError(f"{path}: missing section [{section}]; see fe_models/default_knee/knee.toml")
        unknown = sorted(set(k for k, v in sec.items() if not isinstance(v, dict)) - set(keys))
        if unknown:
            raise RecipeError(
                f"{path}: [{section}] unknown key(s) {unknown}; allowed: {sorted(keys)}"
            )
        for key, (kind, lo, hi, required) in keys.items():
            if key not in sec:
                if required:
                    raise RecipeError(f"{path}: [{section}] missing key {key!r} ({kind})")
                continue
            out[f"{section}.{key}"] = _check_value(path, f"{section}.{key}", kind, lo, hi, sec[key])
    if out["model.side"] not in ("right", "left"):
        raise RecipeError(f"{path}: [model] side must be \"right\" or \"left\", got {out['model.side']!r}")
    if out["model.side"] == "left":
        raise RecipeError(
            f"{path}: [model] side = \"left\": the parametric knee is built as a right knee; "
            "build it as right and mirror explicitly (x -> -x) downstream"
        )
    fem = "femur."
    if not out[fem + "theta_posterior_deg"] < out[fem + "theta_notch_deg"] < out[fem + "theta_anterior_deg"]:
        raise RecipeError(
            f"{path}: [femur] need theta_posterior_deg < theta_notch_deg < theta_anterior_deg"
        )
    if out[fem + "condyle_half_width"] >= out[fem + "condyle_centre_x"]:
        raise RecipeError(
            f"{path}: [femur] condyle_half_width must be smaller than condyle_centre_x "
            "(the condyles would close the intercondylar notch)"
        )
    for side in ("medial", "lateral"):
        m = f"meniscus.{side}."
        if out[m + "outer_radius"] <= out[m + "inner_radius"]:
            raise RecipeError(f"{path}: [meniscus.{side}] outer_radius must exceed inner_radius")
        if out[m + "height_outer"] < out[m + "height_inner"]:
            raise RecipeError(
                f"{path}: [meniscus.{side}] height_outer must be >= height_inner (wedge section)"
            )
    for side in ("medial", "lateral"):
        if isinstance(out[f"tibia.{side}.split_line"], str):
            raise RecipeError(
                f"{path}: [tibia.{side}] split_line must be a vector, e.g. [0, 0, 1] "
                "(antero-posterior); \"flexion_arc\" is for the femur and patella"
            )
    out["ligaments"] = _ligaments(raw.get("ligaments", {}), path)
    return out


def _ligaments(lig: dict, path) -> dict:
    if not isinstance(lig, dict):
        raise RecipeError(f"{path}: [ligaments] must be a table of name = {{body = [x, y, z], ...}}")
    out = {}
    for name, ends in lig.items():
        if not isinstance(ends, dict) or len(ends) != 2:
            raise RecipeError(
                f"{path}: [ligaments] {name} must name exactly two bodies with a point each, "
                f"e.g. {name} = {{ femur = [x, y, z], tibia = [x, y, z] }}"
            )
        pts = {}
        for body, p in ends.items():
            if body not in LIGAMENT_BODIES:
                raise RecipeError(
                    f"{path}: [ligaments] {name}: unknown body {body!r}; use {LIGAMENT_BODIES}"
                )
            pts[body] = _check_value(path, f"ligaments.{name}.{body}", V3, -INF, INF, p)
        out[name] = pts
    return out


def load_recipe(path) -> dict:
    """Read and validate a recipe TOML file; the result keeps the file path under "path"."""
    path = Path(path)
    if path.is_dir():
        path = path / "knee.toml"
    if not path.exists():
        raise RecipeError(f"{path}: no such recipe file; give a knee.toml or its folder")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise RecipeError(f"{path}: not valid TOML ({exc})") from exc
    rec = validate(raw, path)
    rec["path"] = str(path)
    return rec
