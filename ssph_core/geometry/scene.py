"""A scene's ``domain.shapes``: the list of primitives and set operations, read into a :class:`Geometry`.

::

    [[domain.shapes]]
    kind = "box"                  # ball (disc), box, polygon, halfspace
    lower = [0.0, 0.0]
    upper = [2.0, 1.0]

    [[domain.shapes]]
    kind = "ball"
    center = [0.5, 0.5]
    radius = 0.15
    op = "difference"             # union (default), intersection, difference: with everything before it

The shapes combine left to right.  Every shape must lie in the box
``domain.lower`` … ``domain.upper``, which holds the particle lattice the
domain clips (:func:`ssph_core.geometry.fill.clipped_lattice`).
"""
from __future__ import annotations

import math

import numpy as np

from ..errors import SceneError
from .shapes import Ball, Combined, Geometry, HalfSpace, Polygon, box

#: Keys each kind of shape takes (besides ``kind`` and ``op``), with what they are.
KINDS = {
    "ball": {"center": "its centre (d numbers)", "radius": "its radius (> 0)"},
    "box": {"lower": "its lower corner (d numbers)", "upper": "its upper corner (d numbers)"},
    "polygon": {"vertices": "its corners in order ([[x, y], ...], ≥ 3; 2-D only)"},
    "halfspace": {"normal": "its outward normal n (d numbers)", "offset": "b: the inside is n·x < b"},
}
ALIASES = {"disc": "ball", "sphere": "ball", "interval": "ball", "rectangle": "box"}
OPS = ("union", "intersection", "difference")


def _floats(key: str, value, size: int | None) -> np.ndarray:
    try:
        arr = np.asarray(value, float)
    except (TypeError, ValueError):
        raise SceneError(f"{key} = {value!r}: expected a list of numbers") from None
    if arr.ndim != 1 or (size is not None and arr.size != size) or not np.all(np.isfinite(arr)):
        raise SceneError(f"{key} = {value!r}: expected {size or 'some'} finite numbers")
    return arr


def _number(key: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SceneError(f"{key} = {value!r}: expected a finite number")
    return float(value)


def shape(key: str, table, dim: int) -> tuple[Geometry, str]:
    """One shape table: the primitive and its operation.

    Raises
    ------
    SceneError
        Naming ``key`` and the offending entry.
    """
    if not isinstance(table, dict):
        raise SceneError(f"{key}: expected a table with 'kind' and the shape's keys")
    kind = table.get("kind")
    kind = ALIASES.get(kind, kind) if isinstance(kind, str) else kind
    if not isinstance(kind, str) or kind not in KINDS:
        raise SceneError(f"{key}.kind = {table.get('kind')!r}: allowed: {', '.join(KINDS)} "
                         f"(or {', '.join(ALIASES)})")
    op = table.get("op", "union")
    if op not in OPS:
        raise SceneError(f"{key}.op = {op!r}: allowed: {', '.join(OPS)}")
    wanted = KINDS[kind]
    extra = set(table) - set(wanted) - {"kind", "op"}
    if extra:
        raise SceneError(f"{key}: unknown key{'s' * (len(extra) > 1)} {', '.join(sorted(extra))} for a {kind}; "
                         f"it takes " + "; ".join(f"{k}: {v}" for k, v in wanted.items()))
    for k, what in wanted.items():
        if k not in table:
            raise SceneError(f"{key}.{k}: required for a {kind} ({what})")
    if kind == "ball":
        radius = _number(f"{key}.radius", table["radius"])
        if radius <= 0:
            raise SceneError(f"{key}.radius = {radius}: must be > 0")
        return Ball(_floats(f"{key}.center", table["center"], dim), radius), op
    if kind == "box":
        lo, hi = _floats(f"{key}.lower", table["lower"], dim), _floats(f"{key}.upper", table["upper"], dim)
        if not np.all(hi > lo):
            raise SceneError(f"{key}: upper {hi.tolist()} must exceed lower {lo.tolist()} on every axis")
        return box(lo, hi), op
    if kind == "halfspace":
        n = _floats(f"{key}.normal", table["normal"], dim)
        if not np.linalg.norm(n) > 0:
            raise SceneError(f"{key}.normal = {n.tolist()}: must not be zero")
        return HalfSpace(n, _number(f"{key}.offset", table["offset"])), op
    if dim != 2:
        raise SceneError(f"{key}: a polygon is 2-D; this domain is {dim}-D")
    try:
        v = np.asarray(table["vertices"], float)
    except (TypeError, ValueError):
        raise SceneError(f"{key}.vertices: expected a list of [x, y] pairs") from None
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3 or not np.all(np.isfinite(v)):
        raise SceneError(f"{key}.vertices: expected at least 3 finite [x, y] pairs, got {table['vertices']!r}")
    if np.any(np.linalg.norm(np.roll(v, -1, axis=0) - v, axis=1) == 0):
        raise SceneError(f"{key}.vertices: two consecutive vertices coincide")
    crossing = _self_intersection(v)
    if crossing is not None:
        raise SceneError(f"{key}.vertices: edges {crossing[0]} and {crossing[1]} cross; a polygon must be simple "
                         f"(for a figure of eight, give its two lobes as two polygons)")
    return Polygon(v), op


def _self_intersection(v: np.ndarray):
    """The first pair of non-adjacent edges of the closed polyline ``v`` that touch or cross, else None."""
    e = len(v)

    def orient(a, b, c):
        return np.sign((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    def on_segment(a, b, c):
        return min(a[0], b[0]) <= c[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= c[1] <= max(a[1], b[1])

    for i in range(e):
        a, b = v[i], v[(i + 1) % e]
        for j in range(i + 1, e):
            if j == i or (j + 1) % e == i or (i + 1) % e == j:
                continue                           # adjacent edges share a vertex
            c, d = v[j], v[(j + 1) % e]
            o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
            if (o1 != o2 and o3 != o4) or (o1 == 0 and on_segment(a, b, c)) or (o2 == 0 and on_segment(a, b, d)) \
                    or (o3 == 0 and on_segment(c, d, a)) or (o4 == 0 and on_segment(c, d, b)):
                return i, j
    return None


def geometry(dom: dict, dim: int) -> Geometry | None:
    """The domain's geometry from ``domain.shapes`` (None when it has none: the box itself).

    Parameters
    ----------
    dom : dict
        The scene's ``[domain]`` table (validated keys).
    dim : int

    Returns
    -------
    Geometry or None
    """
    shapes = dom.get("shapes")
    if not shapes:
        return None
    if not isinstance(shapes, list):
        raise SceneError("domain.shapes: expected a list of shape tables ([[domain.shapes]] entries)")
    out = None
    for k, table in enumerate(shapes):
        g, op = shape(f"domain.shapes[{k}]", table, dim)
        if out is None:
            if op != "union":
                raise SceneError(f"domain.shapes[0].op = {op!r}: the first shape starts the domain; "
                                 f"leave out its op")
            out = g
        else:
            out = Combined(out, g, op)
    return out
