"""A property-based testing kit for operator (PDE plugin) authors.

Strategies (hypothesis) and one-line property checks that a plugin's own tests
call on a small scene of theirs::

    from ssph_core import testing
    def test_my_operator():
        testing.check_all("path/to/my-small-scene.toml")

Each check raises ``AssertionError`` with a message saying what differs, by
how much, and where.  The built-in plugins' tests use the same kit.  This
module needs hypothesis (the ``test`` extra).

Checks
------
check_deterministic_reduction
    With every random input replaced by its mean, S-SPH at order 0 (P = 1)
    reduces to the deterministic SPH discretisation (the same terms evaluated
    pointwise on one sample), step by step.
check_galerkin_projection
    For a state inside the basis, the Galerkin right-hand side equals the
    quadrature projection of the sampled right-hand side: of the pointwise
    one for terms of degree ≤ 2 in the fields and random coefficients (a
    product of two fields, or a random coefficient times one field), of the
    algebra's own left-to-right truncated products for terms of degree 3 and
    more (``r * u * u``, ``u * u * dx(u)``).
check_linear_fields
    Every derivative the operator declares reproduces linear fields exactly
    with gradient correction, on jittered particles in the scene's box.
check_particle_order
    The right-hand side does not depend on the order of the particles.
check_exact
    S-SPH agrees with the operator's own exact solution (``Operator.exact``).
check_against_reference
    S-SPH at several orders agrees with the statistics of the plugin author's
    own deterministic solver (independent of ssph), integrated over the random
    inputs by Gauss quadrature in the kit: the check for operators without a
    closed form.  :func:`reference_statistics` gives those statistics alone.
check_kernels
    Every registered SPH kernel (plugins' included) is normalised in each
    dimension it defines, non-negative, compactly supported, and its ``dW``
    is the derivative of its ``W``.

What they can catch
-------------------
The structural checks (deterministic reduction, Galerkin projection, linear
fields, particle order) compare the core's treatment of the terms written
with another evaluation of the same terms: they find bugs of the core (a
wrong triple tensor, coupling or derivative matrix) and of an operator's
use of the core (a derivative along a missing axis), never a term that is the
wrong physics — a wrong sign, a wrong coefficient, a missing term pass them
all.  Only a comparison with an independent solution finds those:
:func:`check_exact` where the operator has a closed form,
:func:`check_against_reference` otherwise.
"""
from __future__ import annotations

import copy

import numpy as np
from hypothesis import strategies as st

from .particles import sph
from .engine.algebra import GalerkinAlgebra, SampleAlgebra
from .engine.rhs import build_rhs
from .engine.problem import Problem
from .errors import SSPHError
from .methods.reference import errors, exact_like
from .output.solution import Solution
from .scene.loading import DISCRETISATION, Scene, load_scene, validate
from .stochastic.basis import make_distribution, tensor_grid
from .contract.registry import registry
from .contract.terms import Derivative, Laplacian

# ---------------------------------------------------------------------- strategies
INPUT_FAMILIES = {
    "Normal": lambda d: {"mu": d(st.floats(-2, 2)), "sigma": d(st.floats(0.05, 1.0))},
    "Uniform": lambda d: (lambda lo, w: {"lower": lo, "upper": lo + w})(d(st.floats(-2, 2)),
                                                                       d(st.floats(0.1, 3))),
    "LogNormal": lambda d: {"mu": d(st.floats(-1, 1)), "sigma": d(st.floats(0.05, 0.6))},
    "Gamma": lambda d: {"shape": d(st.floats(1.0, 5.0))},
    "Beta": lambda d: {"alpha": d(st.floats(1.0, 5.0)), "beta": d(st.floats(1.0, 5.0))},
}


@st.composite
def random_inputs(draw, families=tuple(INPUT_FAMILIES)):
    """A scene table for one random input: ``{"dist": name, **chaospy parameters}``.

    Parameters
    ----------
    families : tuple of str
        Names from ``INPUT_FAMILIES`` to draw from.

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        Of dicts, each a ``stochastic.inputs.<name>`` table.
    """
    name = draw(st.sampled_from(list(families)))
    return {"dist": name, **INPUT_FAMILIES[name](draw)}


@st.composite
def particle_sets(draw, dims=(1, 2, 3), periodic=None, jitter=(0.0, 0.4), h_factor=1.3):
    """Particle sets in 1–3 D on the unit box, regular or jittered by up to ``jitter`` · dx.

    Parameters
    ----------
    dims : tuple of int
        Dimensions to draw from.
    periodic : bool, optional
        Periodic on every axis or none; None draws it.
    jitter : tuple of float
        Range of the jitter, in particle spacings.
    h_factor : float
        Smoothing length over particle spacing.

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        Of :class:`~ssph_core.particles.sph.ParticleSet`.
    """
    dim = draw(st.sampled_from(list(dims)))
    n = draw(st.integers(*{1: (16, 48), 2: (6, 14), 3: (4, 7)}[dim]))
    per = draw(st.booleans()) if periodic is None else periodic
    p = sph.lattice([n] * dim, [0.0] * dim, [1.0] * dim, [per] * dim, h_factor)
    amount = draw(st.floats(*jitter))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    p.x = np.clip(p.x + amount / n * (rng.random(p.x.shape) - 0.5), 1e-9, 1 - 1e-9)
    return p


