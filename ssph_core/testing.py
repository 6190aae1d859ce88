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
    quadrature projection of the sampled right-hand side — exactly for terms of
    degree ≤ 2 in the fields and random coefficients (a product of two fields,
    or a random coefficient times one field); higher-degree terms are skipped
    and named in the returned report.
check_linear_fields
    Every derivative the operator declares reproduces linear fields exactly
    with gradient correction, on jittered particles in the scene's box.
check_particle_order
    The right-hand side does not depend on the order of the particles.
check_exact
    S-SPH agrees with the operator's own exact solution (``Operator.exact``).
"""
from __future__ import annotations

import copy

import numpy as np
from hypothesis import strategies as st

from .particles import sph
from .engine.algebra import GalerkinAlgebra, SampleAlgebra
from .engine.rhs import build_rhs
from .engine.problem import Problem
from .methods.reference import errors, exact
from .scene.loading import Scene, load_scene, validate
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
    from .stochastic.basis import make_distribution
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


def check_galerkin_projection(scene, order: int = 2, seed: int = 0, rtol: float = 1e-9, extra: int = 24) -> dict:
    """Galerkin RHS = quadrature projection of the sampled RHS, for a state inside the basis.

    Returns ``{"checked": [...], "skipped": [...]}`` (terms as text).
    An AssertionError gives the difference where they disagree.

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
        The terms checked and those skipped (degree above 2).

    Raises
    ------
    SceneError
        For a scene that cannot be loaded.
    """
    scene = _scene(scene)
    problem = Problem(scene)
    basis = problem.basis(order)
    report = {"checked": [], "skipped": []}
    keep = {}
    for f, terms in problem.terms.items():
        keep[f] = []
        for term in terms:
            (keep[f].append(term), report["checked"].append(f"{f}: {term}")) if _term_degree(problem, term) <= 2 \
                else report["skipped"].append(f"{f}: {term}")
    U = _random_state(problem, basis, seed)
    galerkin = build_rhs(problem, GalerkinAlgebra(problem, basis), terms=keep)(0.0, U)
    nodes, weights = basis.tensor_rule(list(range(basis.dim)), extra=extra, budget=20_000)
    phi = basis.evaluate(nodes)
    samples = U @ phi.T                                      # (F, N, Q)
    sampled = build_rhs(problem, SampleAlgebra(problem, nodes), terms=keep)(0.0, samples)
    projected = sampled @ (weights[:, None] * phi)
    scale = max(float(np.abs(projected).max()), 1e-300)
    diff = float(np.abs(galerkin - projected).max())
    assert diff <= rtol * scale, (f"Galerkin right-hand side differs from the projected sampled one by "
                                  f"{diff:.3g} (relative {diff / scale:.3g}) for terms {report['checked']}")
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
    e = errors(solve(scene), exact(scene, last_only=True))
    assert e["mean"] <= mean_tol and e["std"] <= std_tol, (
        f"S-SPH differs from the exact solution of {scene.data['operator']!r}: relative L2 mean "
        f"{e['mean']:.3g} (allowed {mean_tol:g}), std {e['std']:.3g} (allowed {std_tol:g})")
    return e


def check_all(scene, exact_solution: bool = True, **exact_tols) -> None:
    """Run every check that applies to ``scene``.

    :func:`check_deterministic_reduction` runs only without random fields.

    Parameters
    ----------
    scene : str or Path or Scene
        A small scene of the plugin's.
    exact_solution : bool
        Also run :func:`check_exact`.
    **exact_tols
        ``mean_tol`` and ``std_tol`` for :func:`check_exact`.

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
    if exact_solution:
        check_exact(scene, **exact_tols)
