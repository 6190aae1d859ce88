"""burgers1d-random-ic through the shocks: remedies measured and not adopted (issue 20, docs/stability.md).

    python docs/validation/shock_remedies.py tails [--orders 3,5]
    python docs/validation/shock_remedies.py split [--orders 5,6,8,10]
    python docs/validation/shock_remedies.py limiter REF [--orders 1-10] [--mode scale|filter] [--tolerance 0]

* ``tails``: how far the (stable, unlimited) expansion leaves the initial range
  at the tensor Gauss nodes with q + 1 and q + 4 points per germ, at every
  snapshot: the values far out in the germs' tails.
* ``split``: the energy-conserving split form of the advection,
  −(u u_x + (u²)_x)/3, with exact quadrature products (every term projected
  exactly, the viscosity ≥ 0 at every node): whether it stays finite, and the
  node with the largest value over time against the basis' energy.
* ``limiter``: a bounds-preserving limiter after every step (the initial range
  at the q + 4-point nodes; ``scale``: each particle's non-mean coefficients
  scaled toward its mean, Zhang–Shu; ``filter``: the least exponential filter
  of that particle's coefficients that brings it in range), against the
  Monte Carlo reference REF (``ssph mc burgers1d-random-ic --samples 40000
  --seed 1000000 --workers 2 --out REF``).

The limiter and the split form live here, not in the core: they were measured
and lost (docs/stability.md says how).
"""
import argparse

import numpy as np

import ssph_core
from ssph_core import StabilityError, dx, Field, hookimpl, laplacian, Param
from ssph_core.contract.registry import activate
from ssph_core.engine import run as engine_run
from ssph_core.engine.problem import Problem
from ssph_core.stochastic.basis import tensor_grid
from ssph_plugins.burgers1d import Burgers1D


class SplitForm(Burgers1D):
    """1-D Burgers with the advection in the split form −(u u_x + (u²)_x)/3 (energy-conserving)."""
    name = "burgers1d_split_form"

    def rhs(self):
        u = Field("u")
        viscous = 0.5 * Param("nu_quad") * (u * u * laplacian(u) + laplacian(u * u * u) - u * laplacian(u * u))
        return {"u": -(1 / 3) * (u * dx(u) + dx(u * u)) + Param("nu_linear") * laplacian(u) + viscous}


class Plugin:
    @hookimpl
    def ssph_operators(self):
        return [SplitForm]


def orders(text):
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(x) for x in text.split(",")]


def nodes_of(basis, extra):
    nodes, weights = tensor_grid([g.gauss(int(d) + 1 + extra) for g, d in zip(basis.germs, basis.degree)])
    return nodes, weights, basis.evaluate(nodes).T          # (P, Q)


def tails(args):
    for q in orders(args.orders):
        scene = ssph_core.load_scene("burgers1d-random-ic", {"time.snapshots": 11})
        sol = ssph_core.solve(scene, order=q)
        basis = Problem(scene).basis(q)
        for extra in (0, 3):
            _, _, phi = nodes_of(basis, extra)
            v0 = sol.coeffs[0, :, 0, :] @ phi
            out = []
            for c in sol.coeffs[:, :, 0, :]:
                v = c @ phi
                out.append(max(v.max() - v0.max(), v0.min() - v.min()))
            print(f"q={q} nodes per germ {q + 1 + extra:2d}: initial range ±{v0.max():.3f}; "
                  f"beyond it at t = 0, 0.05, …, 0.5: " + " ".join(f"{o:+.3f}" for o in out), flush=True)


def split(args):
    with activate(Plugin()):
        for q in orders(args.orders):
            scene = ssph_core.load_scene("burgers1d-random-ic", {"operator": "burgers1d_split_form",
                                                                 "stochastic.products": "quadrature"})
            try:
                sol = ssph_core.solve(scene, order=q)
                print(f"q={q:2d} split form, quadrature products: finite, solve {sol.timings['solve_s']:.2f} s")
            except StabilityError as exc:
                print(f"q={q:2d} split form, quadrature products: {str(exc)[:72]}", flush=True)
                t_last = exc.time or 0.3
                scene = ssph_core.load_scene("burgers1d-random-ic", {
                    "operator": "burgers1d_split_form", "stochastic.products": "quadrature",
                    "time.t_end": round(0.05 * int(t_last / 0.05 - 1e-9), 3) or 0.05, "time.snapshots": 4})
                sol = ssph_core.solve(scene, order=q)
                basis = Problem(scene).basis(q)
                nodes, w, phi = nodes_of(basis, q)          # the quadrature's own 2q + 1 points
                for t, c in zip(sol.t, sol.coeffs[:, :, 0, :]):
                    v = c @ phi
                    k = int(np.argmax(np.abs(v).max(axis=0)))
                    print(f"      t={t:.3f}: energy Σ_n w_n Σ_j u_j(ξ_n)² = {np.sum(w * np.sum(v ** 2, 0)):.4f}; "
                          f"largest |u| {np.abs(v).max():.3g} at ξ = {np.round(nodes[k], 2).tolist()} "
                          f"(weight {w[k]:.1e})", flush=True)