@st.composite
def coefficient_fields(draw, basis, n_particles: int, scale: float = 1.0):
    """Random PC coefficients (n_particles, P), decaying with total degree.

    Parameters
    ----------
    basis : Basis
        The PC basis (P = ``basis.size``).
    n_particles : int
        Rows.
    scale : float
        Size of the degree-0 coefficients; degree k gets ``scale · 2⁻ᵏ``.

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        Of (n_particles, P) arrays.
    """
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    decay = 0.5 ** basis.indices.sum(axis=1)
    return scale * rng.normal(size=(n_particles, basis.size)) * decay[None, :]


# -------------------------------------------------------------------------- helpers
def _scene(scene, overrides=None) -> Scene:
    """A :class:`Scene`, loading a name or path, with ``overrides`` applied."""
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    return scene.with_overrides(overrides) if overrides else scene


def _random_state(problem: Problem, basis, seed: int) -> np.ndarray:
    """The initial coefficients plus seeded noise that decays with total degree."""
    rng = np.random.default_rng(seed)
    decay = 0.5 ** basis.indices.sum(axis=1)
    base = np.stack([GalerkinAlgebra(problem, basis).initial(f) for f in problem.fields])
    return base + 0.1 * rng.normal(size=base.shape) * decay


def _term_degree(problem: Problem, term) -> int:
    """A term's degree in the fields and random coefficients."""
    random = sum(1 for p in term.params if problem.coefficients[p].random)
    return sum(len(f.fields) for f in term.factors) + random


# --------------------------------------------------------------------------- checks
def check_deterministic_reduction(scene, steps: int = 5, rtol: float = 1e-12) -> None:
    """Order 0 with deterministic inputs (each input at its mean) is deterministic SPH.

    Fails with an AssertionError where the two differ, or where the scene has random fields.

    Parameters
    ----------
    scene : str or Path or Scene
        A small scene of the plugin.
    steps : int
        Time steps compared.
    rtol : float
        Tolerance relative to max(1, max|u|).

    Raises
    ------
    SceneError
        An unknown scene or a bad scene file.
    """
    scene = _scene(scene)
    data = copy.deepcopy(scene.data)
    sto = data["stochastic"]
    means = {}
    for name, table in sto["inputs"].items():
        means[name] = float(np.asarray(make_distribution(f"stochastic.inputs.{name}", table).mom(1)).ravel()[0])
    for group in ("parameters", "initial"):
        for key, value in data[group].items():
            if isinstance(value, str):
                for name, mean in means.items():
                    value = _replace_name(value, name, repr(mean))
                data[group][key] = value
    for name in means:
        if name not in data["parameters"] and name in Problem(scene).operator.parameters:
            data["parameters"][name] = means[name]
    sto["inputs"] = {}
    sto["order"] = 0
    sto["max_degree"] = {k: v for k, v in sto["max_degree"].items() if k in sto["fields"]}
    if sto["fields"]:
        raise AssertionError("check_deterministic_reduction needs a scene without random fields")
    det = validate(data, scene.source + " (deterministic)")
    problem = Problem(det)
    basis = problem.basis(0)
    gal, pts = GalerkinAlgebra(problem, basis), SampleAlgebra(problem, np.zeros((1, 0)))
    u_g = np.stack([gal.initial(f) for f in problem.fields])
    u_s = np.stack([pts.initial(f) for f in problem.fields])
    assert basis.size == 1
    np.testing.assert_allclose(u_g, u_s, rtol=rtol, atol=rtol, err_msg="initial condition at order 0")
    rg, rs = build_rhs(problem, gal), build_rhs(problem, pts)
    dt = det.data["time"]["dt"]
    for n in range(steps):
        u_g = problem.integrator(rg, n * dt, u_g, dt)
        u_s = problem.integrator(rs, n * dt, u_s, dt)
        scale = max(1.0, float(np.abs(u_s).max()))
        diff = float(np.abs(u_g - u_s).max())
        assert diff <= rtol * scale * 10, (f"order-0 Galerkin and deterministic SPH differ by {diff:.3g} "
                                           f"after step {n + 1}")


def _replace_name(text: str, name: str, value: str) -> str:
    """``text`` with the whole word ``name`` replaced by ``(value)``."""
    import re
    return re.sub(rf"\b{re.escape(name)}\b", f"({value})", text)


