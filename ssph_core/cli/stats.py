"""``ssph stats RUN_DIR``: the Sobol table and quantiles at points of a saved run.

Prints, at one snapshot (default t_end):

* the Sobol indices of every input for every field, first-order and total,
  as the variance-weighted spatial summary (``Solution.sobol_summary``); a
  random field's KL germs together, and one by one with ``--germs``;
* at each ``--at`` point (the nearest particle): mean, std and the
  quantiles ``--q`` of the surrogate (or of a Monte Carlo run's kept
  samples), and P(u > v) for each ``--exceeds v``.

What a run cannot answer is said in one line (a Monte Carlo run has no
Sobol indices; one without kept samples has no quantiles) and the rest is
printed; when nothing can be answered it is an error (exit code 2).
"""
from __future__ import annotations

import json
import math

import numpy as np

from ..errors import SSPHError


def parse_point(text: str) -> dict[str, float]:
    """``"x=0.25"`` or ``"x=0.25,y=0.5"`` → ``{"x": 0.25, "y": 0.5}``.

    Raises
    ------
    SSPHError
        For anything else (a coordinate other than x, y, z, a repeat, a value that is not a finite number).
    """
    point = {}
    for part in str(text).split(","):
        name, sep, value = part.partition("=")
        name = name.strip()
        if not sep or name not in ("x", "y", "z") or name in point:
            raise SSPHError(f"--at {text!r}: expected coordinates like x=0.25 or x=0.25,y=0.5")
        try:
            number = float(value)
        except ValueError:
            raise SSPHError(f"--at {text!r}: {value.strip()!r} is not a number") from None
        if not math.isfinite(number):
            raise SSPHError(f"--at {text!r}: coordinates must be finite")
        point[name] = number
    return point


def _time_index(sol, time) -> int:
    """The snapshot nearest to ``time`` (default the last)."""
    if time is None:
        return len(sol.t) - 1
    if not sol.t[0] - 1e-12 <= time <= sol.t[-1] + 1e-12:
        raise SSPHError(f"--time {time:g}: outside the snapshots, t = {sol.t[0]:g} … {sol.t[-1]:g}")
    return int(np.argmin(np.abs(np.asarray(sol.t) - time)))


def _number(value: float):
    """``value``, or None where it is NaN (JSON has no NaN)."""
    return None if value != value else value


def sobol_table(sol, k: int, group_fields: bool = True) -> list[dict]:
    """Rows ``{input, field, first, total}`` of the spatial summary at snapshot ``k`` (None: no variance)."""
    first = sol.sobol_summary("first", group_fields)
    total = sol.sobol_summary("total", group_fields)
    return [{"input": name, "field": f, "first": _number(float(first[name][k, fi])),
             "total": _number(float(total[name][k, fi]))}
            for fi, f in enumerate(sol.fields) for name in first]


def point_rows(sol, particles, points, k: int, q, exceeds, samples: int, seed: int) -> list[dict]:
    """Rows of quantiles, mean, std and exceedance at each point's nearest particle (one draw for all)."""
    from ..output.chaos import values_at
    values = values_at(sol, particles, samples=samples, seed=seed, t_index=k)     # (S, points, F)
    quant = np.quantile(values, q, axis=0)
    rows = []
    for c, (point, j) in enumerate(zip(points, particles)):
        for fi, f in enumerate(sol.fields):
            rows.append({"point": point, "particle": int(j), "x": np.asarray(sol.x_at(k)[j]).tolist(), "field": f,
                         "mean": float(sol.mean[k, j, fi]), "std": float(sol.std[k, j, fi]),
                         "quantiles": {f"{p:g}": float(quant[i, c, fi]) for i, p in enumerate(q)},
                         "exceeds": {f"{v:g}": float(np.mean(values[:, c, fi] > v)) for v in exceeds}})
    return rows


