"""The operator interface: PDE plugins declare fields and terms, the core computes.

A PDE ``∂u/∂t = Σ terms`` (paper Eq. 1, 13) is declared as a sum of terms, each
a constant times named coefficients times a product of factors; a factor is a
field, a first spatial derivative of one, or its Laplacian.  Declarations read
like the equation::

    u = Field("u")
    c = Param("c")
    rhs = {"u": c * dx(u)}                       # u_t = c u_x      (Eq. 31)
    rhs = {"u": -u * dx(u)}                      # u_t = −u u_x     (Eq. 35)
    rhs = {"u": -u * dx(u) - v * dx(u, 1) + nu * laplacian(u)}   # Eq. 41

A :class:`Param` is bound by the scene to a constant, a random input, an
expression of inputs, a deterministic function of x, or a KL random field; the
core turns it into the right Galerkin coupling (``E[a Φ_i Φ_l]``, or
``E[ξ_m Φ_i Φ_l]`` per KL mode).  A product of two fields becomes the triple
tensor ``E[Φ_i Φ_j Φ_l]``.  Plugins write no loops and no Galerkin algebra.

:meth:`Operator.terms` holds a declaration to the contract before anything is
built: a right-hand-side key that is not a declared field, a term naming an
undeclared field or parameter, a derivative along an axis beyond ``dims``, or
anything that is not an expression is a PluginError naming the plugin, the
operator, the term and the allowed names.  :meth:`Operator.equation` writes the
PDE from the terms (``u_t = c * dx(u)``), as ``ssph list`` prints it.
"""
from __future__ import annotations

import difflib
import math
import numbers
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import ClassVar

from ..errors import PluginError


# ----------------------------------------------------------------------- factors
@dataclass(frozen=True)
class FieldFactor:
    """The field itself.

    Parameters
    ----------
    field : str
        The field's name.
    """
    field: str

    @property
    def fields(self) -> tuple:
        """The fields this factor reads.

        Returns
        -------
        tuple of str
            ``(field,)``.
        """
        return (self.field,)

    def __str__(self):
        return self.field


@dataclass(frozen=True)
class Derivative:
    """``∂(Π fields) / ∂x_axis`` by the SPH gradient (Eq. 14, 47; corrected by Eq. 27–28).

    ``fields`` is one field, or several whose (Galerkin) product is
    differentiated — a conservative flux such as ``∂x(u²)``.

    Parameters
    ----------
    fields : tuple of str
        The field names of the product.
    axis : int
        0 = x, 1 = y, 2 = z.
    """
    fields: tuple
    axis: int = 0

    def __str__(self):
        return f"d{'xyz'[self.axis]}({'*'.join(self.fields)})"


@dataclass(frozen=True)
class Laplacian:
    """``Δ(Π fields)`` by the scene's SPH Laplacian (Brookshaw, or the gradient twice, App. B).

    Parameters
    ----------
    fields : tuple of str
        One field, or the factors of a product (``laplacian(u*u*u)``).
    """
    fields: tuple

    def __str__(self):
        return f"laplacian({'*'.join(self.fields)})"


Factor = FieldFactor | Derivative | Laplacian


# ------------------------------------------------------------------------- terms
class _Expr:
    """Something that expands into a list of :class:`Term` (supports + − ×)."""

    def terms(self) -> list["Term"]:
        """The expansion into additive terms; each subclass defines it.

        Returns
        -------
        list of Term
        """
        raise NotImplementedError

    def __add__(self, other):
        return Sum(self.terms() + _as_expr(other).terms())

    def __radd__(self, other):
        return _as_expr(other) + self

    def __sub__(self, other):
        return self + (-_as_expr(other))

    def __rsub__(self, other):
        return _as_expr(other) + (-self)

    def __neg__(self):
        return Sum([t.scaled(-1.0) for t in self.terms()])

    def __mul__(self, other):
        other = _as_expr(other)
        return Sum([a.times(b) for a in self.terms() for b in other.terms()])

    def __rmul__(self, other):
        return _as_expr(other) * self