class _TruncatedSamples(SampleAlgebra):
    """Samples at quadrature nodes where every product and coefficient is projected onto the basis.

    ``X ⊛ Y`` is ``Π(X Y)`` evaluated back at the nodes (``Π`` the quadrature
    projection onto ``basis``), a coefficient ``a X`` is ``Π(a X)``, and data
    (forcing, wall values) are ``Π(data)``: the Galerkin algebra's definition
    of each operation, evaluated by quadrature instead of the tensors.
    """

    def __init__(self, problem: Problem, basis, nodes: np.ndarray, weights: np.ndarray):
        super().__init__(problem, nodes)
        self._phi = basis.evaluate(nodes)                    # (Q, P)
        self._wphi = weights[:, None] * self._phi

    def _truncate(self, X):
        return (np.asarray(X) @ self._wphi) @ self._phi.T

    def product(self, X, Y):
        """``Π(X Y)`` at the nodes."""
        return self._truncate(X * Y)

    def product_sum(self, pairs, scales, out=None):
        """``Π(Σ_q scales[q] X_q Y_q)`` at the nodes (the projection is linear)."""
        value = self._truncate(SampleAlgebra.product_sum(pairs, scales))
        if out is None:
            return value
        out[...] = value
        return out

    def product_sums(self, xs, ys, scales, outs):
        """One :meth:`product_sum` per output."""
        return [self.product_sum(list(zip(xs, row)), s, out=o) for row, s, o in zip(ys, scales, outs)]

    def coefficient_fn(self, name, scale=1.0):
        """``X ↦ Π(scale · a X)`` at the nodes (the checks of :meth:`SampleAlgebra.coefficient_fn` included)."""
        fn = super().coefficient_fn(name, scale)
        return lambda X: self._truncate(fn(X))

    def _data(self, expr, t, x=None):
        return self._truncate(super()._data(expr, t, x))


def check_galerkin_projection(scene, order: int = 2, seed: int = 0, rtol: float = 1e-9, extra: int = 24) -> dict:
    """Galerkin RHS = quadrature projection of the sampled RHS, for a state inside the basis, every term.

    The Galerkin algebra multiplies PC coefficients through the tensors
    ``E[Φ_i Φ_j Φ_l]`` and ``E[a Φ_i Φ_l]``.  For a state ``U`` inside the basis
    (coefficients, evaluated at Gauss nodes ξ_q as ``u_q = Σ_i U_i Φ_i(ξ_q)``)
    the check compares it with sampled evaluations of the same terms, projected
    onto the basis by a Gauss rule exact for the polynomials involved:

    * terms of degree ≤ 2 in the fields and random coefficients (``u * dx(u)``,
      ``a * dx(u)``, ``r * u``): against the projection ``Π R(u_q)`` of the
      *pointwise* right-hand side — the Galerkin product of two factors is
      exactly the projection of their pointwise product;
    * terms of degree 3 and more (``r * u * u``, ``u * u * dx(u)``, ``laplacian(u*u*u)``):
      the Galerkin product of three factors is not the projection of their
      pointwise product (``Π(Π(u u) u) ≠ Π(u u u)``: each product is truncated
      to the basis before the next).  They are compared against the algebra's
      own definition, the same executor run on samples where every product is
      ``Π(X Y)`` evaluated back at the nodes, every random coefficient ``Π(a X)``
      and every datum ``Π(data)`` — left to right in the order the engine
      multiplies (plain fields first, then the other factors, then the
      coefficients).  That is exactly what the engine claims to compute, so a
      wrong tensor entry, coupling or product kernel of any degree fails.

    Returns ``{"checked": [...], "pointwise": [...], "truncated": [...],
    "skipped": []}`` (terms as ``"field: term"``; ``skipped`` stays empty, kept
    for callers of the earlier report that skipped degree 3 and more).  An
    AssertionError gives the difference where they disagree.

    Parameters
    ----------
    scene : str or Path or Scene
        The scene checked.
    order : int
        Total degree of the basis.
    seed : int
        Seed of the random state.
    rtol : float
        Tolerance relative to the largest projected value.
    extra : int
        Quadrature points beyond the basis degree, per germ.

    Returns
    -------
    dict
        The terms checked, split into those compared pointwise (degree ≤ 2) and
        through the truncated products (degree ≥ 3).

    Raises
    ------
    SceneError
        For a scene that cannot be loaded.
    """
    scene = _scene(scene)
    problem = Problem(scene)
    basis = problem.basis(order)
    report = {"checked": [], "pointwise": [], "truncated": [], "skipped": []}
    low, high = {}, {}
    for f, terms in problem.terms.items():
        low[f], high[f] = [], []
        for term in terms:
            deep = _term_degree(problem, term) > 2
            (high if deep else low)[f].append(term)
            report["truncated" if deep else "pointwise"].append(f"{f}: {term}")
            report["checked"].append(f"{f}: {term}")
    U = _random_state(problem, basis, seed)
    nodes, weights = basis.tensor_rule(list(range(basis.dim)), extra=extra, budget=20_000)
    phi = basis.evaluate(nodes)
    samples = U @ phi.T                                      # (F, N, Q)
    gal = GalerkinAlgebra(problem, basis)
    if gal.node_algebra is not None:     # stochastic.products = "quadrature": every term is projected untruncated
        for f in problem.terms:
            low[f], high[f] = low[f] + high[f], []
        report["pointwise"], report["truncated"] = report["pointwise"] + report["truncated"], []
    comparisons = [("pointwise", low, SampleAlgebra(problem, nodes))]
    if any(high.values()):
        comparisons.append(("truncated", high, _TruncatedSamples(problem, basis, nodes, weights)))
    for kind, terms, algebra in comparisons:
        galerkin = build_rhs(problem, gal, terms=terms)(0.0, U)
        projected = build_rhs(problem, algebra, terms=terms)(0.0, samples) @ (weights[:, None] * phi)
        scale = max(float(np.abs(projected).max()), 1e-300)
        diff = float(np.abs(galerkin - projected).max())
        what = ("the projected pointwise sampled one" if kind == "pointwise"
                else "the projection of the truncated left-to-right products")
        assert diff <= rtol * scale, (f"Galerkin right-hand side differs from {what} by {diff:.3g} (relative "
                                      f"{diff / scale:.3g}) for terms {report[kind]}")
    return report


