"""Stochastic bases: orthonormal polynomial chaos over independent germs.

A *germ* is one standardised random variable ξ_d with an orthonormal 1-D
polynomial family ``φ_n`` for its law (paper Eq. 10, 20).  The families come
from chaospy's three-term recurrence coefficients (``Distribution.ttr``, or
chaospy's discretised Stieltjes procedure where no closed form exists); their
Gauss rules follow from the same recurrence (Golub–Welsch).

A :class:`PolynomialBasis` is the product basis ``Φ_α = Π_d φ_{α_d}(ξ_d)``
over a multi-index set (total degree ≤ q, Eq. 11, optionally capped per germ).
Because the basis is a product, every Galerkin tensor factorises into 1-D
Gauss sums that are exact for polynomial integrands:

* ``E[Φ_i Φ_j] = δ_ij``                         (Eq. 20)
* ``E[a(ξ) Φ_i Φ_j]``  for a coefficient of a few germs, by tensor Gauss rules
  (Alg. 4)
* ``E[ξ_m Φ_i Φ_j]``   (sparse; one per KL germ)
* ``E[Φ_i Φ_j Φ_k]``   (sparse triple tensor, quadratic nonlinearities)

Projections ``û_l = E[f(ξ) Φ_l]`` (Eq. 25, 26; Alg. 3 line 3) use the same
tensor Gauss rules over the germs ``f`` depends on.
"""
from __future__ import annotations

import inspect
import itertools
import math
import warnings
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Callable, Sequence

import chaospy
import numpy as np
import scipy.sparse as sp
from scipy.linalg import eigh_tridiagonal

from ..errors import SceneError, SSPHError

#: Gauss points beyond the degree for the 1-D integrals of a KL variable carried by a germ that is not affine.
KL_POINTS = 1000
#: Most nodes :func:`tensor_grid` builds (a backstop: the solvers estimate the memory of a rule first).
MAX_GRID_NODES = 10**8
#: Parameters that must be positive wherever a chaospy distribution has them (scales and shapes).
POSITIVE_PARAMETERS = ("sigma", "scale", "shape", "df")
#: Further positive parameters of particular distributions.
POSITIVE_BY_DISTRIBUTION = {"Beta": ("alpha", "beta")}


