"""What a finished run's chaos expansion answers: Sobol indices, the surrogate, quantiles, densities.

An S-SPH (or collocation) :class:`~.solution.Solution` holds the coefficients
``û_α(x_j, t)`` of ``u(x_j, t, ξ) ≈ Σ_α û_α Φ_α(ξ)`` (Eq. 11) and, in its
metadata, the multi-indices and the scene's inputs.  From them:

* Sobol indices per input, field, particle and snapshot, and their
  variance-weighted spatial summary (:mod:`ssph_core.stochastic.sensitivity`);
* the surrogate: ``u`` at any input values, given in the scene's own units
  (each germ's ``from_value`` maps them to germ values), vectorised over
  samples;
* samples of ``u`` (germs drawn by inverse CDF from a seeded generator, as
  Monte Carlo draws them), quantiles, exceedance probabilities and a kernel
  density estimate at a point, all from surrogate samples.

A Monte Carlo run has no expansion: it answers quantiles, exceedance and the
density from its own samples when they were kept (``ssph mc --keep-samples``;
the last snapshot only) and refuses the rest, saying why.

The germs are rebuilt from the metadata by the scene's registered stochastic
basis (``stochastic.basis``), so a third-party basis must be installed to
evaluate a surrogate saved with it.
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from ..contract.registry import registry
from ..errors import SSPHError
from ..memory import check_memory
from ..stochastic.basis import PolynomialBasis, germs_from_uniforms, input_germ, kl_germ
from ..stochastic.sensitivity import KINDS, germ_groups, sobol_indices, spatial_summary

#: Surrogate samples taken by default for quantiles, exceedance probabilities and densities.
DEFAULT_SAMPLES = 20_000
#: Bytes of surrogate values evaluated at once (quantiles and exceedance are taken in particle blocks).
BLOCK_BYTES = 256 * 2**20


def _method(sol) -> str:
    return str(sol.meta.get("method", "this run"))


def need_expansion(sol, what: str) -> None:
    """Refuse ``what`` for a solution without chaos coefficients, saying what would answer it.

    Raises
    ------
    SSPHError
        If ``sol.coeffs`` or the multi-indices are missing.
    """
    if sol.coeffs is not None and sol.meta.get("multi_indices") is not None:
        return
    if _method(sol) == "monte-carlo":
        raise SSPHError(f"{what} needs a polynomial chaos expansion, and a Monte Carlo run has none; run "
                        f"S-SPH (ssph run) or collocation on the scene, or estimate Sobol indices by "
                        f"pick-freeze Monte Carlo (ssph_core.pick_freeze)")
    raise SSPHError(f"{what} needs the coefficients and multi-indices of a chaos expansion, which this "
                    f"{_method(sol)} solution does not hold (saved by an older ssph?); run it again")


def germ_names(sol) -> list[str]:
    """The germs of the expansion, in the order of the multi-indices' columns."""
    return [str(g["name"]) for g in sol.meta.get("problem", {}).get("germs", [])]


def indices_of(sol) -> np.ndarray:
    """The multi-indices (P, p) of the expansion."""
    need_expansion(sol, "this")
    idx = np.asarray(sol.meta["multi_indices"], dtype=np.int64)
    return idx.reshape(sol.coeffs.shape[-1], len(germ_names(sol)))


def groups_of(sol, group_fields: bool = True) -> dict[str, tuple[int, ...]]:
    """Germ columns by input (random fields' KL germs together, or one by one)."""
    fields = list(sol.meta.get("scene", {}).get("stochastic", {}).get("fields", {}))
    return germ_groups(germ_names(sol), fields, group_fields)