def check_linear_fields(scene, seed: int = 0, jitter: float = 0.3) -> None:
    """Every declared derivative is exact on linear fields (gradient correction on).

    An AssertionError names the derivative and its error.

    Parameters
    ----------
    scene : str or Path or Scene
        Supplies the particles, kernel and terms.
    seed : int
        Seed of the jitter and of the slope.
    jitter : float
        Jitter in particle spacings.

    Raises
    ------
    SceneError
        If the scene cannot be loaded.
    """
    scene = _scene(scene)
    problem = Problem(scene)
    p = problem.particles         # a copy, without periodic wrap (a linear field is not periodic)
    p = sph.ParticleSet(p.x.copy(), p.volume, p.h, p.lower, p.upper, np.zeros_like(p.periodic))
    rng = np.random.default_rng(seed)
    spacing = (p.upper - p.lower) / np.asarray(scene.data["particles"]["n"])
    p.x = np.clip(p.x + jitter * spacing * (rng.random(p.x.shape) - 0.5), p.lower + 1e-9, p.upper - 1e-9)
    grads = sph.gradient(p, problem.kernel, correction=True)
    slope = rng.normal(size=p.dim)
    u = p.x @ slope + 1.0
    factors = {f for terms in problem.terms.values() for t in terms for f in t.factors
               if isinstance(f, (Derivative, Laplacian))}
    for factor in factors:
        if isinstance(factor, Derivative):
            got = grads[factor.axis] @ u
            assert np.allclose(got, slope[factor.axis], atol=1e-8), (
                f"{factor}: the corrected SPH gradient of a linear field is off by "
                f"{np.abs(got - slope[factor.axis]).max():.3g}")
        elif scene.data["particles"]["laplacian"] == "gradient_twice":
            got = sph.laplacian_gradient_twice(grads) @ u
            assert np.allclose(got, 0.0, atol=1e-6), f"{factor}: Laplacian of a linear field is {np.abs(got).max():.3g}"


def check_particle_order(scene, order: int = 1, seed: int = 0) -> None:
    """The assembled right-hand side is equivariant under a permutation of the particles.

    Otherwise an AssertionError says by how much it changes.

    Parameters
    ----------
    scene : str or Path or Scene
        The scene whose operator is checked.
    order : int
        Order of the basis of the random state.
    seed : int
        Seeds the state and (``seed + 1``) the permutation.

    Raises
    ------
    SceneError
        Where loading the scene fails.
    """
    scene = _scene(scene)
    problem = Problem(scene)
    basis = problem.basis(order)
    U = _random_state(problem, basis, seed)
    ref = build_rhs(problem, GalerkinAlgebra(problem, basis))(0.0, U)
    perm = np.random.default_rng(seed + 1).permutation(problem.particles.n)
    p = problem.particles
    kl = {}
    for name, expansion in problem.operators.kl.items():
        kl[name] = copy.copy(expansion)
        kl[name].modes = expansion.modes[perm]
    shuffled = Problem(scene, particles=sph.ParticleSet(p.x[perm], p.volume[perm], p.h, p.lower, p.upper,
                                                         p.periodic), kl_expansions=kl)
    out = build_rhs(shuffled, GalerkinAlgebra(shuffled, shuffled.basis(order)))(0.0, U[:, perm])
    diff = float(np.abs(out - ref[:, perm]).max())
    assert diff <= 1e-9 * max(1.0, float(np.abs(ref).max())), f"right-hand side changes by {diff:.3g} " \
                                                              f"when the particles are reordered"


