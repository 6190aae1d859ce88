"""Scene files (TOML) → validated :class:`Scene` objects.

A scene file is data, never executed: it is read with :mod:`tomllib`, every
key is checked against :data:`SCHEMA` (type, range, allowed values, with a
"did you mean" for near misses), and cross-checked against the chosen
operator, kernel, integrator and basis.  Overrides use the file's dotted keys
(``{"stochastic.order": 3}``, or ``--set stochastic.order=3`` on the CLI).
"""
from __future__ import annotations

import warnings

import copy
import difflib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from ..errors import SceneError
from .expressions import CONSTANTS, FUNCTIONS, parse

COORDS = ("x", "y", "z")
DISCRETISATION = ("h", "dx")   # names expressions may use: smoothing length, particle spacing


@dataclass(frozen=True)
class Key:
    """One scene key: its type, default (``REQUIRED`` if none) and a check.

    Parameters
    ----------
    kind : str
        ``str``, ``bool``, ``int``, ``float``, ``dt``, ``substeps``, ``expr``, ``floats``, ``ints`` or ``bools``.
    default : object
        The value of an absent key, or ``REQUIRED``.
    check : callable, optional
        ``check(value)`` returns None if the value is allowed, else what is wrong with it.
    doc : str
        Shown in the message of a missing required key.
    """
    kind: str
    default: Any = None
    check: Callable[[Any], str | None] | None = None
    doc: str = ""


REQUIRED = object()
FREE = "free"  # a table whose keys are names chosen by the user
#: ``stochastic.q_norm`` of a hyperbolic set that does not give one.
DEFAULT_Q_NORM = 0.5

def q_norm(stochastic: dict) -> float:
    """The hyperbolic cross's s of a validated ``[stochastic]`` table (its ``q_norm``, or the default)."""
    return DEFAULT_Q_NORM if stochastic["q_norm"] is None else float(stochastic["q_norm"])


#: The multi-index sets ``stochastic.index_set`` names (see :mod:`ssph_core.stochastic.index_sets`).
INDEX_SETS = ("total", "anisotropic", "hyperbolic", "adaptive")

#: Most integrator steps a run may take: ``ceil(t_end / dt)`` steps, times ``time.substeps``.
MAX_STEPS = 10**8
#: Highest total degree ``stochastic.order`` (the solvers' memory guards usually refuse far below it).
MAX_ORDER = 1000


def spacing_limits(dim: int) -> tuple[float, float]:
    """Smallest and largest particle spacing and smoothing length allowed in ``dim`` dimensions.

    The kernels and the Laplacian divide by ``h^(d+2)``; the limits keep it
    between 1e-300 and 1e300, far from underflow (denormals, division by
    zero) and overflow.

    Parameters
    ----------
    dim : int
        1, 2 or 3.

    Returns
    -------
    tuple of float
        ``(1e-300 ** (1/(d+2)), 1e300 ** (1/(d+2)))``: 1e-100 and 1e100 in 1-D, 1e-60 and 1e60 in 3-D.
    """
    return 10.0 ** (-300 / (dim + 2)), 10.0 ** (300 / (dim + 2))


def time_steps(dt: float, t_end: float) -> int:
    """The number of steps of the time grid, ``ceil(t_end / dt)`` (at least 1), as the integrator takes them.

    Parameters
    ----------
    dt, t_end : float
        The step and the horizon (positive, finite).

    Returns
    -------
    int
    """
    ratio = t_end / dt - 1e-9
    return max(1, math.ceil(ratio)) if math.isfinite(ratio) else MAX_STEPS * 10**9


def short(value, limit: int = 40) -> str:
    """``repr(value)`` for a one-line message, cut to ``limit`` characters.

    Parameters
    ----------
    value : object
    limit : int, optional

    Returns
    -------
    str
    """
    try:
        text = repr(value)
    except RecursionError:
        text = f"<a {type(value).__name__} nested too deeply>"
    return text if len(text) <= limit else f"{text[:limit]}… ({len(text)} characters)"


def _positive(v):
    """Check: a positive finite number."""
    return None if v > 0 and math.isfinite(v) else "must be a positive finite number"


def _at_least(m):
    """A check that the value is at least ``m``."""
    return lambda v: None if v >= m else f"must be ≥ {m}"


def _fraction(v):
    """Check: a number in (0, 1]."""
    return None if 0 < v <= 1 else "must be in (0, 1]"