# --------------------------------------------------------------------------- germs
@dataclass(eq=False)
class Germ:
    """One standardised random variable and its orthonormal polynomial family.

    Parameters
    ----------
    name : str
        Germ name (an input's name, or ``field[k]`` for the k-th KL variable).
    dist : chaospy.Distribution
        The law of the germ ξ (e.g. ``Normal(0, 1)`` for a Hermite germ).
    to_value : callable
        Maps germ values ξ to the physical input's values.
    family : str
        Human-readable name of the family ("Hermite", "Legendre", ...).
    from_value : callable, optional
        The inverse of ``to_value``: input values to germ values (what a
        surrogate evaluated in the scene's units needs); None where the
        basis plugin gives none.
    affine : bool, optional
        Whether ``to_value`` is affine in ξ (a KL variable's coefficients and its
        couplings ``E[ξ Φ_i Φ_j]`` are then exact in the germ); False: they are
        projected by quadrature.
    _rec : tuple, optional
        Internal cache of the recurrence coefficients; leave unset.
    """

    name: str
    dist: object
    to_value: Callable[[np.ndarray], np.ndarray]
    family: str
    from_value: Callable[[np.ndarray], np.ndarray] | None = field(default=None, repr=False)
    affine: bool = False
    _rec: tuple = field(default=None, repr=False)

    def recurrence(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Monic recurrence coefficients ``alpha_k, beta_k`` for k = 0..n (beta_0 = 1).

        Parameters
        ----------
        n : int
            Highest index k.

        Returns
        -------
        alpha : ndarray, shape (n + 1,)
            ``alpha_k`` (cached, extended on demand).
        beta : ndarray, shape (n + 1,)
            ``beta_k``.
        """
        if self._rec is None or len(self._rec[0]) < n + 1:
            m = max(n + 1, 16)
            try:
                ab = np.asarray(self.dist.ttr(np.arange(m)), float)
                alpha, beta = ab[0].ravel(), ab[1].ravel()
            except chaospy.UnsupportedFeature:
                coeffs = chaospy.stieltjes(m - 1, self.dist)[0]
                alpha, beta = coeffs[0, 0].astype(float), coeffs[1, 0].astype(float)
            beta = beta.copy()
            beta[0] = 1.0  # probability measure
            self._rec = (alpha, beta)
        return self._rec[0][: n + 1], self._rec[1][: n + 1]

    def evaluate(self, xi: np.ndarray, degree: int) -> np.ndarray:
        """Orthonormal polynomials ``φ_0..φ_degree`` at ``xi``: shape (len(xi), degree+1).

        Parameters
        ----------
        xi : array_like
            Germ values (flattened).
        degree : int
            Highest degree.

        Returns
        -------
        ndarray, shape (xi.size, degree + 1)
            ``φ_n(xi)`` in column n.
        """
        xi = np.asarray(xi, float).ravel()
        alpha, beta = self.recurrence(degree + 1)
        out = np.empty((xi.size, degree + 1))
        out[:, 0] = 1.0
        if degree >= 1:
            out[:, 1] = (xi - alpha[0]) / np.sqrt(beta[1])
        for k in range(1, degree):
            out[:, k + 1] = ((xi - alpha[k]) * out[:, k] - np.sqrt(beta[k]) * out[:, k - 1]) / np.sqrt(beta[k + 1])
        return out

    def gauss(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """n-point Gauss rule for the germ's law (exact to degree 2n − 1).

        Parameters
        ----------
        n : int
            Number of points.

        Returns
        -------
        nodes : ndarray, shape (n,)
            Gauss nodes.
        weights : ndarray, shape (n,)
            Their weights (sum 1).
        """
        return _gauss_cached(self, int(n))


@lru_cache(maxsize=512)
def _gauss_cached(germ: Germ, n: int):
    """Golub–Welsch n-point rule for ``germ``, cached per (germ, n)."""
    alpha, beta = germ.recurrence(n)
    if n == 1:
        return np.array([alpha[0]]), np.array([1.0])
    nodes, vecs = eigh_tridiagonal(alpha[:n], np.sqrt(beta[1:n]))
    weights = vecs[0] ** 2
    return nodes, weights / weights.sum()


def make_distribution(key: str, table: dict):
    """Build a chaospy distribution from a scene table ``{dist = NAME, **params}``.

    The parameters must be real numbers (finite, except ``lower`` and
    ``upper``, which may be infinite, e.g. for ``TruncNormal``); scales and
    shapes (:data:`POSITIVE_PARAMETERS`, Beta's ``alpha`` and ``beta``) must be
    positive and ``lower`` below ``upper``; and the distribution must have
    finite quantiles with a spread and finite first two moments in double
    precision (``Normal(0, 1e300)`` has not).

    Parameters
    ----------
    key : str
        The table's scene key, for messages.
    table : dict
        ``dist`` (a chaospy distribution name) and its keyword arguments.

    Returns
    -------
    chaospy.Distribution
        ``chaospy.NAME(**params)``.

    Raises
    ------
    SceneError
        If ``dist`` is missing or not a univariate chaospy distribution, or the parameters are refused.
    """
    table = dict(table)
    name = table.pop("dist", None)
    if not isinstance(name, str):
        raise SceneError(f"{key}.dist: missing or not a string; give a chaospy distribution "
                         f"name such as 'Normal', 'LogNormal' or 'Uniform'")
    known = sorted(n for n in dir(chaospy.distributions.collection)
                   if n[0].isupper() and not n.startswith("Mv") and n != "DiscreteUniform")
    if name not in known:
        import difflib
        near = difflib.get_close_matches(name, known, n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        raise SceneError(f"{key}.dist = {name!r}: not a univariate chaospy distribution{hint}; "
                         f"allowed: {', '.join(known)}")
    for param, value in table.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SceneError(f"{key}.{param} = {_short(value)}: expected a number (one real value)")
        if math.isnan(value) or (math.isinf(value) and param not in ("lower", "upper")):
            raise SceneError(f"{key}.{param} = {value}: expected a finite number")
    cls = getattr(chaospy, name)
    try:
        sig = inspect.signature(cls)
    except (TypeError, ValueError):
        sig = None
    try:
        dist = cls(**table)
    except Exception as exc:  # chaospy raises TypeError / ValueError / its own errors
        raise SceneError(f"{key}: chaospy.{name}{sig or '(...)'} does not accept {table}: {exc}") from None
    _check_distribution(key, name, dist, table, sig)
    return dist


def _short(value, limit: int = 40) -> str:
    """``repr(value)``, cut to ``limit`` characters for a one-line message."""
    try:
        text = repr(value)
    except RecursionError:
        text = f"<a {type(value).__name__} nested too deeply>"
    return text if len(text) <= limit else f"{text[:limit]}… ({len(text)} characters)"


def _check_distribution(key: str, name: str, dist, table: dict, sig) -> None:
    """SceneError unless the parameters of ``chaospy.name`` are in range and ``dist`` is usable."""
    params = {p.name: p.default for p in sig.parameters.values()
              if p.default is not inspect.Parameter.empty} if sig is not None else {}
    params.update(table)
    for param in POSITIVE_PARAMETERS + POSITIVE_BY_DISTRIBUTION.get(name, ()):
        if param in params and isinstance(params[param], (int, float)) and not params[param] > 0:
            raise SceneError(f"{key}.{param} = {params[param]}: must be > 0 for a {name} distribution; "
                             f"give a positive {param} (or make the input a constant parameter)")
    lo, hi = params.get("lower"), params.get("upper")
    if isinstance(lo, (int, float)) and isinstance(hi, (int, float)) and not lo < hi:
        raise SceneError(f"{key}.lower = {lo} must be less than {key}.upper = {hi}; swap them or widen the interval")
    args = ", ".join(f"{k}={v!r}" for k, v in table.items())
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            q = np.asarray(dist.inv(np.array([1e-3, 0.5, 1.0 - 1e-3])), float).ravel()
            m = np.asarray(dist.mom(np.array([1, 2])), float).ravel()
    except Exception as exc:  # chaospy's own assertions on parameters it cannot use
        raise SceneError(f"{key}: chaospy.{name}({args}) is not usable ({type(exc).__name__}: "
                         f"{_short(str(exc), 80)}); check its parameters") from None
    if q.size != 3 or not np.all(np.isfinite(q)) or not q[2] > q[0]:
        raise SceneError(f"{key}: chaospy.{name}({args}) has no finite spread of quantiles "
                         f"({', '.join(f'{v:.3g}' for v in q)} at 0.001, 0.5, 0.999); check its parameters")
    if m.size != 2 or not np.all(np.isfinite(m)):
        raise SceneError(f"{key}: chaospy.{name}({args}) has no finite mean and variance in double precision "
                         f"(E[X] = {m[0]:.3g}, E[X²] = {m[-1]:.3g}); use parameters of a smaller magnitude")


def askey_germ(name: str, dist, params: dict) -> Germ:
    """The default ("askey") germ for a chaospy distribution.

    Normal → Hermite in ξ ~ N(0, 1) with value ``mu + sigma ξ``;
    LogNormal → Hermite of the underlying normal, value ``shift + scale·exp(mu + sigma ξ)``
    (the lognormal law itself is moment-indeterminate);
    Uniform → Legendre in ξ ~ U(−1, 1);
    anything else → the distribution's own orthonormal family (Stieltjes).

    Parameters
    ----------
    name : str
        Germ name.
    dist : chaospy.Distribution
        The input's law.
    params : dict
        The parameters ``dist`` was built from (``mu``, ``sigma``, ``lower``, ...).

    Returns
    -------
    Germ
        The germ and its map to the input's values.
    """
    kind = type(dist).__name__
    if kind == "Normal":
        mu, sigma = params.get("mu", 0.0), params.get("sigma", 1.0)
        return Germ(name, chaospy.Normal(0, 1), lambda xi: mu + sigma * xi, "Hermite",
                    from_value=lambda v: (np.asarray(v, float) - mu) / sigma, affine=True)
    if kind == "LogNormal":
        mu, sigma = params.get("mu", 0.0), params.get("sigma", 1.0)
        shift, scale = params.get("shift", 0.0), params.get("scale", 1.0)

        def lognormal_germ(v):
            with np.errstate(divide="ignore", invalid="ignore"):
                return (np.log((np.asarray(v, float) - shift) / scale) - mu) / sigma
        return Germ(name, chaospy.Normal(0, 1),
                    lambda xi: shift + scale * np.exp(mu + sigma * xi), "Hermite (underlying normal)",
                    from_value=lognormal_germ)
    if kind == "Uniform":
        lo, hi = params.get("lower", 0.0), params.get("upper", 1.0)
        return Germ(name, chaospy.Uniform(-1, 1), lambda xi: lo + (hi - lo) * (xi + 1.0) / 2.0, "Legendre",
                    from_value=lambda v: 2.0 * (np.asarray(v, float) - lo) / (hi - lo) - 1.0, affine=True)
    return Germ(name, dist, lambda xi: xi, f"orthonormal for {kind} (Stieltjes)",
                from_value=lambda v: np.asarray(v, float), affine=True)


def uniform_germ(name: str, dist, params: dict) -> Germ:
    """The bounded germ (``stochastic.basis = "uniform"``): every input through its inverse CDF.

    The input X of CDF F is ``F⁻¹((ξ + 1)/2)`` with ξ ~ U(−1, 1) and Legendre polynomials in ξ, the
    isoprobabilistic transform of generalised polynomial chaos: the same law as the
    :func:`askey_germ` input, on a bounded germ.  A Gaussian input is then not linear in its germ
    (its projection converges more slowly in the order), but the Gauss nodes stay inside the
    germ's support instead of reaching 5–8 standard deviations out, where a Galerkin expansion
    through shocks grows without bound (docs/stability.md, issue 20).  A Uniform input is the
    askey germ itself (linear).

    Parameters
    ----------
    name : str
        Germ name.
    dist : chaospy.Distribution
        The input's law.
    params : dict
        The parameters ``dist`` was built from.

    Returns
    -------
    Germ
        A Legendre germ and its maps to and from the input's values.
    """
    kind = type(dist).__name__
    if kind == "Uniform":
        return askey_germ(name, dist, params)

    def to_value(xi):
        return np.asarray(dist.inv(np.clip((np.asarray(xi, float) + 1.0) / 2.0, 0.0, 1.0)), float)

    def from_value(v):
        return 2.0 * np.asarray(dist.fwd(np.asarray(v, float)), float) - 1.0
    return Germ(name, chaospy.Uniform(-1, 1), to_value, f"Legendre (through the {kind} inverse CDF)",
                from_value=from_value)


def standard_normal_germ(name: str) -> Germ:
    """A Hermite germ ξ ~ N(0, 1) whose value is ξ itself (KL variables, Eq. 29).

    Parameters
    ----------
    name : str
        Germ name.

    Returns
    -------
    Germ
        The standard normal germ.
    """
    return Germ(name, chaospy.Normal(0, 1), lambda xi: xi, "Hermite", from_value=lambda v: np.asarray(v, float),
                affine=True)


def input_germ(builder: Callable, name: str, table: dict) -> Germ:
    """The germ of the scene input ``name`` (its table ``{dist = ..., **params}``) from a basis plugin.

    The one way germs are made from scene inputs: by the problem before a
    run, and from a saved run's metadata for its surrogate.

    Parameters
    ----------
    builder : callable
        A registered stochastic basis, ``builder(name, dist, params) -> Germ`` (e.g. :func:`askey_germ`).
    name : str
        The input's name.
    table : dict
        Its scene table, ``stochastic.inputs.<name>``.

    Returns
    -------
    Germ
        The germ the basis gives the input.

    Raises
    ------
    SceneError
        If the table is not a valid distribution (see :func:`make_distribution`).
    """
    params = {k: v for k, v in table.items() if k != "dist"}
    return builder(name, make_distribution(f"stochastic.inputs.{name}", table), params)


def kl_germ(builder: Callable, name: str) -> Germ:
    """The germ of one Karhunen–Loève variable (a standard normal, Eq. 29) from a basis plugin.

    With the default basis a Hermite germ whose value is itself; with ``stochastic.basis = "uniform"``
    a bounded Legendre germ through the standard normal's inverse CDF.

    Parameters
    ----------
    builder : callable
        A registered stochastic basis, ``builder(name, dist, params) -> Germ``.
    name : str
        The germ's name, ``field[k]``.

    Returns
    -------
    Germ
    """
    return input_germ(builder, name, {"dist": "Normal", "mu": 0.0, "sigma": 1.0})


def germs_from_uniforms(germs: Sequence[Germ], u: np.ndarray) -> np.ndarray:
    """Germ values from uniform numbers in [0, 1): column d through germ d's inverse CDF.

    How every sampling method draws its germs (Monte Carlo, regression designs,
    pick-freeze matrices, surrogate samples), so that the same uniforms give
    the same samples everywhere.

    Parameters
    ----------
    germs : sequence of Germ
        The p germs.
    u : ndarray, shape (..., p)
        Uniform numbers.

    Returns
    -------
    ndarray
        Shaped like ``u``.
    """
    u = np.asarray(u, float)
    xi = np.empty_like(u)
    for d, g in enumerate(germs):
        xi[..., d] = np.asarray(g.dist.inv(u[..., d].ravel())).reshape(u.shape[:-1])
    return xi


def tensor_grid(rules) -> tuple[np.ndarray, np.ndarray]:
    """Tensor product of 1-D rules [(nodes, weights), ...] → (nodes (Q, d), weights (Q,)).

    Parameters
    ----------
    rules : sequence of (ndarray, ndarray)
        The d 1-D rules; empty gives the one-point rule in 0 dimensions.

    Returns
    -------
    nodes : ndarray, shape (Q, d)
        All node combinations, the last axis varying fastest.
    weights : ndarray, shape (Q,)
        Products of the 1-D weights.

    Raises
    ------
    SSPHError
        When the grid would hold more than :data:`MAX_GRID_NODES` nodes.
    """
    if not rules:
        return np.zeros((1, 0)), np.ones(1)
    sizes = [len(r[0]) for r in rules]
    check_grid(sizes)
    nodes = np.array(list(itertools.product(*[r[0] for r in rules]))).reshape(-1, len(rules))
    weights = np.prod(np.array(list(itertools.product(*[r[1] for r in rules]))), axis=1).reshape(-1)
    return nodes, weights


def check_grid(points: Sequence[int], limit: int = MAX_GRID_NODES) -> int:
    """The node count ``Π points`` of a tensor grid; an SSPHError above ``limit``.

    Parameters
    ----------
    points : sequence of int
        Points per germ.
    limit : int, optional
        Most nodes allowed.

    Returns
    -------
    int
        The node count.

    Raises
    ------
    SSPHError
        When the count exceeds ``limit``, with the count and the knobs that lower it.
    """
    count = math.prod(int(n) for n in points)
    if count > limit:
        raise SSPHError(f"a tensor Gauss grid over {len(points)} germs needs {grid_text(points)} nodes, more than "
                        f"the limit of {limit:.3g}; lower stochastic.order (or the level), the number of random "
                        f"inputs or KL modes, or set stochastic.max_degree — or use Monte Carlo")
    return count


def grid_text(points: Sequence[int]) -> str:
    """A node count for messages: ``2^81 = 2.42e+24`` for equal sizes, else the product.

    Parameters
    ----------
    points : sequence of int
        Points per germ.

    Returns
    -------
    str
    """
    count = math.prod(int(n) for n in points)
    text = f"{count:,}" if count < 10**9 else f"{float(count):.3g}"
    if len(points) > 1 and len(set(points)) == 1:
        return f"{points[0]}^{len(points)} = {text}"
    return text


def rule_points(degrees: Sequence[int], extra: int = 8, budget: int = 100_000) -> list[int]:
    """Points per germ of :meth:`PolynomialBasis.tensor_rule` for germs of these degrees, without building it.

    Each germ gets ``degree + 1 + extra`` points, ``extra`` lowered until the
    grid holds at most ``budget`` nodes or it reaches 0.

    Parameters
    ----------
    degrees : sequence of int
        The basis' highest degree in each germ of the rule.
    extra : int, optional
        Points per germ beyond ``degree + 1``.
    budget : int, optional
        Most nodes of the grid (exceeded only at ``extra = 0``).

    Returns
    -------
    list of int
        Points per germ; the node count is their product.
    """
    extra = int(extra)
    while True:
        npts = [int(d) + 1 + extra for d in degrees]
        if int(np.prod(npts, dtype=float)) <= budget or extra == 0:
            return npts
        extra -= 1


def basis_size(n_germs: int, order: int, caps: Sequence[int] | None = None) -> int:
    """The number of multi-indices :func:`multi_indices` would return, without building them.

    ``P = C(p + q, q)`` without caps; with caps, by inclusion–exclusion over
    the capped germs (the generating function ``Π_d (1 − x^(c_d+1)) / (1 − x)^p``).

    Parameters
    ----------
    n_germs : int
        Number of germs p.
    order : int
        Total degree q (≥ 0).
    caps : sequence of int, optional
        Degree cap per germ.

    Returns
    -------
    int
        P, exactly (a Python int, however large); where many germs carry distinct
        large caps (more than 100 000 terms) a lower bound.
    """
    order = int(order)
    if order < 0:
        return 0
    caps = [order] * n_germs if caps is None else [min(int(c), order) for c in caps]
    capped = [c for c in caps if c < order]
    if sum(caps) <= order:                      # the caps alone bound the total degree
        return math.prod(c + 1 for c in caps)
    terms = {0: 1}                              # exponent → coefficient of Π (1 − x^(c+1)), up to x^order
    for c in capped:
        step = dict(terms)
        for e, v in terms.items():
            if e + c + 1 <= order:
                step[e + c + 1] = step.get(e + c + 1, 0) - v
        terms = {e: v for e, v in step.items() if v}
        if len(terms) > 100_000:                # pathological caps: a lower bound, α_d ≤ min(c_d, q // p)
            return math.prod(min(c, order // max(n_germs, 1)) + 1 for c in caps)
    return sum(v * math.comb(n_germs + order - e, n_germs) for e, v in terms.items())


# --------------------------------------------------------------------- index sets
def multi_indices(n_germs: int, order: int, caps: Sequence[int] | None = None) -> np.ndarray:
    """Multi-indices with total degree ≤ ``order`` (Eq. 11) and ``α_d ≤ caps[d]``.

    Ordered by total degree, then with earlier germs first; the first row is 0.

    Parameters
    ----------
    n_germs : int
        Number of germs p.
    order : int
        Total degree q.
    caps : sequence of int, optional
        Degree cap per germ (default ``order``).

    Returns
    -------
    ndarray of int64, shape (P, n_germs)
        The multi-indices α.
    """
    caps = [order] * n_germs if caps is None else [min(int(c), order) for c in caps]
    rows: list[tuple[int, ...]] = []

    def rec(prefix, d, left):
        if d == n_germs:
            rows.append(tuple(prefix))
            return
        for a in range(min(caps[d], left) + 1):
            rec(prefix + [a], d + 1, left - a)

    rec([], 0, order)
    rows.sort(key=lambda a: (sum(a), tuple(-v for v in a)))
    return np.array(rows, dtype=np.int64).reshape(len(rows), n_germs)  # no germs: one row, the constant


# -------------------------------------------------------------------------- basis
class PolynomialBasis:
    """Orthonormal product basis over a multi-index set.

    Parameters
    ----------
    germs : list of Germ
        The p germs.
    indices : ndarray of int, shape (P, p)
        Multi-indices, e.g. from :func:`multi_indices` (row 0 must be the zero index).

    Raises
    ------
    ValueError
        If the first multi-index is not zero.
    """

    def __init__(self, germs: Sequence[Germ], indices: np.ndarray):
        self.germs = list(germs)
        indices = np.asarray(indices, dtype=np.int64)
        self.indices = indices.reshape(max(1, indices.shape[0]) if indices.ndim else 1, len(self.germs))
        if self.indices.shape[0] == 0 or self.indices[0].any():
            raise ValueError("the first multi-index must be the zero index")
        self.degree = self.indices.max(axis=0) if self.indices.size else np.zeros(0, int)

    @property
    def size(self) -> int:
        """Number of basis functions P."""
        return self.indices.shape[0]

    @property
    def dim(self) -> int:
        """Number of germs p."""
        return len(self.germs)

    # ---------------------------------------------------------------- evaluation
    def evaluate(self, xi: np.ndarray, dims: Sequence[int] | None = None) -> np.ndarray:
        """``Φ_α(ξ)`` at samples ``xi`` of shape (S, len(dims)) → (S, P).

        With ``dims`` given, ``xi`` holds only those germs; basis functions with
        a non-zero degree in any other germ are returned as 0, which is what a
        projection of a function of ``dims`` alone needs (E[φ_n] = 0 for n ≥ 1).

        Parameters
        ----------
        xi : ndarray, shape (S, len(dims))
            Germ samples (reshaped if not 2-D).
        dims : sequence of int, optional
            Germs the columns of ``xi`` hold (default all).

        Returns
        -------
        ndarray, shape (S, P)
            ``Φ_α`` at each sample.
        """
        dims = list(range(self.dim)) if dims is None else list(dims)
        xi = np.asarray(xi, float)
        if xi.ndim != 2:
            xi = xi.reshape(-1, len(dims))
        out = np.ones((xi.shape[0], self.size))
        for col, d in enumerate(dims):
            table = self.germs[d].evaluate(xi[:, col], int(self.degree[d]))
            out *= table[:, self.indices[:, d]]
        others = [d for d in range(self.dim) if d not in dims]
        if others:
            out[:, self.indices[:, others].any(axis=1)] = 0.0
        return out

    # ---------------------------------------------------------------- quadrature
    def tensor_rule(self, dims: Sequence[int], extra: int = 8, budget: int = 100_000):
        """Tensor Gauss rule over germs ``dims``: (nodes (Q, len(dims)), weights (Q,)).

        Each germ gets ``degree_d + 1 + extra`` points (exact for products of
        two basis functions times a polynomial of degree ≤ 2·extra + 1); extra
        is lowered until the grid holds at most ``budget`` points.

        Parameters
        ----------
        dims : sequence of int
            The germs.
        extra : int, optional
            Points per germ beyond ``degree_d + 1``.
        budget : int, optional
            Most nodes of the grid.

        Returns
        -------
        nodes : ndarray, shape (Q, len(dims))
            Germ values.
        weights : ndarray, shape (Q,)
            Quadrature weights (sum 1).

        Raises
        ------
        SSPHError
            When even ``extra = 0`` gives more than :data:`MAX_GRID_NODES` nodes (checked before
            any node is built).
        """
        dims = list(dims)
        if not dims:
            return np.zeros((1, 0)), np.ones(1)
        npts = rule_points([self.degree[d] for d in dims], extra, budget)
        check_grid(npts)
        return tensor_grid([self.germs[d].gauss(n) for d, n in zip(dims, npts)])

    def project_adaptive(self, func: Callable[[np.ndarray], np.ndarray], dims: Sequence[int],
                         extras: Sequence[int] = (0, 1, 2, 4, 8), tol: float = 1e-10) -> tuple[np.ndarray, int]:
        """``E[f Φ_l]`` with as few Gauss nodes as ``f`` needs: (coefficients, extra used).

        ``func(nodes)`` returns f at germ nodes (Q, len(dims)) as (K, Q).  The
        rule grows through ``extras`` (see :meth:`tensor_rule`) until two
        successive projections agree to ``tol`` (relative): a polynomial f of
        degree ≤ q + 1 stops at the second rule (for 5 germs at q = 3: 4⁵ and
        5⁵ nodes instead of 10⁵), a non-polynomial one goes on to the largest.

        Parameters
        ----------
        func : callable
            ``func(nodes) -> (K, Q)`` values of f.
        dims : sequence of int
            The germs f depends on.
        extras : sequence of int, optional
            Increasing ``extra`` values tried (:meth:`tensor_rule`).
        tol : float, optional
            Relative agreement that stops the search.

        Returns
        -------
        coeffs : ndarray, shape (K, P)
            The projection.
        extra : int
            The ``extra`` of the rule that gave ``coeffs``.
        """
        previous, used = None, None
        for extra in extras:
            nodes, weights = self.tensor_rule(dims, extra)
            coeffs = self.project(func(nodes), dims, nodes, weights)
            if previous is not None:
                scale = max(float(np.abs(coeffs).max()), 1e-300)
                if float(np.abs(coeffs - previous).max()) <= tol * scale:
                    return coeffs, used
            previous, used = coeffs, extra
            if nodes.shape[0] >= np.prod([int(self.degree[d]) + 1 + extras[-1] for d in dims], dtype=float):
                break                     # the budget capped the rule: no larger one exists
        return previous, used

    def project(self, values: np.ndarray, dims: Sequence[int], nodes: np.ndarray,
                weights: np.ndarray) -> np.ndarray:
        """Galerkin projection ``û_l = E[f Φ_l]`` (Eq. 25–26) from ``values`` (..., Q).

        Parameters
        ----------
        values : ndarray, shape (..., Q)
            Values of f at the nodes.
        dims : sequence of int
            Germs of the node columns.
        nodes, weights : ndarray
            A rule from :meth:`tensor_rule` over ``dims``.

        Returns
        -------
        ndarray, shape (..., P)
            The coefficients ``û_l``.
        """
        phi = self.evaluate(nodes, dims)                 # (Q, P)
        return np.asarray(values) @ (weights[:, None] * phi)

    def germ_values(self, dims: Sequence[int], nodes: np.ndarray) -> dict[str, np.ndarray]:
        """Physical input values at germ nodes, keyed by germ name.

        Parameters
        ----------
        dims : sequence of int
            Germs of the node columns.
        nodes : ndarray, shape (Q, len(dims))
            Germ values.

        Returns
        -------
        dict of str to ndarray, shape (Q,)
            ``germ.to_value`` of each column.
        """
        return {self.germs[d].name: self.germs[d].to_value(nodes[:, c]) for c, d in enumerate(dims)}

    # ---------------------------------------------------------- Galerkin tensors
    def mass_matrix(self) -> np.ndarray:
        """``E[Φ_i Φ_j]`` by quadrature (the identity for an orthonormal basis, Eq. 20).

        Returns
        -------
        ndarray, shape (P, P)
            The mass matrix.
        """
        return self.coupling_matrix(lambda values: 1.0, list(range(self.dim)), extra=0)

    def coupling_matrix(self, func: Callable[[dict], np.ndarray], dims: Sequence[int],
                        extra: int = 32, physical: bool = True) -> np.ndarray:
        """``C_ij = E[a(ξ) Φ_i Φ_j]`` for a coefficient ``a`` of the germs ``dims`` (Alg. 4).

        ``func`` receives the physical values of the germs in ``dims`` at the
        quadrature nodes (a dict keyed by germ name; the germ values themselves
        when ``physical`` is false) and returns ``a`` there.  Germs outside
        ``dims`` contribute ``δ_{α_i,d α_j,d}``.

        Parameters
        ----------
        func : callable
            ``func(values: dict) -> a`` at the nodes (array of shape (Q,), or a scalar).
        dims : sequence of int
            The germs ``a`` depends on.
        extra : int, optional
            Extra Gauss points per germ (:meth:`tensor_rule`).
        physical : bool, optional
            Pass physical values (True) or germ values.

        Returns
        -------
        ndarray, shape (P, P)
            ``C_ij``.
        """
        dims = list(dims)
        nodes, weights = self.tensor_rule(dims, extra=extra)
        values = self.germ_values(dims, nodes) if physical else \
            {self.germs[d].name: nodes[:, c] for c, d in enumerate(dims)}
        a = np.broadcast_to(np.asarray(func(values), float), weights.shape)
        phi = np.ones((weights.size, self.size))
        for col, d in enumerate(dims):
            table = self.germs[d].evaluate(nodes[:, col], int(self.degree[d]))
            phi *= table[:, self.indices[:, d]]
        mat = phi.T @ ((weights * a)[:, None] * phi)
        others = [d for d in range(self.dim) if d not in dims]
        if others:
            same = np.all(self.indices[:, None, others] == self.indices[None, :, others], axis=2)
            mat = np.where(same, mat, 0.0)
        return mat

    def linear_coupling(self, germ: int) -> sp.csr_matrix:
        """``E[ξ_m Φ_i Φ_j]`` for germ ``m`` as a sparse matrix (KL coefficients, Eq. 29).

        Parameters
        ----------
        germ : int
            Index m of the germ.

        Returns
        -------
        scipy.sparse.csr_matrix, shape (P, P)
            Entries below 1e-13 in magnitude dropped.
        """
        return self._one_germ_coupling(germ, extra=1, physical=False)

    def _one_germ_coupling(self, germ: int, extra: int, physical: bool) -> sp.csr_matrix:
        """``E[g Φ_i Φ_j]`` (germ values) or ``E[v Φ_i Φ_j]`` (``physical``: the germ's values), sparse."""
        mat = self.coupling_matrix(lambda v: next(iter(v.values())), [germ], extra=extra, physical=physical)
        mat[np.abs(mat) < 1e-13] = 0.0
        return sp.csr_matrix(mat)

    def kl_coupling(self, germ: int) -> sp.csr_matrix:
        """``E[v_m Φ_i Φ_j]`` with ``v_m`` germ m's value, the KL variable it carries: :meth:`linear_coupling`
        where the germ is affine (exact), else by a Gauss rule :data:`KL_POINTS` points above the degree (a
        bounded germ through the standard normal's inverse CDF, ``stochastic.basis = "uniform"``, whose log
        singularities at ±1 make the rule converge as n⁻²: 33 points are 1e-3 off, 1000 points 8e-7).

        Parameters
        ----------
        germ : int
            Index m of the germ.

        Returns
        -------
        scipy.sparse.csr_matrix, shape (P, P)
            Entries below 1e-13 in magnitude dropped.
        """
        if self.germs[germ].affine:
            return self.linear_coupling(germ)
        return self._one_germ_coupling(germ, extra=KL_POINTS, physical=True)

    def triple_tensor(self, tol: float = 1e-13) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Non-zeros of ``E[Φ_i Φ_j Φ_k]`` as (i, j, k, value) arrays.

        Factorised: ``Π_d t_d[α_i,d, α_j,d, α_k,d]`` with ``t_d`` the 1-D triple
        products from a Gauss rule exact for degree 3·deg_d.

        Parameters
        ----------
        tol : float, optional
            Entries of magnitude up to ``tol`` are dropped.

        Returns
        -------
        i, j, k : ndarray of int
            Indices of the non-zeros, i ascending.
        value : ndarray
            ``E[Φ_i Φ_j Φ_k]``.
        """
        tables = self._triple_tables()
        ii, jj, kk, vv = [], [], [], []
        idx = self.indices
        for i in range(self.size):
            block = np.ones((self.size, self.size))
            for d, t in enumerate(tables):
                block *= t[idx[i, d]][idx[:, d][:, None], idx[:, d][None, :]]
            j, k = np.nonzero(np.abs(block) > tol)
            ii.append(np.full(j.size, i))
            jj.append(j)
            kk.append(k)
            vv.append(block[j, k])
        return (np.concatenate(ii), np.concatenate(jj), np.concatenate(kk), np.concatenate(vv))

    def _triple_tables(self) -> list[np.ndarray]:
        """The 1-D triple products ``t_d[a, b, c] = E[φ_a φ_b φ_c]`` of each germ (exact Gauss rules)."""
        tables = []
        for d, g in enumerate(self.germs):
            q = int(self.degree[d])
            nodes, weights = g.gauss((3 * q) // 2 + 1)
            phi = g.evaluate(nodes, q)
            tables.append(np.einsum("n,na,nb,nc->abc", weights, phi, phi, phi))
        return tables

    def triple_nonzeros(self, samples: int = 1024, tol: float = 1e-13, chunk: int = 64) -> int:
        """The number of non-zeros :meth:`triple_tensor` would return, without building it.

        Exact when ``P² ≤ samples``; otherwise estimated from ``samples``
        pairs (i, j) drawn with a fixed seed, each counting its k with
        ``|E[Φ_i Φ_j Φ_k]| > tol`` (``samples · P · p`` operations instead of ``P³ · p``).

        Parameters
        ----------
        samples : int, optional
            Pairs (i, j) counted.
        tol : float, optional
            As for :meth:`triple_tensor`.
        chunk : int, optional
            Pairs evaluated together (memory ``8 · chunk · P`` bytes).

        Returns
        -------
        int
            The count (estimated above ``P² > samples``).
        """
        size = self.size
        if size * size <= samples:
            ii, jj = (a.ravel() for a in np.meshgrid(np.arange(size), np.arange(size), indexing="ij"))
        else:
            rng = np.random.default_rng(0)
            ii, jj = rng.integers(size, size=samples), rng.integers(size, size=samples)
        tables, idx, hits = self._triple_tables(), self.indices, 0
        for start in range(0, ii.size, chunk):
            i, j = ii[start:start + chunk], jj[start:start + chunk]
            block = np.ones((i.size, size))
            for d, t in enumerate(tables):
                block *= t[idx[i, d][:, None], idx[j, d][:, None], idx[:, d][None, :]]
            hits += int(np.count_nonzero(np.abs(block) > tol))
        return hits if ii.size == size * size else int(round(hits * size * size / ii.size))

    # ---------------------------------------------------------------- statistics
    @staticmethod
    def mean(coeffs: np.ndarray) -> np.ndarray:
        """Mean from coefficients (last axis = basis): ``û_0``.

        Parameters
        ----------
        coeffs : ndarray, shape (..., P)
            PC coefficients.

        Returns
        -------
        ndarray, shape (...)
            The mean.
        """
        return coeffs[..., 0]

    @staticmethod
    def variance(coeffs: np.ndarray) -> np.ndarray:
        """Variance from coefficients: ``Σ_{l≥1} û_l²`` (orthonormality, Eq. 20).

        Parameters
        ----------
        coeffs : ndarray, shape (..., P)
            PC coefficients, basis on the last axis.

        Returns
        -------
        ndarray, shape (...)
            The variance.
        """
        return np.sum(coeffs[..., 1:] ** 2, axis=-1)