def check_exact(scene, mean_tol: float = 1e-3, std_tol: float = 1e-2) -> dict:
    """S-SPH at the scene's order against the operator's exact solution at t_end.

    An AssertionError reports errors past the tolerances.

    Parameters
    ----------
    scene : str or Path or Scene
        A scene whose operator has ``exact``.
    mean_tol, std_tol : float
        Largest relative L2 errors allowed for mean and std.

    Returns
    -------
    dict
        The errors, as :func:`~ssph_core.methods.reference.errors` returns them.

    Raises
    ------
    SSPHError
        No exact solution for the scene (see :func:`~ssph_core.methods.reference.exact`), or what
        :func:`~ssph_core.methods.solvers.solve` raises (SceneError, StabilityError).
    """
    from .methods.solvers import solve
    scene = _scene(scene)
    sol = solve(scene)
    e = errors(sol, exact_like(sol, scene))
    assert e["mean"] <= mean_tol and e["std"] <= std_tol, (
        f"S-SPH differs from the exact solution of {scene.data['operator']!r}: relative L2 mean "
        f"{e['mean']:.3g} (allowed {mean_tol:g}), std {e['std']:.3g} (allowed {std_tol:g})")
    return e


def _reference_germs(problem: Problem) -> list:
    """(name, germ) for every random input of the scene: the problem's germ where it has one, else built alike."""
    sto = problem.scene.data["stochastic"]
    builder = registry().get("bases", sto["basis"], "stochastic.basis")
    out = []
    for name, table in sto["inputs"].items():
        if name in problem.germ_dims:
            out.append((name, problem.germs[problem.germ_dims[name][0]]))
        else:                  # an input no term uses (e.g. a planted bug dropped it): the solver still needs it
            params = {k: v for k, v in table.items() if k != "dist"}
            out.append((name, builder(name, make_distribution(f"stochastic.inputs.{name}", table), params)))
    return out


def _points_per_germ(names, points) -> list:
    """Gauss points for each input: ``points`` an int (every input) or a mapping name → int (default 12)."""
    if points is None:
        points = 12
    if isinstance(points, dict):
        unknown = set(points) - set(names)
        if unknown:
            raise SSPHError(f"points: {sorted(unknown)} are not random inputs of the scene ({sorted(names)})")
        out = [points.get(n, 12) for n in names]
    else:
        out = [points] * len(names)
    for n in out:
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise SSPHError(f"points = {points!r}: Gauss points must be positive whole numbers")
    return [int(n) for n in out]