def main(args, load_run) -> int:
    """Run ``ssph stats`` for the parsed ``args`` (``load_run(path)`` reads the saved run)."""
    sol = load_run(args.run_dir)
    k = _time_index(sol, args.time)
    q = args.q or [0.05, 0.5, 0.95]
    if any(not 0 <= p <= 1 for p in q):
        raise SSPHError(f"--q {' '.join(map(str, q))}: probabilities must be in [0, 1]")
    from ..output.chaos import check_threshold, nearest_particle
    points = [parse_point(p) for p in (args.at or [])]
    particles = [nearest_particle(sol, p, k) for p in points]      # a bad point is an error, before any work
    exceeds = [check_threshold(v) for v in (args.exceeds or [])]
    method = sol.meta.get("method", "?")
    scene = sol.meta.get("scene", {}).get("name", "?")
    report: dict = {"scene": scene, "method": method, "t": float(sol.t[k]), "notes": []}
    if sol.partial:
        report["notes"].append(f"a partial run: {sol.meta['partial'].get('reason', 'interrupted')}")
    try:
        report["sobol"] = sobol_table(sol, k, group_fields=not args.germs)
        unused = sol.meta.get("problem", {}).get("unused_inputs", [])
        if unused:
            report["notes"].append(f"the run does not depend on {', '.join(unused)} (their indices are 0)")
        if not report["sobol"]:
            report["notes"].append("the run has no random inputs: it is deterministic (no Sobol indices)")
        elif all(r["first"] is None for r in report["sobol"]):
            report["notes"].append(f"no variance at t = {sol.t[k]:g}: the Sobol indices are undefined")
    except SSPHError as exc:
        report["notes"].append(f"Sobol indices: {exc}")
    if points:
        try:
            report["points"] = point_rows(sol, particles, points, k, q, exceeds, args.samples, args.seed)
            report["quantile_source"] = (f"{sol.samples.shape[0]} kept Monte Carlo samples"
                                         if sol.coeffs is None else
                                         f"{args.samples} surrogate samples, seed {args.seed}")
        except SSPHError as exc:
            report["notes"].append(f"quantiles: {exc}")
    if "sobol" not in report and "points" not in report:
        hint = "" if points else "; give --at POINT for quantiles at a point"
        raise SSPHError("; ".join(report["notes"]) + hint)
    if args.json:
        print(json.dumps(report, indent=2, allow_nan=False))
    else:
        _print(sol, report, q, exceeds)
    return 0


def _print(sol, report, q, exceeds) -> None:
    """The human-readable report."""
    head = f"{report['scene']} ({report['method']}), t = {report['t']:g}"
    if report.get("sobol"):
        n = sol.mean.shape[1]
        print(f"{head}: Sobol indices, variance-weighted over the {n} particles")
        width = max([len("input")] + [len(r["input"]) for r in report["sobol"]])
        fw = max([len("field")] + [len(f) for f in sol.fields])
        print(f"  {'input':<{width}}  {'field':<{fw}}  {'first':>7}  {'total':>7}")
        def cell(v):
            return f"{'—':>7}" if v is None else f"{v:7.4f}"
        for r in report["sobol"]:
            print(f"  {r['input']:<{width}}  {r['field']:<{fw}}  {cell(r['first'])}  {cell(r['total'])}")
        for f in sol.fields:
            firsts = [r["first"] for r in report["sobol"] if r["field"] == f]
            if firsts and None not in firsts:
                print(f"  sum of first-order indices ({f}): {sum(firsts):.4f} (1 − sum = the share of "
                      f"interactions)")
    for note in report["notes"]:
        print(f"{head}: {note}")
    if "points" in report:
        print(f"{head}: quantiles from {report['quantile_source']}")
        cols = [f"q={p:g}" for p in q] + ["mean", "std"] + [f"P(>{v:g})" for v in exceeds]
        print("  " + f"{'point':<16}{'particle at':<22}{'field':<7}" + "".join(f"{c:>11}" for c in cols))
        for r in report["points"]:
            asked = ",".join(f"{a}={v:g}" for a, v in r["point"].items())
            where = asked.ljust(16) + ", ".join(f"{a}={v:.4g}" for a, v in zip("xyz", r["x"]))
            where = where.ljust(38)
            vals = [r["quantiles"][f"{p:g}"] for p in q] + [r["mean"], r["std"]] + \
                   [r["exceeds"][f"{v:g}"] for v in exceeds]
            print("  " + f"{where}{r['field']:<7}" + "".join(f"{v:11.5g}" for v in vals))