def basis_of(sol) -> PolynomialBasis:
    """The polynomial basis of a saved expansion, its germs rebuilt from the scene in the metadata.

    Raises
    ------
    SSPHError
        If the solution has no expansion, or a germ is neither a scene input nor a field's KL germ.
    SceneError
        If the scene's stochastic basis is not registered here.
    """
    indices = indices_of(sol)
    sto = sol.meta["scene"]["stochastic"]
    builder = registry().get("bases", sto.get("basis", "askey"), "stochastic.basis")
    germs = []
    for name in germ_names(sol):
        if name in sto.get("inputs", {}):
            germs.append(input_germ(builder, name, sto["inputs"][name]))
        elif name.split("[")[0] in sto.get("fields", {}):
            germs.append(kl_germ(builder, name))
        else:
            raise SSPHError(f"germ {name!r} of the saved expansion is neither an input nor a random field of "
                            f"the scene in its metadata")
    return PolynomialBasis(germs, indices)


def time_index(sol, t_index: int) -> int:
    """``t_index`` as a non-negative snapshot index (negative counts from the end).

    Raises
    ------
    SSPHError
        If it is not an integer within the snapshots.
    """
    n_t = len(sol.t)
    if isinstance(t_index, bool) or not isinstance(t_index, (int, np.integer)) or not -n_t <= t_index < n_t:
        raise SSPHError(f"t_index = {t_index!r}: expected an integer snapshot index in {-n_t} … {n_t - 1} "
                        f"(the run has {n_t} snapshots, t = {sol.t[0]:g} … {sol.t[-1]:g})")
    return int(t_index) % n_t


# ------------------------------------------------------------------------------------ Sobol
def sobol(sol, kind: str = "first", group_fields: bool = True) -> dict[str, np.ndarray]:
    """Sobol indices of each input at every snapshot, particle and field: (n_t, N, F) each.

    See :meth:`~.solution.Solution.sobol`.
    """
    _check_kind(kind)
    need_expansion(sol, "Sobol indices")
    return sobol_indices(sol.coeffs, indices_of(sol), groups_of(sol, group_fields), kind)


def sobol_summary(sol, kind: str = "first", group_fields: bool = True) -> dict[str, np.ndarray]:
    """Variance-weighted spatial summary of the Sobol indices: (n_t, F) each.

    See :meth:`~.solution.Solution.sobol_summary`.
    """
    _check_kind(kind)
    need_expansion(sol, "Sobol indices")
    return spatial_summary(sol.coeffs, indices_of(sol), groups_of(sol, group_fields), kind, axis=-2)


def _check_kind(kind) -> None:
    if kind not in KINDS:
        raise SSPHError(f"kind = {kind!r}: expected one of {', '.join(map(repr, KINDS))}")


