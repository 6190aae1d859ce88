"""burgers1d-random-ic through the shocks: remedies measured and not adopted (issue 20, docs/stability.md).

    python docs/validation/shock_remedies.py tails [--orders 3,5]
    python docs/validation/shock_remedies.py split [--orders 5,6,8,10]
    python docs/validation/shock_remedies.py limiter REF [--orders 1-10] [--mode scale|filter] [--tolerance 0]
    python docs/validation/shock_remedies.py clip REF [--orders 3,5,6,8,10] [--tolerance 0.3] [--below 1e-4]
    python docs/validation/shock_remedies.py closure REF [--orders 2,3,5,6,8] [--tolerance 0.2]
    python docs/validation/shock_remedies.py elements REF [--orders 2,3,5] [--split 4x1] [--cut inf] [--quadrature]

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
* ``clip`` (session 13): quadrature products (``stochastic.products =
  "quadrature"``) whose node values are clipped to the initial range at those
  nodes, widened by ``tolerance`` times its span, before the pointwise
  right-hand side sees them: the coefficients are left alone, only what the
  tails feed into the right-hand side is bounded.
* ``closure`` (session 13): the intrusive polynomial moment method with a
  bounded entropy (Poëtte, Després & Lucor 2009): the node values are
  ``u(ξ) = a + (b − a) / (1 + exp(−Σ v_α Φ_α(ξ)))``, bounded in [a, b] (the
  initial range at the nodes widened by ``tolerance`` times its span), with the
  dual coefficients v found by Newton's method per particle and evaluation so
  that their moments are the state's coefficients; the pointwise right-hand
  side is projected as in the quadrature products.
* ``elements`` (session 13): multi-element chaos (Wan & Karniadakis 2005):
  the germs' supports split into equal-probability elements (``--split AxB``:
  A for α, B for β), each a separate S-SPH run with its inputs truncated
  normals (``--cut``: the outermost elements end at that many σ; default
  unbounded), mean and variance combined by the law of total variance.

The limiter, the split form, the clip, the closure and the elements live here,
not in the core: they were measured and lost (docs/stability.md says how).
"""
import argparse
import time

import numpy as np
import scipy.stats

import ssph_core
from ssph_core import StabilityError, dx, Field, hookimpl, laplacian, Param
from ssph_core.contract.registry import activate
from ssph_core.engine import rhs as engine_rhs
from ssph_core.engine import run as engine_run
from ssph_core.engine import stability as engine_stability
from ssph_core.engine.plan import plan_rhs
from ssph_core.methods.reference import relative_l2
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