@dataclass(frozen=True)
class Term(_Expr):
    """``constant × Π params × Π factors``: one additive term of a right-hand side.

    Parameters
    ----------
    constant : float
        The numeric factor.
    params : tuple of str
        Names of the :class:`Param` coefficients multiplied in.
    factors : tuple of Factor
        Fields, derivatives and Laplacians multiplied in.
    """

    constant: float = 1.0
    params: tuple = ()
    factors: tuple = ()

    def terms(self):
        """A term expands to itself.

        Returns
        -------
        list of Term
            ``[self]``.
        """
        return [self]

    def scaled(self, s: float) -> "Term":
        """This term with its constant multiplied by ``s``.

        Parameters
        ----------
        s : float
            The factor.

        Returns
        -------
        Term
        """
        return Term(self.constant * s, self.params, self.factors)

    def times(self, other: "Term") -> "Term":
        """The product of two terms: constants multiplied, params and factors concatenated.

        Parameters
        ----------
        other : Term
            The right-hand factor.

        Returns
        -------
        Term
        """
        return Term(self.constant * other.constant, self.params + other.params,
                    self.factors + other.factors)

    @property
    def is_diffusion(self) -> bool:
        """``a · Δ(field)``: linear in one field through the Laplacian (the stiff part of the right-hand side).

        Returns
        -------
        bool
            True if the only factor is the Laplacian of a single field.
        """
        return len(self.factors) == 1 and isinstance(self.factors[0], Laplacian) and len(self.factors[0].fields) == 1

    def __str__(self):
        parts = [f"{self.constant:g}"] if self.constant != 1 or not (self.params or self.factors) else []
        return " * ".join(parts + list(self.params) + [str(f) for f in self.factors])


@dataclass(frozen=True)
class Sum(_Expr):
    """A sum of terms, built by ``+``, ``-`` and ``*`` on expressions.

    Parameters
    ----------
    items : list of Term
        The additive terms.
    """
    items: list

    def terms(self):
        """The summands, as a new list.

        Returns
        -------
        list of Term
            A copy of ``items``.
        """
        return list(self.items)


def _as_expr(obj) -> _Expr:
    """``obj`` as an expression (a real number becomes a constant term); TypeError otherwise."""
    if isinstance(obj, _Expr):
        return obj
    if isinstance(obj, numbers.Real):
        return Term(float(obj))
    raise TypeError(f"cannot use {obj!r} ({_kind(obj)}) in a term: only Field, Param, dx, dy, dz, laplacian "
                    f"and real numbers")


def _kind(obj) -> str:
    """``'a str'``, ``'an int'``: the type of ``obj`` for a message."""
    name = type(obj).__name__
    return f"{'an' if name[:1].lower() in 'aeiou' else 'a'} {name}"


class _Named(_Expr):
    """An expression with a name (a field or a parameter); the name must be a str."""

    def __init__(self, name: str):
        if not isinstance(name, str) or not name:
            raise TypeError(f"{type(self).__name__}({name!r}): the name must be a non-empty str, "
                            f"not {_kind(name)}")
        self.name = name

    def __repr__(self):
        return f"{type(self).__name__}({self.name!r})"


class Field(_Named):
    """A field of the PDE (each particle carries its PC coefficients, Eq. 9).

    Parameters
    ----------
    name : str
        One of the operator's ``fields``.
    """

    def terms(self):
        """``[Term(1.0, (), (FieldFactor(name),))]``: the field as one term with a single factor."""
        return [Term(1.0, (), (FieldFactor(self.name),))]


class Param(_Named):
    """A named coefficient, bound by the scene's ``[parameters]`` table.

    Parameters
    ----------
    name : str
        A key of the operator's ``parameters`` (a name used in a term but not declared there is refused
        with a PluginError); the scene binds it, by default to the random input or field of the same name.
    """

    def terms(self):
        """``[Term(1.0, (name,), ())]``: the coefficient alone, as one term without factors."""
        return [Term(1.0, (self.name,), ())]


def _factor_expr(factor) -> _Expr:
    """A single factor as a term."""
    return Term(1.0, (), (factor,))


def _field_product(expr) -> tuple:
    """The field names of a Field or a plain product of Fields (``u``, ``u*u*u``)."""
    terms = _as_expr(expr).terms()
    if len(terms) != 1 or terms[0].params or terms[0].constant != 1.0 or \
            not terms[0].factors or not all(isinstance(f, FieldFactor) for f in terms[0].factors):
        raise TypeError(f"can only differentiate a field or a product of fields, not {expr!r}")
    return tuple(f.field for f in terms[0].factors)


