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
"""
from __future__ import annotations

import numbers
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar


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
    raise TypeError(f"cannot use {obj!r} in a term")


class _Named(_Expr):
    """An expression with a name (a field or a parameter)."""

    def __init__(self, name: str):
        self.name = name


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
        A key of the operator's ``parameters`` (or a random input or field of the scene).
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
        If ``field`` is not a field or a plain product of fields.
    """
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
        One line for ``ssph list``.
    positive : tuple of str
        Parameters that must stay positive (a viscosity, a diffusivity): the
        core refuses a binding whose Galerkin matrix ``E[a Φ_i Φ_j]`` is not
        positive definite at some particle, or a sample where a ≤ 0.
    """

    name: ClassVar[str]
    fields: ClassVar[tuple] = ("u",)
    parameters: ClassVar[dict] = {}
    dims: ClassVar[tuple] = (1, 2, 3)
    description: ClassVar[str] = ""
    positive: ClassVar[tuple] = ()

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

    def terms(self) -> dict[str, list[Term]]:
        """The declared terms, expanded, per field (validated against ``fields``).

        Returns
        -------
        dict of str to list of Term
            Every field of ``fields``, in order, with its non-zero terms.

        Raises
        ------
        TypeError
            If a right-hand side of :meth:`rhs` is neither an expression nor a number.
        """
        out = {}
        declared = self.rhs()
        for f in self.fields:
            expr = declared.get(f, 0.0)
            out[f] = [t for t in _as_expr(expr).terms() if t.constant != 0.0]
        return out