def reference_statistics(scene, solver, t: float | None = None, points=None, vectorized: bool = False) -> Solution:
    """Mean and std at time ``t`` of a deterministic per-sample solver, by tensor Gauss quadrature over the inputs.

    The solver contract (the same as :func:`check_against_reference`'s)::

        solver(x, t, values, initial) -> {field: array}

    ``x``
        (N, d) particle positions of the scene (where the statistics are wanted).
    ``t``
        The time (float).
    ``values``
        ``{name: value}`` of one sample: every random input of the scene
        (``stochastic.inputs``, by its name, in physical units: the germ's
        ``to_value`` of the Gauss node) and every parameter of the operator
        (``Operator.parameters``, as the scene binds it: a constant, an
        expression of the inputs evaluated at this sample; a (N,) array at the
        particles where it depends on x).
    ``initial``
        ``{field: u0}``, each ``u0(points)`` taking an array of positions
        (K, d) and returning the scene's initial condition there (K,) for this
        sample, periodic axes wrapped into the box — e.g. on the solver's own grid.
    returns
        ``{field: array (N,)}``: the solution at ``x`` at time ``t`` for this
        sample, for every field of the operator.

    With ``vectorized=True`` the solver is called once for all Q quadrature
    nodes: ``values`` are (Q,) arrays (an x-dependent parameter (N, Q)),
    ``u0(points)`` takes (K, d) positions shared by all samples, or (K, Q, d)
    positions per sample (e.g. ``x + c t`` for advection), and returns (K, Q);
    the solver returns ``{field: (N, Q)}``.

    The solver must not use ssph (it is the second opinion the operator's terms
    are judged against).  Scenes with KL random fields are refused (their germs
    are too many for a tensor rule; compare against Monte Carlo instead).

    Parameters
    ----------
    scene : str or Path or Scene
        The scene: particles, inputs, parameters, initial conditions.
    solver : callable
        As above.
    t : float, optional
        The time; default the scene's ``time.t_end``.
    points : int or dict, optional
        Gauss points per input (default 12); a dict maps input names to counts (others 12).
    vectorized : bool
        Call ``solver`` once with all nodes.

    Returns
    -------
    Solution
        ``mean`` and ``std`` of shape (1, N, F) at ``t``; ``meta`` holds ``method = "reference"`` and
        ``quadrature_points`` (the node count) and ``points_per_input``.

    Raises
    ------
    SSPHError
        For a scene with random fields, bad ``points``, or a solver result of the wrong shape or not finite.
    SceneError
        An unknown or invalid scene.
    """
    scene = _scene(scene)
    if scene.data["stochastic"]["fields"]:
        raise SSPHError(f"scene {scene.name!r}: reference_statistics needs a scene without random fields "
                        f"(stochastic.fields); compare against Monte Carlo instead")
    problem = Problem(scene, include_unused=True)
    germs = _reference_germs(problem)
    names = [n for n, _ in germs]
    npts = _points_per_germ(names, points)
    nodes, weights = tensor_grid([g.gauss(n) for (_, g), n in zip(germs, npts)])
    q = nodes.shape[0]
    inputs = {name: np.asarray(g.to_value(nodes[:, c]), float).reshape(q) for c, (name, g) in enumerate(germs)}
    coords = problem.coords
    x = problem.particles.x
    t = float(scene.data["time"]["t_end"] if t is None else t)
    dom = scene.data["domain"]

    def env_of(cols):
        return {name: inputs[name][None, cols] for name in inputs}

    def parameter(expr, cols):
        env = env_of(cols)
        if expr.names & (set(coords) | set(DISCRETISATION)):
            env.update(problem.operators.coordinates())
        value = np.asarray(expr(**env), float)
        if expr.names & set(coords):
            return np.broadcast_to(value, (x.shape[0], len(cols))).copy()
        return np.broadcast_to(value, (1, len(cols)))[0].copy()

    def initial_for(expr, cols):
        def u0(pts):
            pts = np.asarray(pts, float)
            per_column = pts.ndim == 3                         # (K, Q, d): each sample its own points
            if not per_column:
                pts = pts.reshape(-1, len(coords))
            elif pts.shape[1:] != (len(cols), len(coords)):
                raise SSPHError(f"u0(points): points of shape {pts.shape}; give (K, {len(coords)}), or "
                                f"(K, {len(cols)}, {len(coords)}) for one set per sample")
            env = env_of(cols)
            env.update(problem.operators.discretisation_names())
            for a, c in enumerate(coords):
                xa = pts[..., a]
                if dom["periodic"][a]:
                    lo, length = dom["lower"][a], dom["upper"][a] - dom["lower"][a]
                    xa = lo + np.mod(xa - lo, length)
                env[c] = xa if per_column else xa[:, None]
            return np.broadcast_to(np.asarray(expr(**env), float), (pts.shape[0], len(cols))).copy()
        return u0

    def call(cols):
        values = {name: inputs[name][cols] for name in inputs}
        values.update({p: parameter(e, cols) for p, e in problem.param_exprs.items()})
        initial = {f: initial_for(problem.initial_exprs[f], cols) for f in problem.fields}
        if not vectorized:
            values = {k: (float(v[0]) if v.ndim == 1 else v[:, 0]) for k, v in values.items()}
            initial = {f: (lambda pts, u0=u0: u0(pts)[:, 0]) for f, u0 in initial.items()}
        out = solver(x, t, values, initial)
        want = (x.shape[0], len(cols)) if vectorized else (x.shape[0],)
        result = []
        for f in problem.fields:
            if not isinstance(out, dict) or f not in out:
                raise SSPHError(f"the reference solver returned no field {f!r} (it must return {{field: array}} "
                                f"for the fields {list(problem.fields)})")
            arr = np.asarray(out[f], float)
            if arr.shape != want:
                raise SSPHError(f"the reference solver returned field {f!r} of shape {arr.shape}, expected {want}")
            if not np.isfinite(arr).all():
                first = {n: float(inputs[n][cols][0]) for n in inputs}
                raise SSPHError(f"the reference solver returned values of {f!r} that are not finite (the first "
                                f"sample of the call: {first})")
            result.append(arr.reshape(x.shape[0], len(cols)))
        return np.stack(result, axis=-1)                       # (N, Qc, F)

    if vectorized:
        sol = call(np.arange(q))
    else:
        sol = np.concatenate([call(np.array([k])) for k in range(q)], axis=1)
    mean = np.einsum("nqf,q->nf", sol, weights)
    var = np.einsum("nqf,q->nf", (sol - mean[:, None, :]) ** 2, weights)
    return Solution(x, np.array([t]), mean[None], np.sqrt(np.clip(var, 0, None))[None], problem.fields,
                    meta={"method": "reference", "quadrature_points": int(q),
                          "points_per_input": dict(zip(names, npts))})


def _tolerance(tol, order):
    """The tolerance of ``order``: ``tol`` itself, or ``tol[order]`` (None where a mapping leaves it out)."""
    return tol.get(order) if isinstance(tol, dict) else tol