def limiter(args):
    ref = ssph_core.Solution.load(args.reference)
    original = engine_run._with_filter
    seen = {}

    def with_limiter(problem, algebra, step, dt):
        step = original(problem, algebra, step, dt)
        basis = getattr(algebra, "basis", None)
        if basis is None:
            return step
        _, _, phi = nodes_of(basis, 3)
        degree = basis.indices.sum(axis=1) / max(basis.indices.sum(axis=1).max(), 1)
        box = {}
        seen.update(limited=0, theta=1.0)

        def limited(rhs, t, u, dt_):
            if "lo" not in box:
                v0 = u[0] @ phi
                pad = args.tolerance * (v0.max() - v0.min())
                box["lo"], box["hi"] = v0.min() - pad, v0.max() + pad
            out = step(rhs, t, u, dt_)
            c = out[0]
            v = c @ phi
            lo, hi = box["lo"], box["hi"]
            bad = (v.max(1) > hi) | (v.min(1) < lo)
            if not bad.any():
                return out
            seen["limited"] += int(bad.sum())
            if args.mode == "scale":
                m = c[bad, :1]
                dev = v[bad] - m
                with np.errstate(divide="ignore", invalid="ignore"):
                    th = np.where(v[bad] > hi, (hi - m) / dev, np.where(v[bad] < lo, (lo - m) / dev, 1.0))
                theta = np.clip(np.nan_to_num(th.min(1), nan=0.0), 0.0, 1.0)
                c[bad, 1:] *= theta[:, None]
                seen["theta"] = min(seen["theta"], float(theta.min()))
            else:
                sub = c[bad]
                todo = np.ones(len(sub), bool)
                for strength in 0.01 * 2.0 ** np.arange(16):
                    trial = sub * np.exp(-strength * degree ** 8)
                    tv = trial @ phi
                    ok = todo & (tv.max(1) <= hi) & (tv.min(1) >= lo)
                    sub[ok] = trial[ok]
                    todo &= ~ok
                    if not todo.any():
                        break
                sub[todo, 1:] = 0.0
                c[bad] = sub
            return out
        return limited

    engine_run._with_filter = with_limiter
    try:
        for q in orders(args.orders):
            scene = ssph_core.load_scene("burgers1d-random-ic")
            try:
                sol = ssph_core.solve(scene, order=q)
                e = ssph_core.errors(sol, ref)
                print(f"q={q:2d} limiter ({args.mode}, tolerance {args.tolerance:g}): solve "
                      f"{sol.timings['solve_s']:6.2f} s  mean {e['mean']:.2e}  std {e['std']:.2e}  "
                      f"(limited {seen['limited']} particle-steps)", flush=True)
            except StabilityError as exc:
                print(f"q={q:2d} limiter ({args.mode}, tolerance {args.tolerance:g}): {str(exc)[:72]}", flush=True)
    finally:
        engine_run._with_filter = original


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=("tails", "split", "limiter"))
    ap.add_argument("reference", nargs="?")
    ap.add_argument("--orders", default=None)
    ap.add_argument("--mode", choices=("scale", "filter"), default="scale")
    ap.add_argument("--tolerance", type=float, default=0.0)
    args = ap.parse_args()
    args.orders = args.orders or {"tails": "3,5", "split": "5,6,8,10", "limiter": "1-10"}[args.what]
    if args.what == "limiter" and not args.reference:
        ap.error("limiter needs the Monte Carlo reference's run directory")
    {"tails": tails, "split": split, "limiter": limiter}[args.what](args)


if __name__ == "__main__":
    main()