def dx(field, axis: int = 0) -> _Expr:
    """``∂field/∂x_axis`` (axis 0 = x, 1 = y, 2 = z); ``dx(u*u)`` differentiates the product.

    Parameters
    ----------
    field : Field or product of Fields
        What to differentiate.
    axis : int
        The coordinate.

    Returns
    -------
    Term
        One term holding a :class:`Derivative`.

    Raises
    ------
    TypeError
        If ``field`` is not a field or a plain product of fields, or ``axis`` is not 0, 1 or 2.
    """
    if isinstance(axis, bool) or not isinstance(axis, numbers.Integral) or not 0 <= axis <= 2:
        raise TypeError(f"dx(..., axis={axis!r}): the axis must be 0 (x), 1 (y) or 2 (z)")
    return _factor_expr(Derivative(_field_product(field), int(axis)))


def dy(field) -> _Expr:
    """``∂field/∂y``, that is ``dx(field, 1)``.

    Parameters
    ----------
    field : Field or product of Fields
        Differentiated along the second axis.

    Returns
    -------
    Term

    Raises
    ------
    TypeError
        As :func:`dx`.
    """
    return dx(field, 1)


def dz(field) -> _Expr:
    """``∂field/∂z`` (3-D operators); see :func:`dx` and :func:`dy`.

    Parameters
    ----------
    field : Field or product of Fields
        The same argument as for ``dx``.

    Returns
    -------
    Term
        ``dx(field, 2)``.

    Raises
    ------
    TypeError
        For anything else than a field or a product of fields.
    """
    return dx(field, 2)


def laplacian(field) -> _Expr:
    """``Δfield``; ``laplacian(u*u*u)`` applies it to the product.

    Parameters
    ----------
    field : Field or product of Fields
        The argument of Δ.

    Returns
    -------
    Term
        One term holding a :class:`Laplacian`.

    Raises
    ------
    TypeError
        If ``field`` is anything else, e.g. a parameter or a sum.
    """
    return _factor_expr(Laplacian(_field_product(field)))


# ------------------------------------------------------------- the contract's checks
_API = "write it with Field, Param, dx, dy, dz, laplacian and numbers"
_AXES = "xyz"


def _prefix(cls, plugin) -> str:
    """``plugin 'p' operator 'name'`` (the plugin only where known), the start of every refusal."""
    name = getattr(cls, "name", None)
    op = f"operator {name!r}" if isinstance(name, str) else f"operator class {cls.__name__}"
    return f"plugin {plugin!r} {op}" if plugin else op


def _names(names) -> str:
    """``{'a', 'nu'}``: declared names in their order, as a set would print."""
    return "{" + ", ".join(repr(n) for n in names) + "}"


def _near(name, choices) -> str:
    """`` (did you mean 'x'?)`` for a close match, else nothing."""
    near = difflib.get_close_matches(name, [c for c in choices if isinstance(c, str)], n=1)
    return f" (did you mean {near[0]!r}?)" if near else ""


def _text(term: Term) -> str:
    """A term as it reads in an equation, its sign in front (``-u * dx(u)``, ``0.5 * nu * laplacian(u)``)."""
    return f"-{term.scaled(-1.0)}" if term.constant < 0 else str(term)


def _equation_text(field: str, terms) -> str:
    """``u_t = c * dx(u) - u``: one field's line; ``u_t = 0`` without terms."""
    if not terms:
        return f"{field}_t = 0"
    out = _text(terms[0])
    for t in terms[1:]:
        out += f" - {t.scaled(-1.0)}" if t.constant < 0 else f" + {t}"
    return f"{field}_t = {out}"