SCHEMA: dict[str, Any] = {
    "name": Key("str", REQUIRED),
    "operator": Key("str", REQUIRED, doc="a registered PDE plugin"),
    "description": Key("str", ""),
    "readings": Key("str", "", doc="how the scene reads what the paper leaves open"),
    "domain": {
        "lower": Key("floats", REQUIRED),
        "upper": Key("floats", REQUIRED),
        "periodic": Key("bools", REQUIRED),
        "walls": Key("str", "none", lambda v: None if v in ("none", "dirichlet") else "allowed: none, dirichlet",
                     "non-periodic axes: 'none' (the particles just end; the corrected gradient copes) or "
                     "'dirichlet' (ghost particles carrying the [boundary] data, paper §3.3)"),
        "shapes": Key("shapes", [], doc="a domain other than the box: primitives (ball, box, polygon, halfspace) "
                      "combined in order by union, intersection or difference; the box holds their particle "
                      "lattice, and walls are their boundary (docs/geometry.md)"),
    },
    "particles": {
        "n": Key("ints", REQUIRED, lambda v: None if all(n >= 2 for n in v) else "needs ≥ 2 particles per axis"),
        "h_factor": Key("float", 1.2, _positive, "smoothing length h = h_factor · dx"),
        "kernel": Key("str", "cubic_spline"),
        "correction": Key("bool", True, doc="gradient correction B of Eq. 27-28"),
        "laplacian": Key("str", "brookshaw", lambda v: None if v in ("brookshaw", "gradient_twice")
                         else "allowed: brookshaw, gradient_twice"),
        "motion": Key("str", "fixed", lambda v: None if v in ("fixed", "mean") else "allowed: fixed, mean",
                      "'fixed' (Eulerian particles) or 'mean': the particles move with the mean of the "
                      "operator's transport velocity (paper Alg. 3, lines 13, 15, 22; ALE form)"),
        "shifting": Key("float", 0.0, lambda v: None if v >= 0 and math.isfinite(v) else "must be ≥ 0",
                        "moving particles: A of the Fickian particle shift w_s = −A h max|w| ∇C (Lind et al. "
                        "2012), which keeps them regular in compressions and expansions; 0 = off"),
        "remesh": Key("int", 0, lambda v: None if v >= 0 else "must be ≥ 0",
                      "moving particles: put them back on the lattice every this many steps, the fields "
                      "interpolated there by the M4' kernel over the particles and their wall ghosts "
                      "(remeshed SPH; engine/remesh.py); 0 = never"),
        "fill": Key("str", "lattice", lambda v: None if v in ("lattice", "conforming") else
                    "allowed: lattice, conforming",
                    "domain.shapes: 'lattice' (the box's cell centres inside the shapes) or 'conforming' (those "
                    "within one spacing of the wall moved onto a layer half a spacing inside it)"),
        "file": Key("str", "", doc="particles from a point-cloud file instead of the lattice: .npz (x, volume, "
                    "optional wall_x, wall_normal) or any meshio format (point data volume, normal); relative to "
                    "the scene file; particles.n still sets dx and h = h_factor · dx (docs/geometry.md)"),
        "h": Key("str", "fixed", lambda v: None if v in ("fixed", "adaptive") else "allowed: fixed, adaptive",
                 "moving particles: 'fixed' keeps h = h_factor · dx; 'adaptive' gives each particle "
                 "h_i = h_factor · max(V_i, V⁰_i)^(1/d), so particles the flow spreads keep their neighbours"),
    },
    "time": {
        "dt": Key("dt", REQUIRED, _positive, 'a step > 0, or "auto" (from the operator\'s spectrum)'),
        "t_end": Key("float", REQUIRED, _positive),
        "integrator": Key("str", "heun"),
        "snapshots": Key("int", 11, _at_least(2)),
        "substeps": Key("substeps", "auto", doc='steps per dt (an integer ≥ 1), or "auto": as many as the '
                        'diffusion terms need for stability (recorded in the metadata)'),
        "splitting": Key("str", "none", lambda v: None if v in ("none", "diffusion") else
                         "allowed: none, diffusion",
                         "'none': one integrator step of the whole right-hand side per substep; 'diffusion': "
                         "Strang splitting, the diffusion terms a·Δu alone in time.substeps substeps of each "
                         "half step, the rest once per dt"),
    },
    "stochastic": {
        "order": Key("int", REQUIRED, lambda v: None if 0 <= v <= MAX_ORDER else
                     f"must be in 0 … {MAX_ORDER}; give a total degree in that range",
                     "maximum total degree q (Eq. 11)"),
        "basis": Key("str", "askey", doc="the germs of the scene's inputs: 'askey' (Normal → Hermite, LogNormal → "
                     "Hermite of the underlying normal, Uniform → Legendre, else Stieltjes) or 'uniform' (every input "
                     "F⁻¹((ξ + 1)/2) of a Legendre germ ξ ~ U(−1, 1): bounded germs, for shocks), or a plugin's"),
        "index_set": Key("str", "total", lambda v: None if v in INDEX_SETS else
                         f"allowed: {', '.join(INDEX_SETS)}",
                         "which multi-indices up to stochastic.order: 'total' (Eq. 11), 'anisotropic' "
                         "(stochastic.weights), 'hyperbolic' (stochastic.q_norm) or 'adaptive' "
                         "(stochastic.adaptive)"),
        "weights": FREE,
        "q_norm": Key("float", None, _fraction, "hyperbolic cross: (Σ α_d^s)^(1/s) ≤ q with s = q_norm "
                      f"(default {DEFAULT_Q_NORM}); only for index_set = 'hyperbolic'"),
        "adaptive": {
            "method": Key("str", "enrich", lambda v: None if v in ("enrich", "prune") else "allowed: enrich, prune",
                          "'enrich': passes from total degree adaptive.start that add the forward neighbours of "
                          "the terms at the tolerance; 'prune': one pass of total degree stochastic.order on the "
                          "pilot lattice (adaptive.pilot, required), keeping the terms at the tolerance and their "
                          "backward neighbours"),
            "tolerance": Key("float", 1e-3, lambda v: None if 0 < v < 1 else "must be in (0, 1)",
                             "enrich: refine the neighbours of every term holding at least this share of the "
                             "variance; prune: keep every term holding at least this share"),
            "start": Key("int", 1, _at_least(1), "total degree of the first pass"),
            "passes": Key("int", 4, _at_least(1), "most enrichment passes after the first"),
            "pilot": Key("ints", None, lambda v: None if all(n >= 2 for n in v) else "needs ≥ 2 particles per axis",
                         "particles.n of the passes that choose the set; the chosen set then runs once at the "
                         "scene's particles.n (default: every pass at the scene's)"),
        },
        "products": Key("str", "galerkin", lambda v: None if v in ("galerkin", "quadrature") else
                        "allowed: galerkin, quadrature",
                        "S-SPH nonlinear terms: 'galerkin' (pairwise products through E[Φ_i Φ_j Φ_k], App. B) or "
                        "'quadrature' (the pointwise right-hand side at tensor Gauss nodes, projected: exact for "
                        "polynomial nonlinearities, dissipative wherever every sample is)"),
        "filter": {
            "kind": Key("str", "none", lambda v: None if v in ("none", "exponential", "l2") else
                        "allowed: none, exponential, l2",
                        "S-SPH: damp the high-degree coefficients after every step (filtered stochastic Galerkin)"),
            "strength": Key("float", 0.0, lambda v: None if v >= 0 and math.isfinite(v) else
                            "must be a finite number ≥ 0", "λ, per unit time"),
            "order": Key("int", 4, _at_least(1), "s of the exponential filter exp(−λ Δt (|α|/q)^(2s))"),
        },
        "max_degree": FREE,
        "inputs": FREE,
        "fields": FREE,
    },
    "compare": {
        "reference": Key("str", "exact", lambda v: None if v in ("exact", "monte-carlo", "quadrature") else
                         "allowed: exact, monte-carlo, quadrature",
                         "what `ssph compare` and `ssph report` measure every method's error against: 'exact' "
                         "(the operator's exact solution; without one, the Monte Carlo run itself), "
                         "'monte-carlo' (an independent, larger Monte Carlo run of the same discretisation) or "
                         "'quadrature' (a tensor Gauss rule on the germs through the same deterministic solver, "
                         "compare.reference_level: for a few inputs far closer than a sampling run)"),
        "reference_samples": Key("int", 40000, _at_least(2), "samples of a 'monte-carlo' reference"),
        "reference_level": Key("int", 40, _at_least(1), "a 'quadrature' reference's level: level + 1 Gauss "
                               "points a germ, (level + 1)^p runs of the deterministic solver"),
    },
    "parameters": FREE,
    "initial": FREE,
    "boundary": FREE,   # Dirichlet data per field on the walls: expressions of x, y, z, t and inputs (Eq. 26)
    "forcing": FREE,    # a source term per field f(x, t; ξ) (Eq. 1), projected as E[f Φ_l] (Eq. 23's right-hand side)
    "exact": FREE,      # an exact solution per field (e.g. a manufactured one), for validation
}