def check_against_reference(scene, solver, orders=(1, 2, 3), mean_tol=1e-2, std_tol=5e-2, points=None,
                            vectorized: bool = False, reference: Solution | None = None) -> dict:
    """S-SPH at each of ``orders`` against the statistics of the author's own deterministic solver.

    For operators without a closed form: the plugin author supplies a
    deterministic solver of the PDE for one value of the random inputs,
    independent of ssph (a spectral method, a finite-difference code, an ODE
    solver where the PDE reduces to one); the kit integrates it over the inputs
    by tensor Gauss quadrature of the scene's germs
    (:func:`reference_statistics`, whose docstring gives the solver's exact
    contract: ``solver(x, t, values, initial) -> {field: (N,)}``, or all nodes at
    once with ``vectorized=True``) and compares the mean and std of S-SPH at each
    order with them at the final time, by relative L2 error over the particles
    and fields.

    Both sides carry their own discretisation error — S-SPH its particle,
    time-step and truncation (order) errors, the reference its own — so the
    tolerances must sit above the correct operator's errors (run it once and
    read the returned dict) and below what a wrong term gives.  A wrong sign, a
    wrong coefficient, a missing or extra term, a deterministic value in place
    of a random one: all change the solution itself and fail here, where the
    structural checks pass them.

    Parameters
    ----------
    scene : str or Path or Scene
        A small scene of the plugin (no random fields).
    solver : callable
        ``solver(x, t, values, initial) -> {field: array (N,)}`` (see :func:`reference_statistics`).
    orders : sequence of int
        PC orders of the S-SPH runs.
    mean_tol, std_tol : float or dict or None
        Largest relative L2 errors of mean and std allowed, for every order, or per order
        (``{3: 1e-3}``; orders a dict leaves out are reported, not checked); None checks none.
    points : int or dict, optional
        Gauss points per input of the reference (default 12).
    vectorized : bool
        Call ``solver`` once for all quadrature nodes (see :func:`reference_statistics`).
    reference : Solution, optional
        Statistics from an earlier :func:`reference_statistics` call at the scene's final time
        (e.g. shared by several operators on one scene); ``solver`` is then not called.

    Returns
    -------
    dict
        ``{order: {"mean": float, "std": float}}``, relative L2 errors at the final time.

    Raises
    ------
    AssertionError
        When an error exceeds its tolerance; the message lists every order's errors, and its
        ``errors`` attribute holds the dict that would have been returned.
    SSPHError
        As :func:`reference_statistics` and :func:`~ssph_core.methods.solvers.solve` raise
        (SceneError, StabilityError).
    """
    from .methods.solvers import solve
    scene = _scene(scene)
    out, bad = {}, []
    for order in orders:
        sol = solve(scene, order=int(order))
        t = float(sol.t[-1])
        if reference is None or abs(float(reference.t[-1]) - t) > 1e-12 * max(1.0, abs(t)):
            if solver is None:
                raise SSPHError("check_against_reference: give a solver, or a reference at the run's final time "
                                f"t = {t:g}" + ("" if reference is None else
                                                f" (the reference given is at t = {float(reference.t[-1]):g})"))
            reference = reference_statistics(scene, solver, t=t, points=points, vectorized=vectorized)
        e = errors(sol, reference)
        out[int(order)] = e
        for stat, tol in (("mean", _tolerance(mean_tol, order)), ("std", _tolerance(std_tol, order))):
            if tol is not None and not e[stat] <= tol:
                bad.append(f"order {order} {stat} {e[stat]:.3g} (allowed {tol:g})")
    if bad:
        table = "; ".join(f"order {k}: mean {v['mean']:.3g}, std {v['std']:.3g}" for k, v in out.items())
        failure = AssertionError(f"S-SPH of {scene.data['operator']!r} differs from the reference solver's "
                                 f"statistics: {', '.join(bad)} — relative L2 errors at t = "
                                 f"{float(reference.t[-1]):g}: {table}")
        failure.errors = out
        raise failure
    return out