def _check_declaration(cls, where: str) -> None:
    """The class attributes ``name``, ``fields``, ``parameters``, ``dims``, ``positive``, ``velocity``; PluginError otherwise."""
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name:
        raise PluginError(f"{where}: name = {name!r} must be a non-empty str (the scene's operator = \"...\")")
    fields = cls.fields
    if isinstance(fields, str):
        raise PluginError(f"{where}: fields = {fields!r} is a str; write a tuple, fields = ({fields!r},)")
    if not isinstance(fields, (tuple, list)) or not fields:
        raise PluginError(f"{where}: fields = {fields!r} must be a non-empty tuple of field names (str)")
    for f in fields:
        if not isinstance(f, str) or not f.isidentifier():
            raise PluginError(f"{where}: fields = {tuple(fields)!r}: the field name {f!r} is not "
                              f"{'a str' if not isinstance(f, str) else 'an identifier'}")
    if len(set(fields)) != len(fields):
        raise PluginError(f"{where}: fields = {tuple(fields)!r} names a field twice")
    params = cls.parameters
    if not isinstance(params, Mapping):
        raise PluginError(f"{where}: parameters = {params!r} must be a dict of name to default "
                          f"(None = the scene must bind it)")
    for p in params:
        if not isinstance(p, str) or not p.isidentifier():
            raise PluginError(f"{where}: parameters = {_names(params)}: the parameter name {p!r} is not "
                              f"{'a str' if not isinstance(p, str) else 'an identifier'}")
    dims = cls.dims
    if not isinstance(dims, (tuple, list)) or not dims or \
            not all(isinstance(d, numbers.Integral) and not isinstance(d, bool) and 1 <= d <= 3 for d in dims):
        hint = f"; write dims = ({dims!r},)" if isinstance(dims, numbers.Integral) else ""
        raise PluginError(f"{where}: dims = {dims!r} must be a non-empty tuple of 1, 2 and 3 (the spatial "
                          f"dimensions the PDE is defined in){hint}")
    positive = cls.positive
    if isinstance(positive, str) or not isinstance(positive, (tuple, list)):
        raise PluginError(f"{where}: positive = {positive!r} must be a tuple of parameter names")
    for p in positive:
        if p not in params:
            raise PluginError(f"{where}: positive names {p!r}, which is not declared{_near(p, params)}; "
                              f"parameters = {_names(params)}")
    velocity = cls.velocity
    if isinstance(velocity, str) or not isinstance(velocity, (tuple, list)):
        hint = f"; write velocity = ({velocity!r},)" if isinstance(velocity, str) else ""
        raise PluginError(f"{where}: velocity = {velocity!r} must be a tuple of field or parameter names, one "
                          f"per axis{hint}")
    for v in velocity:
        if isinstance(v, str) and v.startswith("-"):
            v = v[1:]
        if not isinstance(v, str) or (v not in fields and v not in params):
            known = tuple(fields) + tuple(params)
            raise PluginError(f"{where}: velocity names {v!r}, which is neither a declared field nor a "
                              f"parameter{_near(v, known) if isinstance(v, str) else ''}; fields = "
                              f"{tuple(fields)!r}, parameters = {_names(params)}")
    if velocity and len(velocity) < max(dims):
        raise PluginError(f"{where}: velocity = {tuple(velocity)!r} has {len(velocity)} component(s) but the "
                          f"operator runs in up to {max(dims)}-D (dims = {tuple(dims)!r}); give one per axis")


def _check_term(cls, term, field: str, where: str) -> None:
    """One expanded term of ``field``: its shape first, then what it names against the declaration."""
    what = f"rhs()[{field!r}]"
    if not isinstance(term, Term):
        raise PluginError(f"{where}: {what} expands to {term!r} ({_kind(term)}), not a Term; {_API}")
    if isinstance(term.constant, bool) or not isinstance(term.constant, numbers.Real) or \
            not math.isfinite(term.constant):
        raise PluginError(f"{where}: {what} has a term with the constant {term.constant!r}, which is not a "
                          f"finite real number")
    if not isinstance(term.params, tuple) or not all(isinstance(p, str) for p in term.params):
        raise PluginError(f"{where}: {what} has a term with params = {term.params!r}: parameter names must be "
                          f"str; {_API}")
    if not isinstance(term.factors, tuple):
        raise PluginError(f"{where}: {what} has a term with factors = {term.factors!r}, not a tuple; {_API}")
    for factor in term.factors:
        if isinstance(factor, FieldFactor):
            names = (factor.field,)
        elif isinstance(factor, (Derivative, Laplacian)):
            names = factor.fields
            if not isinstance(names, tuple) or not names:
                raise PluginError(f"{where}: {what} has a factor {factor!r} whose fields are not a non-empty "
                                  f"tuple of field names; {_API}")
        else:
            raise PluginError(f"{where}: {what} has a factor {factor!r} ({_kind(factor)}) that is not a field, a "
                              f"derivative or a Laplacian; {_API}")
        for name in names:
            if not isinstance(name, str):
                raise PluginError(f"{where}: {what} has a factor {factor!r} whose field name {name!r} is "
                                  f"{_kind(name)}, not a str")
        if isinstance(factor, Derivative) and (isinstance(factor.axis, bool) or
                                               not isinstance(factor.axis, numbers.Integral)
                                               or not 0 <= factor.axis <= 2):
            raise PluginError(f"{where}: {what} has a derivative {factor!r} along axis {factor.axis!r}; the axis "
                              f"must be 0 (x), 1 (y) or 2 (z)")
    text = _text(term)
    fields, params, dims = tuple(cls.fields), cls.parameters, tuple(cls.dims)
    for p in term.params:
        if p not in params:
            raise PluginError(f"{where}: term {text!r} of field {field!r} uses parameter {p!r}, which is not "
                              f"declared{_near(p, params)}; parameters = {_names(params)}: add it to "
                              f"Operator.parameters")
    for factor in term.factors:
        for name in (factor.field,) if isinstance(factor, FieldFactor) else factor.fields:
            if name not in fields:
                raise PluginError(f"{where}: term {text!r} of field {field!r} uses field {name!r}, which is not "
                                  f"declared{_near(name, fields)}; fields = {fields!r}: add it to Operator.fields")
        if isinstance(factor, Derivative) and factor.axis >= max(dims):
            raise PluginError(f"{where}: term {text!r} of field {field!r} differentiates along "
                              f"{_AXES[factor.axis]} (axis {factor.axis}), but dims = {dims!r}: an operator "
                              f"defined in at most {max(dims)}-D has no {_AXES[factor.axis]} axis")