# ------------------------------------------------------------------------------- surrogate
def germ_values(sol, inputs: Mapping[str, Sequence[float]], basis: PolynomialBasis | None = None) -> np.ndarray:
    """Germ values (S, p) for input values in the scene's units.

    ``inputs`` maps every input the expansion depends on to S values; a random
    field is given by its KL germs, each by name (``"nu[1]": values``) or all
    at once by the field's name (an (S, M) array).  Inputs of the scene that
    the run does not depend on (``meta["problem"]["unused_inputs"]``) are
    accepted and ignored.

    Raises
    ------
    SSPHError
        For a missing or unknown input, values of different lengths, a
        non-finite value or one outside the input's support.
    """
    basis = basis_of(sol) if basis is None else basis
    if not isinstance(inputs, Mapping):
        raise SSPHError(f"inputs: expected a mapping of input names to values, got {type(inputs).__name__}")
    names = [g.name for g in basis.germs]
    sto = sol.meta["scene"]["stochastic"]
    unused = set(sol.meta.get("problem", {}).get("unused_inputs", []))
    columns: dict[str, np.ndarray] = {}
    for key, values in inputs.items():
        try:
            arr = np.asarray(values, dtype=float)
        except (TypeError, ValueError):
            raise SSPHError(f"inputs[{key!r}]: expected numbers, got {type(values).__name__}") from None
        if key in names:
            if arr.ndim > 1:
                raise SSPHError(f"inputs[{key!r}]: expected a number or a 1-D sequence of S values, got an "
                                f"array of shape {arr.shape}")
            columns[key] = arr.reshape(-1)
        elif key in sto.get("fields", {}) and key not in unused:
            field_germs = [n for n in names if n.split("[")[0] == key]
            arr = arr.reshape(-1, len(field_germs)) if arr.ndim < 2 else arr
            if arr.shape[-1] != len(field_germs):
                raise SSPHError(f"inputs[{key!r}]: the field has {len(field_germs)} KL germs, got values of "
                                f"shape {arr.shape}; give (S, {len(field_germs)}) germ values")
            columns.update({n: arr[:, k] for k, n in enumerate(field_germs)})
        elif key not in unused:
            raise SSPHError(f"inputs: {key!r} is not an input of this run; its inputs are "
                            f"{', '.join(names) or 'none'} (a random field by its name or by its KL germs)")
    missing = [n for n in names if n not in columns]
    if missing:
        raise SSPHError(f"inputs: no values for {', '.join(missing)}; the surrogate needs every input it "
                        f"depends on ({', '.join(names)})")
    sizes = {n: columns[n].size for n in names}
    if len(set(sizes.values())) > 1:
        raise SSPHError(f"inputs: the inputs have different numbers of values ({sizes}); give S values each")
    xi = np.empty((next(iter(sizes.values())) if names else 1, len(names)))
    for d, germ in enumerate(basis.germs):
        values = columns[germ.name]
        if not np.all(np.isfinite(values)):
            raise SSPHError(f"inputs[{germ.name!r}]: values must be finite")
        if germ.from_value is None:
            raise SSPHError(f"inputs[{germ.name!r}]: the basis {sto.get('basis')!r} gives this germ no map "
                            f"from input values (Germ.from_value); give it one to use the surrogate")
        with np.errstate(all="ignore"):
            xi[:, d] = germ.from_value(values)
        bad = ~np.isfinite(xi[:, d])
        # outside the law's support: Hermite germs (normal and lognormal inputs) have none to leave;
        # other germs are held to chaospy's bounds (numerical truncations for unbounded laws other
        # than these, e.g. a gamma's upper bound)
        if not germ.family.startswith("Hermite"):
            lo, hi = (float(b) for b in np.ravel(germ.dist.lower)[:1].tolist() + np.ravel(germ.dist.upper)[:1].tolist())
            bad |= (xi[:, d] < lo - 1e-12 * max(1.0, abs(lo))) | (xi[:, d] > hi + 1e-12 * max(1.0, abs(hi)))
        if bad.any():
            v = values[np.argmax(bad)]
            raise SSPHError(f"inputs[{germ.name!r}] = {v:g}: outside the support of the input's law "
                            f"({germ.family} germ); the expansion is not defined there")
    return xi


def surrogate(sol, inputs: Mapping[str, Sequence[float]], t_index: int = -1) -> np.ndarray:
    """The expansion evaluated at input values in the scene's units: (S, N, F).

    See :meth:`~.solution.Solution.surrogate`.
    """
    need_expansion(sol, "the surrogate")
    k = time_index(sol, t_index)
    basis = basis_of(sol)
    phi = basis.evaluate(germ_values(sol, inputs, basis))                 # (S, P)
    return evaluate(phi, sol.coeffs[k])


def evaluate(phi: np.ndarray, coeffs: np.ndarray) -> np.ndarray:
    """``Σ_α û_α Φ_α(ξ_s)``: basis values (S, P) against coefficients (N, F, P) → (S, N, F)."""
    n, f, p = coeffs.shape
    return (phi @ coeffs.reshape(n * f, p).T).reshape(phi.shape[0], n, f)


def draw_germs(basis: PolynomialBasis, n: int, seed: int) -> np.ndarray:
    """``n`` seeded germ samples (n, p): inverse CDF of uniform draws, as Monte Carlo draws them."""
    return germs_from_uniforms(basis.germs, np.random.default_rng(seed).random((n, basis.dim)))


def _check_samples(n, what: str = "samples") -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise SSPHError(f"{what} = {n!r}: expected a positive integer")
    return int(n)


def _check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise SSPHError(f"seed = {seed!r}: expected an integer ≥ 0")
    return int(seed)