FIELD_SCHEMA = {
    "mean": Key("expr", 0.0),
    "covariance": Key("str", "squared_exponential"),
    "variance": Key("float", REQUIRED, _positive),
    "length": Key("float", None, _positive, "correlation length ℓ (KL covariances)"),
    "wavenumbers": Key("int", 4, _at_least(0), "covariance = 'fourier': |k_a| ≤ wavenumbers (Eq. 44)"),
    "modes": Key("int", None, _at_least(1)),
    "energy": Key("float", None, _fraction),
}


@dataclass
class Scene:
    """A validated scene: ``data`` holds every key with defaults filled in.

    Parameters
    ----------
    data : dict
        The nested tables of the scene file, checked against :data:`SCHEMA`.
    source : str
        The file it came from (prefixed to error messages).
    """

    data: dict
    source: str

    def get(self, dotted: str):
        """The value of a dotted key.

        Parameters
        ----------
        dotted : str
            E.g. ``"stochastic.order"``.

        Returns
        -------
        object
            The value in ``data``.
        """
        node = self.data
        for part in dotted.split("."):
            node = node[part]
        return node

    @property
    def name(self) -> str:
        """The scene's ``name`` key.

        Returns
        -------
        str
        """
        return self.data["name"]

    @property
    def dim(self) -> int:
        """Spatial dimension, the length of ``domain.lower``.

        Returns
        -------
        int
            1, 2 or 3.
        """
        return len(self.data["domain"]["lower"])

    def with_overrides(self, overrides: dict) -> "Scene":
        """A new validated scene with dotted-key overrides applied.

        Parameters
        ----------
        overrides : dict
            ``{dotted key: value}``, as in :func:`load_scene`.

        Returns
        -------
        Scene
            A copy; this scene is unchanged.

        Raises
        ------
        SceneError
            If an override makes the scene invalid.
        """
        return validate(apply_overrides(copy.deepcopy(self.data), overrides), self.source)