# ---------------------------------------------------------------------- operator
class Operator(ABC):
    """Base class of a PDE plugin.

    Class attributes
    ----------------
    name : str
        Registry name used by scene files (``operator = "advection"``).
    fields : tuple of str
        The PDE's unknowns, in storage order.
    parameters : dict
        Parameter names and their defaults (``None`` = the scene must bind it).
    dims : tuple of int
        Spatial dimensions the PDE is defined in.
    description : str
        Optional words for ``ssph list``, printed after the equation that :meth:`equation` generates
        from :meth:`rhs` (a hand-written description may add words, it does not replace the equation).
    positive : tuple of str
        Parameters that must stay positive (a viscosity, a diffusivity): the
        core refuses a binding whose Galerkin matrix ``E[a Φ_i Φ_j]`` is not
        positive definite at some particle, or a sample where a ≤ 0.
    velocity : tuple of str
        The transport velocity, one name per axis: a field (Burgers: ``("u",)``,
        ``("u", "v")``) or a parameter, with a leading ``-`` for its negative
        (``u_t = c u_x`` transports with −c: ``("-c",)``).  With
        ``particles.motion = "mean"`` the particles move with its mean (paper
        Alg. 3, lines 13 and 22) and the core adds ``w·∇f`` to every field's
        right-hand side (the ALE form, :mod:`ssph_core.engine.motion`); empty
        (the default): the particles of this PDE cannot move.
    """

    name: ClassVar[str]
    fields: ClassVar[tuple] = ("u",)
    parameters: ClassVar[dict] = {}
    dims: ClassVar[tuple] = (1, 2, 3)
    description: ClassVar[str] = ""
    positive: ClassVar[tuple] = ()
    velocity: ClassVar[tuple] = ()

    @abstractmethod
    def rhs(self) -> dict:
        """``{field: expression}`` with ``∂field/∂t = expression``.

        Returns
        -------
        dict
            Field name to an expression of :class:`Field`, :class:`Param`, :func:`dx`, :func:`laplacian`
            and numbers; a field left out has ``∂field/∂t = 0``.
        """

    exact_points: ClassVar[int | None] = None
    """Gauss nodes per germ for the exact reference's quadrature (None: the core's default)."""
    exact_max_nodes: ClassVar[int | None] = None
    """Refuse an exact reference that would need more quadrature nodes than this."""

    def exact(self, x, t, values: dict, initial: dict):
        """Optional exact solution per sample, for validation.

        ``x`` is (N, d); ``values`` maps parameter and input names to sample
        arrays of shape (1, Q); ``initial`` maps each field to a callable
        ``u0(x=..., y=...)`` taking coordinate arrays broadcastable to (N, Q)
        (bound to the same samples, wrapped into periodic axes).  Return
        ``{field: array (N, Q)}``, or ``None`` when no exact solution is known.

        Parameters
        ----------
        x : numpy.ndarray
            (N, d) particle positions.
        t : float
            The time.
        values : dict
            Parameter and input name to a (1, Q) array of samples.
        initial : dict
            Field name to its initial condition ``u0(x=..., y=...)``.

        Returns
        -------
        dict or None
            ``{field: array (N, Q)}``; the default returns None.
        """
        return None

    def terms(self, plugin: str | None = None) -> dict[str, list[Term]]:
        """The declared terms, expanded, per field, checked against the declaration.

        Refused, each with a :class:`~ssph_core.errors.PluginError` naming the plugin (where
        given), the operator, the field, the term and the allowed names: class attributes of the
        wrong type (``fields``, ``parameters``, ``dims``, ``positive``); :meth:`rhs` raising or
        returning something else than a dict; a key that is not a str or not a declared field; a
        value that is not an expression or a real number; a term using a field or a parameter
        that is not declared, or differentiating along an axis beyond ``dims``.

        Parameters
        ----------
        plugin : str, optional
            The plugin that registered the operator, named in the messages.

        Returns
        -------
        dict of str to list of Term
            Every field of ``fields``, in order, with its non-zero terms.

        Raises
        ------
        PluginError
            For the first mistake in the declaration or in :meth:`rhs`.
        """
        cls = type(self)
        where = _prefix(cls, plugin)
        _check_declaration(cls, where)
        fields = tuple(cls.fields)
        try:
            declared = self.rhs()
        except PluginError:
            raise
        except Exception as exc:
            raise PluginError(f"{where}: rhs() raised {type(exc).__name__}: {exc}") from exc
        if not isinstance(declared, Mapping):
            hint = f"; did you mean {{{fields[0]!r}: ...}}?" if isinstance(declared, (_Expr, numbers.Real)) else ""
            raise PluginError(f"{where}: rhs() must return a dict {{field: expression}}, got "
                              f"{_kind(declared)}{hint}")
        for key in declared:
            if not isinstance(key, str):
                hint = f"; write its name, {{{key.name!r}: ...}}" if isinstance(key, _Named) else ""
                raise PluginError(f"{where}: rhs() has a key {key!r} ({_kind(key)}) that is not a field name "
                                  f"(a str); fields = {fields!r}{hint}")
            if key not in fields:
                raise PluginError(f"{where}: rhs() has a key {key!r} that is not a declared field; "
                                  f"fields = {fields!r}")
        out = {}
        for f in fields:
            expr = declared.get(f, 0.0)
            if not isinstance(expr, _Expr) and (isinstance(expr, bool) or not isinstance(expr, numbers.Real)):
                shown = repr(expr) if len(repr(expr)) <= 60 else repr(expr)[:57] + "..."
                raise PluginError(f"{where}: rhs()[{f!r}] is {_kind(expr)} ({shown}), not a term expression; "
                                  f"{_API}")
            try:
                expanded = _as_expr(expr).terms()
            except Exception as exc:
                raise PluginError(f"{where}: rhs()[{f!r}] does not expand into terms "
                                  f"({type(exc).__name__}: {exc}); {_API}") from exc
            if not isinstance(expanded, list):
                raise PluginError(f"{where}: rhs()[{f!r}] expands to {_kind(expanded)}, not a list of terms; {_API}")
            for term in expanded:
                _check_term(cls, term, f, where)
            out[f] = [t for t in expanded if t.constant != 0.0]
        return out

    @classmethod
    def validate(cls, plugin: str | None = None) -> dict[str, list[Term]]:
        """Make the operator (``cls()``) and check its declaration and terms (see :meth:`terms`).

        Parameters
        ----------
        plugin : str, optional
            The plugin that registered it, named in the messages.

        Returns
        -------
        dict of str to list of Term
            As :meth:`terms`.

        Raises
        ------
        PluginError
            If ``cls()`` fails (e.g. ``rhs`` is not defined) or :meth:`terms` refuses the declaration.
        """
        where = _prefix(cls, plugin)
        try:
            op = cls()
        except Exception as exc:
            hint = "; define rhs() returning {field: expression}" if "rhs" in getattr(cls, "__abstractmethods__", ()) \
                else "; an operator is made without arguments"
            raise PluginError(f"{where}: {cls.__name__}() failed ({type(exc).__name__}: {exc}){hint}") from exc
        return op.terms(plugin)

    @classmethod
    def equation(cls, plugin: str | None = None) -> str:
        """The PDE as the core computes it, generated from :meth:`rhs` (``u_t = c * dx(u)``).

        One ``field_t = ...`` per field, joined by ``"; "``; negative terms are subtracted and a
        field without terms reads ``v_t = 0``.  ``ssph list`` prints it before ``description``.
        ``plugin`` is named in the messages; a declaration :meth:`validate` refuses raises its
        PluginError.  Returns e.g. ``u_t = -u * dx(u) - v * dy(u) + nu * laplacian(u); v_t = ...``.
        """
        return "; ".join(_equation_text(f, ts) for f, ts in cls.validate(plugin).items())