def sample(sol, n: int, seed: int = 0, t_index: int = -1) -> np.ndarray:
    """``n`` realisations of the solution from the surrogate: (n, N, F).

    See :meth:`~.solution.Solution.sample`.
    """
    need_expansion(sol, "sampling the surrogate")
    n, seed, k = _check_samples(n), _check_seed(seed), time_index(sol, t_index)
    basis = basis_of(sol)
    particles, fields = sol.coeffs.shape[1], sol.coeffs.shape[2]
    check_memory(8 * n * (particles * fields + basis.size), f"sampling the surrogate ({n} realisations of "
                 f"{particles} particles × {fields} fields)",
                 "the number of realisations, or use quantiles / exceedance, which work in blocks")
    return evaluate(basis.evaluate(draw_germs(basis, n, seed)), sol.coeffs[k])


def _blocks(sol, n_samples: int):
    """Particle slices whose (samples × particles × fields) values fit in :data:`BLOCK_BYTES`."""
    n, f = sol.mean.shape[1], sol.mean.shape[2]
    step = max(1, BLOCK_BYTES // max(1, 8 * n_samples * f))
    return [slice(a, min(n, a + step)) for a in range(0, n, step)]


def _reduce(sol, reducer, samples, seed, t_index, what: str) -> np.ndarray:
    """``reducer(values (S, n_b, F)) -> (..., n_b, F)`` over particle blocks of surrogate or kept samples."""
    k = time_index(sol, t_index)
    if sol.coeffs is None and getattr(sol, "samples", None) is not None:
        kept = int(sol.meta.get("samples_t_index", len(sol.t) - 1))
        if k != kept % len(sol.t):
            raise SSPHError(f"{what}: this Monte Carlo run kept its samples at t = {sol.t[kept]:g} "
                            f"(snapshot {kept}) only, not at t = {sol.t[k]:g}")
        return reducer(sol.samples)
    if sol.coeffs is None:
        if _method(sol) == "monte-carlo":
            raise SSPHError(f"{what}: this Monte Carlo run did not keep its samples; run it again with "
                            f"`ssph mc --keep-samples` (or monte_carlo(..., keep_samples=True))")
        need_expansion(sol, what)
    samples, seed = _check_samples(samples), _check_seed(seed)
    basis = basis_of(sol)
    phi = basis.evaluate(draw_germs(basis, samples, seed))
    parts = [reducer(evaluate(phi, sol.coeffs[k][block])) for block in _blocks(sol, samples)]
    return np.concatenate(parts, axis=-2)


def quantiles(sol, q, samples: int = DEFAULT_SAMPLES, seed: int = 0, t_index: int = -1) -> np.ndarray:
    """Quantiles of the solution at every particle: (len(q), N, F).

    See :meth:`~.solution.Solution.quantiles`.
    """
    q = np.atleast_1d(np.asarray(q, dtype=float))
    if q.ndim != 1 or not np.all((q >= 0) & (q <= 1)):
        raise SSPHError(f"q = {q.tolist()}: expected probabilities in [0, 1]")
    return _reduce(sol, lambda v: np.quantile(v, q, axis=0), samples, seed, t_index, "quantiles")


def prob_exceeds(sol, threshold: float, samples: int = DEFAULT_SAMPLES, seed: int = 0,
                 t_index: int = -1) -> np.ndarray:
    """P(u > threshold) at every particle: (N, F).

    See :meth:`~.solution.Solution.prob_exceeds`.
    """
    threshold = check_threshold(threshold)
    return _reduce(sol, lambda v: np.mean(v > threshold, axis=0), samples, seed, t_index,
                   "exceedance probabilities")


def check_threshold(threshold) -> float:
    """``threshold`` as a float, or an SSPHError when it is not one finite number."""
    if isinstance(threshold, bool) or np.ndim(threshold) != 0:
        raise SSPHError(f"threshold = {threshold!r}: expected one finite number")
    try:
        value = float(threshold)
    except (TypeError, ValueError):
        raise SSPHError(f"threshold = {threshold!r}: expected one finite number") from None
    if not np.isfinite(value):
        raise SSPHError(f"threshold = {threshold}: expected a finite number")
    return value


def values_at(sol, particles: Sequence[int], samples: int = DEFAULT_SAMPLES, seed: int = 0,
              t_index: int = -1) -> np.ndarray:
    """Samples of the solution at a few particles: (S, len(particles), F), surrogate or kept Monte Carlo.

    The same draws as :func:`quantiles` and :func:`prob_exceeds` make at those particles, without
    evaluating the others.
    """
    return _reduce(subset(sol, particles), lambda v: v, samples, seed, t_index, "samples at points")


def subset(sol, particles: Sequence[int]):
    """A copy of ``sol`` that holds only the given particles (the same snapshots, fields and metadata)."""
    from dataclasses import replace
    cut = np.asarray(particles, dtype=np.int64)
    pick = (lambda a, axis: None if a is None else np.take(a, cut, axis=axis))
    return replace(sol, x=sol.x[cut], mean=pick(sol.mean, 1), std=pick(sol.std, 1), coeffs=pick(sol.coeffs, 1),
                   mean_se=pick(sol.mean_se, 1), std_se=pick(sol.std_se, 1), samples=pick(sol.samples, 1),
                   positions=pick(sol.positions, 1))


def nearest_particle(sol, point: Mapping[str, float] | Sequence[float], t_index: int = -1) -> int:
    """The particle nearest to ``point`` ({"x": 0.25, "y": 0.5} or a sequence of coordinates).

    Raises
    ------
    SSPHError
        For a coordinate the solution lacks, or too few coordinates.
    """
    x = np.asarray(sol.x_at(t_index), float).reshape(len(sol.x), -1)     # moving particles: where they are then
    names = "xyz"[: x.shape[1]]
    if isinstance(point, Mapping):
        unknown = [k for k in point if k not in names]
        if unknown or len(point) != x.shape[1]:
            raise SSPHError(f"point {dict(point)}: give the coordinates {', '.join(names)} of a {x.shape[1]}-D "
                            f"solution, each once")
        point = [point[c] for c in names]
    p = np.asarray(point, dtype=float).ravel()
    if p.size != x.shape[1] or not np.all(np.isfinite(p)):
        raise SSPHError(f"point {p.tolist()}: expected {x.shape[1]} finite coordinates")
    return int(np.argmin(np.sum((x - p) ** 2, axis=1)))


def density(sol, point, field: str | None = None, samples: int = DEFAULT_SAMPLES, seed: int = 0,
            t_index: int = -1, grid: int = 200) -> dict:
    """A kernel density estimate of the solution's law at the particle nearest to ``point``.

    See :meth:`~.solution.Solution.pdf`.
    """
    from scipy.stats import gaussian_kde
    j = nearest_particle(sol, point, t_index)
    fi = 0 if field is None else sol.field_index(field) if field in sol.fields else None
    if fi is None:
        raise SSPHError(f"field {field!r}: the solution's fields are {', '.join(sol.fields)}")
    if isinstance(grid, bool) or not isinstance(grid, (int, np.integer)) or grid < 2:
        raise SSPHError(f"grid = {grid!r}: expected an integer ≥ 2 (points the density is evaluated at)")
    values = values_at(sol, [j], samples, seed, t_index)[:, 0, fi]
    spread = float(np.std(values))
    if not spread > 1e-14 * max(1.0, float(np.max(np.abs(values)))):
        raise SSPHError(f"the law of {sol.fields[fi]} at x = {np.asarray(sol.x_at(t_index)[j]).tolist()} is a point mass "
                        f"at {values[0]:g}: no density")
    kde = gaussian_kde(values)
    lo, hi = float(values.min()), float(values.max())
    pad = 0.1 * (hi - lo)
    u = np.linspace(lo - pad, hi + pad, int(grid))
    return {"values": u, "density": kde(u), "samples": values, "particle": j,
            "x": np.asarray(sol.x_at(t_index)[j], float).ravel(), "field": sol.fields[fi], "t": float(sol.t[t_index])}