# ----------------------------------------------------------------------- loading
def load_scene(scene: str | Path, overrides: dict | None = None) -> Scene:
    """Load a built-in scene by name, or a TOML file by path, and validate it.

    Parameters
    ----------
    scene : str or Path
        A registered scene name or the path of a TOML scene file.
    overrides : dict, optional
        ``{dotted key: value}`` applied before validation (``{"stochastic.order": 3}``).

    Returns
    -------
    Scene
        The validated scene.

    Raises
    ------
    SceneError
        If the scene is neither a built-in nor a readable TOML file, or fails validation.
    """
    from ..contract.registry import registry
    scenes = registry().entries["scenes"]
    path = Path(str(scene))
    if str(scene) in scenes:
        path = Path(scenes[str(scene)].obj)
    elif not path.is_file():
        near = difflib.get_close_matches(str(scene), scenes, n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        raise SceneError(f"scene {str(scene)!r} is neither a built-in scene{hint} nor a file; "
                         f"built-in scenes: {', '.join(sorted(scenes))}")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SceneError(f"{path}: not a valid TOML file: {exc}") from None
    except RecursionError:
        raise SceneError(f"{path}: not a valid TOML file: arrays or tables nested too deeply") from None
    except OSError as exc:
        raise SceneError(f"{path}: cannot read the scene file: {exc}") from None
    return validate(apply_overrides(data, overrides or {}), str(path))


def parse_value(text: str):
    """Parse a ``--set`` value as a TOML value; fall back to a plain string.

    Parameters
    ----------
    text : str
        The part after ``=``, e.g. ``3``, ``[16, 16]`` or ``auto``.

    Returns
    -------
    object
        The TOML value, or ``text`` itself (also for a value nested too deeply to parse,
        which validation then refuses by its key).
    """
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except (tomllib.TOMLDecodeError, RecursionError):
        return text


def _user_path(text: str) -> Path:
    """``text`` as a path with ``~`` expanded; a SceneError for a home directory that does not exist."""
    try:
        return Path(text).expanduser()
    except RuntimeError as exc:           # "~nosuchuser/..."
        raise SceneError(f"particles.file = {text!r}: {exc}") from None


def apply_overrides(data: dict, overrides: dict) -> dict:
    """Set dotted keys in a nested dict (creating tables as needed).

    Parameters
    ----------
    data : dict
        Raw scene tables; changed in place.
    overrides : dict
        ``{dotted key: value}``.

    Returns
    -------
    dict
        ``data``.

    Raises
    ------
    SceneError
        If a dotted key passes through a value that is not a table.

    Notes
    -----
    A relative ``particles.file`` given here is taken from the current directory (one in the scene file,
    from the file's folder).
    """
    for dotted, value in overrides.items():
        parts = str(dotted).split(".")
        node = data
        for i, part in enumerate(parts[:-1]):
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise SceneError(f"--set {dotted}: {'.'.join(parts[:i + 1])} is not a table")
            node = nxt
        if dotted == "particles.file" and isinstance(value, str) and value and not _user_path(value).is_absolute():
            value = str((Path.cwd() / _user_path(value)).resolve())     # an override: from where it is given
        node[parts[-1]] = value
    return data


# -------------------------------------------------------------------- validation
def _check_type(key: str, spec: Key, value):
    """``value`` checked against ``spec`` (numbers made float); a SceneError naming ``key`` if it fails."""
    kind = spec.kind
    if value is None and spec.default is None:      # an optional key left unset (resolved scenes carry None)
        return None

    def fail(what):
        """Raise the SceneError for ``key``: expected ``what``."""
        raise SceneError(f"{key} = {short(value)}: expected {what}")

    if kind == "str":
        if not isinstance(value, str):
            fail("a string")
    elif kind == "bool":
        if not isinstance(value, bool):
            fail("true or false")
    elif kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            fail("an integer")
    elif kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail("a number")
        value = float(value)
    elif kind == "dt":
        if value == "auto":
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail('a number or "auto"')
        value = float(value)
    elif kind == "substeps":
        if value != "auto" and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            fail('an integer ≥ 1 or "auto"')
    elif kind == "shapes":
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            fail("a list of shape tables ([[domain.shapes]] entries with a 'kind')")
    elif kind == "expr":
        if isinstance(value, bool) or not isinstance(value, (int, float, str)):
            fail("a number or an expression string")
    elif kind in ("floats", "ints", "bools"):
        if not isinstance(value, list) or not value:
            fail("a non-empty list")
        elem = {"floats": (int, float), "ints": int, "bools": bool}[kind]
        for v in value:
            if (kind != "bools" and isinstance(v, bool)) or not isinstance(v, elem):
                fail(f"a list of {kind[:-1]}s")
        if kind == "floats":
            value = [float(v) for v in value]
            if not all(math.isfinite(v) for v in value):
                fail("a list of finite numbers")
    if kind in ("float", "dt") and isinstance(value, float) and not math.isfinite(value):
        fail("a finite number")
    if spec.check is not None and value is not None:
        problem = spec.check(value)
        if problem:
            raise SceneError(f"{key} = {short(value)}: {problem}")
    return value


def _check_weights(sto: dict, random_names: set) -> None:
    """``stochastic.weights``: input or field names, each a positive number (a field: or one per KL mode)."""
    for name, value in sto["weights"].items():
        key = f"stochastic.weights.{name}"
        if name not in random_names:
            raise SceneError(f"{key}: no input or field of that name; known: {', '.join(sorted(random_names)) or 'none'}")
        values = value if isinstance(value, list) and name in sto["fields"] else [value]
        for v in values:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise SceneError(f"{key} = {short(value)}: expected a positive number"
                                 + (" (or a list of one per KL mode)" if name in sto["fields"] else ""))
    if sto["weights"] and sto["index_set"] != "anisotropic":
        raise SceneError(f"stochastic.weights: only used by stochastic.index_set = 'anisotropic' "
                         f"(the scene has {sto['index_set']!r}); remove the weights or set the index set")


def _check_q_norm(sto: dict) -> None:
    """``stochastic.q_norm`` given for an index set that does not read it (it would be ignored silently)."""
    if sto["q_norm"] is not None and sto["index_set"] != "hyperbolic":
        raise SceneError(f"stochastic.q_norm: only used by stochastic.index_set = 'hyperbolic' (the scene has "
                         f"{sto['index_set']!r}); remove stochastic.q_norm or set the index set")


def _validate_table(prefix: str, table: Any, schema: dict) -> dict:
    """``table`` checked against ``schema`` (unknown keys refused), defaults filled in."""
    if not isinstance(table, dict):
        raise SceneError(f"{prefix or 'scene'}: expected a table, got {table!r}")
    out = {}
    for k in table:
        if k not in schema:
            near = difflib.get_close_matches(k, schema, n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            where = f"[{prefix}]" if prefix else "the top level"
            raise SceneError(f"{prefix + '.' if prefix else ''}{k}: unknown key{hint}; "
                             f"allowed in {where}: {', '.join(schema)}")
    for k, spec in schema.items():
        key = f"{prefix}.{k}" if prefix else k
        if spec is FREE:
            value = table.get(k, {})
            if not isinstance(value, dict):
                raise SceneError(f"{key}: expected a table, got {value!r}")
            out[k] = copy.deepcopy(value)
        elif isinstance(spec, dict):
            out[k] = _validate_table(key, table.get(k, {}), spec)
        elif k in table:
            out[k] = _check_type(key, spec, table[k])
        elif spec.default is REQUIRED:
            raise SceneError(f"{key}: required key is missing" + (f" ({spec.doc})" if spec.doc else ""))
        else:
            out[k] = spec.default
    return out


def validate(data: dict, source: str = "<scene>") -> Scene:
    """Check a raw scene dict against the schema and the registered plugins.

    Parameters
    ----------
    data : dict
        The parsed TOML tables.
    source : str
        Where they came from; prefixed to every error message.

    Returns
    -------
    Scene
        With defaults filled in.

    Raises
    ------
    SceneError
        On the first unknown, missing, mistyped or inconsistent key, naming it and what is allowed.
    """
    try:
        return _validated(data, source)
    except OverflowError as exc:            # an integer beyond ~1.8e308 where a float is needed (TOML allows it)
        raise SceneError(f"{source}: a number in the scene is too large for a double-precision float ({exc}); "
                         f"use values below 1.8e308") from None


def _validated(data: dict, source: str) -> Scene:
    """:func:`validate` without the overflow translation."""
    from ..stochastic.basis import make_distribution
    from ..contract.registry import registry
    from ..geometry import geometry as domain_geometry
    try:
        reg = registry()
        if isinstance(data, dict) and isinstance(data.get("operator"), str):
            reg.get("operators", data["operator"], "operator")   # an unknown operator is the first thing to say
        out = _validate_table("", data, SCHEMA)
        dom, part, tim, sto = out["domain"], out["particles"], out["time"], out["stochastic"]
        dim = len(dom["lower"])
        for key in ("upper", "periodic"):
            if len(dom[key]) != dim:
                raise SceneError(f"domain.{key} has {len(dom[key])} entries but domain.lower has {dim}")
        if len(part["n"]) != dim:
            raise SceneError(f"particles.n has {len(part['n'])} entries for a {dim}-D domain")
        if dim > 3:
            raise SceneError(f"domain: {dim}-D domains are not supported (1, 2 or 3)")
        for a, (lo, hi) in enumerate(zip(dom["lower"], dom["upper"])):
            if not hi > lo:
                raise SceneError(f"domain.upper[{a}] = {hi} must exceed domain.lower[{a}] = {lo}")
        _check_spacing(dom, part, dim)
        shaped = domain_geometry(dom, dim) is not None      # every shape table checked here
        if part["file"]:
            from_file = Path(source).is_file()
            base = Path(source).parent if from_file else Path.cwd()
            path = _user_path(part["file"])
            part["file"] = str(path if path.is_absolute() else (base / path).resolve())
            if not Path(part["file"]).is_file():
                where = "the scene file's folder" if from_file else "the current directory"
                raise SceneError(f"particles.file = {part['file']!r}: no such file (a relative path in a scene file "
                                 f"is taken from its folder ({where} here); one given with --set, from the current "
                                 f"directory)")
            shaped = True
        op_cls = reg.get("operators", out["operator"], "operator")
        if dim not in op_cls.dims:
            raise SceneError(f"operator {out['operator']!r} is defined in {op_cls.dims}-D, not {dim}-D")
        reg.get("kernels", part["kernel"], "particles.kernel")
        reg.get("integrators", tim["integrator"], "time.integrator")
        reg.get("bases", sto["basis"], "stochastic.basis")
        if tim["dt"] != "auto" and tim["dt"] > tim["t_end"]:
            raise SceneError(f"time.dt = {tim['dt']} exceeds time.t_end = {tim['t_end']}")
        _check_steps(tim)
        reserved = set(COORDS) | set(DISCRETISATION) | {"t"} | set(FUNCTIONS) | set(CONSTANTS)
        for group in ("inputs", "fields"):
            for name, table in sto[group].items():
                key = f"stochastic.{group}.{name}"
                if not name.isidentifier() or name in reserved:
                    raise SceneError(f"{key}: {name!r} cannot be used as a name (reserved or not an identifier)")
                if not isinstance(table, dict):
                    raise SceneError(f"{key}: expected a table")
                if group == "inputs":
                    make_distribution(key, table)
                else:
                    sto[group][name] = _validate_table(key, table, FIELD_SCHEMA)
                    f = sto[group][name]
                    if f["covariance"] != "fourier" and f["length"] is None:
                        raise SceneError(f"{key}.length: required key is missing (the correlation length ℓ)")
                    if (f["modes"] is None) == (f["energy"] is None):
                        raise SceneError(f"{key}: give exactly one of 'modes' (a count) or 'energy' (a fraction)")
                    if f["modes"] is not None and f["modes"] > math.prod(part["n"]):
                        raise SceneError(f"{key}.modes = {f['modes']} exceeds the particle count {math.prod(part['n'])}")
        clash = set(sto["inputs"]) & set(sto["fields"])
        if clash:
            raise SceneError(f"stochastic: {sorted(clash)} named both as an input and as a field")
        random_names = set(sto["inputs"]) | set(sto["fields"])
        for name, cap in sto["max_degree"].items():
            if name not in random_names:
                raise SceneError(f"stochastic.max_degree.{name}: no input or field of that name; "
                                 f"known: {', '.join(sorted(random_names)) or 'none'}")
            if cap is None:                 # _check_type lets None through for optional keys; a cap is not optional
                raise SceneError(f"stochastic.max_degree.{name}: expected an integer ≥ 0 (the largest degree in "
                                 f"{name}), got nothing; give a degree or remove the key")
            _check_type(f"stochastic.max_degree.{name}", Key("int", check=_at_least(0)), cap)
        _check_weights(sto, random_names)
        _check_q_norm(sto)
        pilot = sto["adaptive"]["pilot"]
        if sto["index_set"] == "adaptive" and sto["adaptive"]["method"] == "prune" and pilot is None:
            if part["file"]:
                raise SceneError("stochastic.adaptive.method = 'prune' needs a pilot lattice, and the particles come "
                                 "from particles.file; use stochastic.adaptive.method = 'enrich'")
            raise SceneError("stochastic.adaptive.method = 'prune' needs stochastic.adaptive.pilot (the coarser "
                             "particles.n its pass of total degree stochastic.order runs at); give one, e.g. a "
                             "quarter of particles.n per axis, or use method 'enrich'")
        if pilot is not None:
            if len(pilot) != dim:
                raise SceneError(f"stochastic.adaptive.pilot has {len(pilot)} entries for a {dim}-D domain")
            if part["file"]:
                raise SceneError("stochastic.adaptive.pilot: the particles come from particles.file, so there is no "
                                 "coarser lattice to choose the set on; remove the pilot")
        for name, value in out["parameters"].items():
            if name not in op_cls.parameters:
                near = difflib.get_close_matches(name, op_cls.parameters, n=1)
                hint = f" (did you mean {near[0]!r}?)" if near else ""
                raise SceneError(f"parameters.{name}: operator {out['operator']!r} has no such parameter{hint}; "
                                 f"its parameters: {', '.join(op_cls.parameters) or 'none'}")
            _check_type(f"parameters.{name}", Key("expr"), value)
        for name, default in op_cls.parameters.items():
            if default is None and name not in out["parameters"] and name not in random_names:
                raise SceneError(f"parameters.{name}: operator {out['operator']!r} needs this parameter")
        for name, value in out["initial"].items():
            if name not in op_cls.fields:
                raise SceneError(f"initial.{name}: operator {out['operator']!r} has no field {name!r}; "
                                 f"its fields: {', '.join(op_cls.fields)}")
            _check_type(f"initial.{name}", Key("expr"), value)
        coords = COORDS[:dim]
        names = coords + DISCRETISATION + tuple(random_names)
        for name, f in sto["fields"].items():
            parse(f["mean"], f"stochastic.fields.{name}.mean", coords)
        for name, value in out["parameters"].items():
            parse(value, f"parameters.{name}", names)
        for name, value in out["initial"].items():
            parse(value, f"initial.{name}", names)
        timed = names + ("t",)
        for table in ("boundary", "forcing", "exact"):
            for name, value in out[table].items():
                if name not in op_cls.fields:
                    raise SceneError(f"{table}.{name}: operator {out['operator']!r} has no field {name!r}; "
                                     f"its fields: {', '.join(op_cls.fields)}")
                _check_type(f"{table}.{name}", Key("expr"), value)
                allowed = timed if table == "forcing" else tuple(n for n in timed if n not in sto["fields"])
                parse(value, f"{table}.{name}", allowed)
        if out["boundary"] and (dom["walls"] != "dirichlet" or (all(dom["periodic"]) and not shaped)):
            raise SceneError("boundary: Dirichlet data needs walls: set domain.walls = 'dirichlet' and at least "
                             "one non-periodic axis in domain.periodic (or domain.shapes)")
        for name in op_cls.fields:
            if name not in out["initial"]:
                raise SceneError(f"initial.{name}: the initial condition of field {name!r} is missing")
        return Scene(out, source)
    except SceneError as exc:
        if source not in str(exc):
            raise SceneError(f"{source}: {exc}") from None
        raise
    except RecursionError:
        raise SceneError(f"{source}: a value is nested too deeply (lists or tables inside each other); "
                         f"give plain numbers, strings and lists") from None


def _check_spacing(dom: dict, part: dict, dim: int) -> None:
    """SceneError unless every particle spacing and the smoothing length are normal, moderate numbers."""
    small, large = spacing_limits(dim)
    spacing = [(hi - lo) / n for lo, hi, n in zip(dom["lower"], dom["upper"], part["n"])]
    for a, dx in enumerate(spacing):
        if not small <= dx <= large:
            raise SceneError(f"domain: the particle spacing along axis {a}, (domain.upper[{a}] − domain.lower[{a}]) "
                             f"/ particles.n[{a}] = ({dom['upper'][a]:g} − {dom['lower'][a]:g}) / {part['n'][a]} = "
                             f"{dx:.3g}, must be between {small:.3g} and {large:.3g} in {dim}-D (the kernels divide "
                             f"by h^{dim + 2}); rescale the domain or change particles.n")
    h = part["h_factor"] * spacing[0]
    if not small <= h <= large:
        raise SceneError(f"particles.h_factor = {part['h_factor']:g}: the smoothing length h = h_factor · dx = "
                         f"{h:.3g} must be between {small:.3g} and {large:.3g} in {dim}-D; choose h_factor near 1-2")


def _check_steps(tim: dict) -> None:
    """SceneError when a fixed step makes more than :data:`MAX_STEPS` integrator steps; more snapshots than
    steps + 1 are lowered to steps + 1 (with a warning), so that the scene records what is stored."""
    if tim["dt"] == "auto":
        return
    steps = time_steps(tim["dt"], tim["t_end"])
    if steps > MAX_STEPS:
        raise SceneError(f"time.dt = {tim['dt']:g}: t_end / dt = {tim['t_end'] / tim['dt']:.3g} steps exceed the "
                         f"limit of {MAX_STEPS:.0e}; raise time.dt (or lower time.t_end)")
    if tim["substeps"] != "auto" and steps * tim["substeps"] > MAX_STEPS:
        raise SceneError(f"time.substeps = {tim['substeps']}: {steps} steps × {tim['substeps']} substeps = "
                         f"{steps * tim['substeps']:.3g} integrator steps exceed the limit of {MAX_STEPS:.0e}; "
                         f"lower time.substeps (or use \"auto\")")
    if tim["snapshots"] > steps + 1:        # a state per step at most: store that many, and say so in the scene
        warnings.warn(f"time.snapshots = {tim['snapshots']} exceeds the {steps} step{'s' * (steps > 1)} "
                      f"(t_end / dt): {steps + 1} snapshots are stored (time.snapshots = {steps + 1} in meta.json)",
                      stacklevel=3)
        tim["snapshots"] = steps + 1


def as_scene(scene) -> Scene:
    """A :class:`Scene` as it is, or a scene name or path loaded with :func:`load_scene`.

    Parameters
    ----------
    scene : Scene or str or Path

    Returns
    -------
    Scene

    Raises
    ------
    SceneError
        For an unknown scene name or a bad scene file.
    """
    return scene if isinstance(scene, Scene) else load_scene(scene)