def check_kernels(names=None, h=(0.37, 1.0, 2.3), rtol: float = 1e-8) -> dict:
    """Every registered SPH kernel (or those ``names``): normalised, non-negative, compact, dW = dW/dr.

    For each kernel, each dimension it defines (``Kernel.sigma``, of 1, 2, 3)
    and each smoothing length of ``h``:

    * normalisation: ``∫ W dV = 1`` over ℝ^d (radially: ``2∫W dr``, ``2π∫W r dr``,
      ``4π∫W r² dr`` by adaptive quadrature, split at every whole q = r/h);
    * ``W ≥ 0`` on a fine grid of ``0 ≤ q ≤ 1.5 · support``;
    * compact support: ``W = 0`` and ``dW = 0`` for ``q ≥ support``;
    * ``dW`` agrees with a central finite difference of ``W`` (relative 1e-4,
      plus an absolute floor scaled by ``h^-(d+1)``), off the support's edge.

    Kernels come from the registry (``registry().entries["kernels"]``), so a
    plugin's kernels are checked with the built-in ones.

    Parameters
    ----------
    names : iterable of str, optional
        Kernel names; default all registered.
    h : sequence of float
        Smoothing lengths tried.
    rtol : float
        Tolerance of the normalisation.

    Returns
    -------
    dict
        ``{name: {"origin": str, "dims": [d, ...], "integral": {d: float}}}`` (the integral at h = 1 or
        the first of ``h``).

    Raises
    ------
    AssertionError
        Listing every kernel, dimension and property that fails.
    SceneError
        For a name that is not registered.
    """
    from scipy.integrate import quad
    entries = registry().entries["kernels"]
    names = sorted(entries) if names is None else list(names)
    measure = {1: lambda r: 2.0, 2: lambda r: 2 * np.pi * r, 3: lambda r: 4 * np.pi * r * r}
    report, bad = {}, []
    for name in names:
        kernel = registry().get("kernels", name, "kernel")
        dims = sorted(d for d in kernel.sigma if d in (1, 2, 3))
        entry = {"origin": entries[name].origin, "dims": dims, "integral": {}}
        report[name] = entry
        if not dims:
            bad.append(f"{name}: defines no dimension 1, 2 or 3 (sigma keys {sorted(kernel.sigma)})")
        s = float(kernel.support)
        for d in dims:
            for hh in h:
                where = f"{name} ({entries[name].origin}), {d}-D, h = {hh:g}"
                knots = [k * hh for k in range(1, int(np.ceil(s)))]
                total = quad(lambda r: measure[d](r) * float(kernel.W(r, hh, d)), 0.0, s * hh, limit=400,
                             points=knots or None)[0]
                if hh == (1.0 if 1.0 in h else h[0]):
                    entry["integral"][d] = total
                if not abs(total - 1.0) <= rtol:
                    bad.append(f"{where}: ∫W dV = {total:.12g}, not 1")
                q = np.linspace(0.0, 1.5 * s, 1201)[1:]
                w, dw = np.asarray(kernel.W(q * hh, hh, d), float), np.asarray(kernel.dW(q * hh, hh, d), float)
                if np.any(w < 0):
                    bad.append(f"{where}: W < 0 at q = {q[np.argmin(w)]:.4g} ({w.min():.3g})")
                outside = q * hh / hh >= s
                if np.any(w[outside] != 0) or np.any(dw[outside] != 0):
                    k = np.flatnonzero(outside & ((w != 0) | (dw != 0)))[0]
                    bad.append(f"{where}: W or dW is not 0 at q = {q[k]:.4g} ≥ support {s:g} "
                               f"(W = {w[k]:.3g}, dW = {dw[k]:.3g})")
                inside = q[(q < s - 1e-3) & (np.abs(q - np.round(q)) > 1e-3)]
                r, eps = inside * hh, 1e-6 * hh
                fd = (np.asarray(kernel.W(r + eps, hh, d)) - np.asarray(kernel.W(r - eps, hh, d))) / (2 * eps)
                got = np.asarray(kernel.dW(r, hh, d), float)
                off = np.abs(got - fd) > 1e-4 * np.abs(fd) + 1e-5 / hh ** (d + 1)
                if np.any(off):
                    k = int(np.argmax(np.abs(got - fd)))
                    bad.append(f"{where}: dW = {got[k]:.6g} but (W(r+ε) − W(r−ε)) / 2ε = {fd[k]:.6g} at "
                               f"q = {inside[k]:.4g}")
    assert not bad, "SPH kernels fail:\n" + "\n".join(bad)
    return report


def check_all(scene, exact_solution: bool = True, solver=None, **tols) -> None:
    """Run every check that applies to ``scene``.

    :func:`check_deterministic_reduction` runs only without random fields;
    :func:`check_kernels` checks the scene's kernel.

    Parameters
    ----------
    scene : str or Path or Scene
        A small scene of the plugin's.
    exact_solution : bool
        Also run :func:`check_exact`.
    solver : callable, optional
        The author's reference solver: also run :func:`check_against_reference` (at the default orders).
    **tols
        ``mean_tol`` and ``std_tol`` for :func:`check_exact` and :func:`check_against_reference`.

    Raises
    ------
    SSPHError
        As the checks do (SceneError for a bad scene; :func:`check_exact` without an exact solution).
    """
    scene = _scene(scene)
    if not scene.data["stochastic"]["fields"]:
        check_deterministic_reduction(scene)
    check_galerkin_projection(scene)
    check_linear_fields(scene)
    check_particle_order(scene)
    check_kernels([scene.data["particles"]["kernel"]])
    if exact_solution:
        check_exact(scene, **tols)
    if solver is not None:
        check_against_reference(scene, solver, **tols)