def scene_of(overrides=None):
    """burgers1d-random-ic with Hermite germs (``stochastic.basis = "askey"``), as the remedies here were measured:
    they are remedies for the Hermite expansion's blow-up, which the scene's bounded germs avoid (session 15)."""
    return ssph_core.load_scene("burgers1d-random-ic", {"stochastic.basis": "askey", **(overrides or {})})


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
        scene = scene_of({"time.snapshots": 11})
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
            scene = scene_of({"operator": "burgers1d_split_form",
                                                                 "stochastic.products": "quadrature"})
            try:
                sol = ssph_core.solve(scene, order=q)
                print(f"q={q:2d} split form, quadrature products: finite, solve {sol.timings['solve_s']:.2f} s")
            except StabilityError as exc:
                print(f"q={q:2d} split form, quadrature products: {str(exc)[:72]}", flush=True)
                t_last = exc.time or 0.3
                scene = scene_of({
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
            scene = scene_of()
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


def node_transform_rhs(make_transform):
    """A ``build_rhs`` for quadrature products whose node values pass through ``make_transform(V0)(V)``.

    ``V0``: the initial state's values at the nodes, (fields, particles, nodes); the transform maps
    a field's coefficients U[k] (N, P) and its plain node values to the values the pointwise
    right-hand side sees.
    """
    original = engine_rhs.build_rhs

    def build_rhs(problem, algebra, part="all", terms=None):
        nodes = getattr(algebra, "node_algebra", None)
        if nodes is None:
            return original(problem, algebra, part, terms)
        inner = engine_rhs.execute(plan_rhs(problem, nodes, part, terms), problem, nodes)
        to_nodes, projection = algebra.node_values, algebra.node_projection
        v0 = np.stack([algebra.initial(f) for f in problem.fields]) @ to_nodes
        transform = make_transform(v0, to_nodes, projection)

        def projected(t, U, out=None, derivatives=None):
            values = np.stack([transform(k, U[k], U[k] @ to_nodes) for k in range(U.shape[0])])
            return np.matmul(inner(t, values), projection, out=out)
        return projected
    return original, build_rhs


def with_node_transform(make_transform, run):
    """``run()`` with the engine's right-hand sides built by :func:`node_transform_rhs`."""
    original, patched = node_transform_rhs(make_transform)
    engine_run.build_rhs = engine_stability.build_rhs = patched
    try:
        return run()
    finally:
        engine_run.build_rhs = engine_stability.build_rhs = original


def quadrature_orders(args, label, make_transform, counters=None):
    ref = ssph_core.Solution.load(args.reference)
    for q in orders(args.orders):
        scene = scene_of({"stochastic.products": "quadrature"})
        if counters is not None:
            counters.update(newton=0, calls=0)
        try:
            sol = with_node_transform(make_transform, lambda: ssph_core.solve(scene, order=q))
            e = ssph_core.errors(sol, ref)
            extra = (f"  Newton steps per closure {counters['newton'] / max(counters['calls'], 1):.2f}"
                     if counters is not None else "")
            print(f"q={q:2d} {label}: solve {sol.timings['solve_s']:6.2f} s  mean {e['mean']:.2e}  "
                  f"std {e['std']:.2e}{extra}", flush=True)
        except (StabilityError, np.linalg.LinAlgError) as exc:
            print(f"q={q:2d} {label}: {type(exc).__name__}: {str(exc)[:72]}", flush=True)


def clip(args):
    def make(v0, to_nodes, projection):
        span = v0.max(axis=1, keepdims=True) - v0.min(axis=1, keepdims=True)
        lo = v0.min(axis=1, keepdims=True) - args.tolerance * span
        hi = v0.max(axis=1, keepdims=True) + args.tolerance * span
        if args.below is None:
            return lambda k, coeffs, values: np.clip(values, lo[k], hi[k])
        tail = projection[:, 0] < args.below          # the nodes' weights (Φ_0 = 1): clip only the far tails
        lo, hi = np.where(tail, lo, -np.inf), np.where(tail, hi, np.inf)
        return lambda k, coeffs, values: np.clip(values, lo[k], hi[k])
    where = "" if args.below is None else f", nodes of weight < {args.below:g} only"
    quadrature_orders(args, f"node values clipped (tolerance {args.tolerance:g}{where})", make)


def closure(args):
    counters = {}

    def make(v0, to_nodes, projection):
        span = v0.max() - v0.min()
        a, b = v0.min() - args.tolerance * span, v0.max() + args.tolerance * span
        duals = {}

        def bounded(k, coeffs, values):
            v = duals.get(k)
            if v is None or v.shape != coeffs.shape:
                m = np.clip((coeffs[:, 0] - a) / (b - a), 1e-6, 1 - 1e-6)
                v = np.zeros_like(coeffs)
                v[:, 0] = np.log(m / (1 - m)) / to_nodes[0, 0]
            for _ in range(50):
                sig = 1.0 / (1.0 + np.exp(-(v @ to_nodes)))
                g = (a + (b - a) * sig) @ projection - coeffs
                if np.abs(g).max() < 1e-11:
                    break
                hess = (to_nodes[None] * ((b - a) * sig * (1 - sig))[:, None, :]) @ projection
                v = v - np.linalg.solve(hess, g[..., None])[..., 0]
                counters["newton"] += 1
            else:
                raise StabilityError(f"the closure's Newton iteration did not converge (residual {np.abs(g).max():.1e})")
            counters["calls"] += 1
            duals[k] = v
            return a + (b - a) / (1.0 + np.exp(-(v @ to_nodes)))
        return bounded
    with np.errstate(over="ignore"):
        quadrature_orders(args, f"bounded-entropy closure (tolerance {args.tolerance:g})", make, counters)


def elements(args):
    ref = ssph_core.Solution.load(args.reference)
    split = [int(n) for n in args.split.split("x")]
    inputs = (("alpha", 0.25, 0.1), ("beta", 2 * np.pi, 0.1))
    edges = []
    for n in split:
        e = scipy.stats.norm.ppf(np.linspace(0.0, 1.0, n + 1))
        e[0], e[-1] = -args.cut, args.cut
        edges.append(e)
    extra = {"stochastic.products": "quadrature"} if args.quadrature else {}
    label = f"{args.split} elements{', cut at ±%gσ' % args.cut if np.isfinite(args.cut) else ''}" \
            f"{', quadrature products' if args.quadrature else ''}"
    for q in orders(args.orders):
        start = time.perf_counter()
        means, variances, weights, solve_s, failed = [], [], [], 0.0, None
        for cell in np.ndindex(*split):
            over = dict(extra)
            weight = 1.0
            for (name, mu, sigma), e, c in zip(inputs, edges, cell):
                lo, hi = e[c], e[c + 1]
                weight *= scipy.stats.norm.cdf(hi) - scipy.stats.norm.cdf(lo)
                if len(e) > 2 or np.isfinite(args.cut):
                    over[f"stochastic.inputs.{name}"] = {"dist": "TruncNormal", "mu": mu, "sigma": sigma,
                                                          "lower": mu + sigma * lo, "upper": mu + sigma * hi}
            try:
                sol = ssph_core.solve(scene_of(over), order=q)
            except StabilityError as exc:
                failed = f"element {cell}: {str(exc)[:60]}"
                break
            solve_s += sol.timings["solve_s"]
            means.append(sol.mean[-1])
            variances.append(sol.std[-1] ** 2)
            weights.append(weight)
        if failed:
            print(f"q={q:2d} {label}: {failed}", flush=True)
            continue
        w = np.asarray(weights)[:, None, None] / np.sum(weights)
        m, v = np.asarray(means), np.asarray(variances)
        mean = (w * m).sum(0)
        std = np.sqrt((w * (v + (m - mean) ** 2)).sum(0))
        print(f"q={q:2d} {label}: solves {solve_s:6.2f} s (all elements, {time.perf_counter() - start:.1f} s with "
              f"setup)  mean {relative_l2(mean, ref.mean[-1]):.2e}  std {relative_l2(std, ref.std[-1]):.2e}",
              flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=("tails", "split", "limiter", "clip", "closure", "elements"))
    ap.add_argument("reference", nargs="?")
    ap.add_argument("--orders", default=None)
    ap.add_argument("--mode", choices=("scale", "filter"), default="scale")
    ap.add_argument("--tolerance", type=float, default=None)
    ap.add_argument("--split", default="4x1")
    ap.add_argument("--cut", type=float, default=np.inf)
    ap.add_argument("--quadrature", action="store_true")
    ap.add_argument("--below", type=float, default=None,
                    help="clip: only the nodes whose quadrature weight is below this (default: every node)")
    args = ap.parse_args()
    args.orders = args.orders or {"tails": "3,5", "split": "5,6,8,10", "limiter": "1-10", "clip": "3,5,6,8,10",
                                  "closure": "2,3,5,6,8", "elements": "2,3,5"}[args.what]
    if args.tolerance is None:
        args.tolerance = {"clip": 0.3, "closure": 0.2}.get(args.what, 0.0)
    if args.what in ("limiter", "clip", "closure", "elements") and not args.reference:
        ap.error(f"{args.what} needs the Monte Carlo reference's run directory")
    {"tails": tails, "split": split, "limiter": limiter, "clip": clip, "closure": closure,
     "elements": elements}[args.what](args)


if __name__ == "__main__":
    main()
