"""The plan of a right-hand side: a scene's declared terms as typed records, each optimisation a named step.

For each field f, ``R_f = Σ_terms constant · (coefficients applied to Π
factors)`` (the Galerkin form is Eq. 23; Alg. 3 lines 9–10).  :func:`plan_rhs`
turns the declared :class:`~ssph_core.contract.terms.Term` objects into an
:class:`RhsPlan` that :mod:`.rhs` executes.  The planner's steps, in order:

1. :func:`split_lead` — the plain fields in front of a term (``u`` in ``u ∂x u``).
2. :func:`fold_constant_coefficients` — constant coefficients become the term's scalar.
3. :func:`prescales` and :func:`plan_operand` — each remaining factor becomes an
   :class:`Operand` (a field, or an SPH derivative, pre-scaled by the scalar where the
   term is ``c · D u``; a gradient-twice Laplacian as its two steps, :class:`TwoStepLaplacian`).
4. :func:`as_product_pair` and :func:`group_bilinear` — product terms become Galerkin
   products, those sharing a left operand summed on the right first
   (``−u ∂x u − ½ν u Δ(u²)`` is one product), as a :class:`ProductGroup`;
   everything else is a :class:`GeneralTerm`.
5. :func:`joint_fields` — fields whose product groups share their left operands
   (``u``, ``v`` in ``−u ∂x f − v ∂y f``) take one kernel pass together.
6. :func:`shared_operands` — operands used by several terms are computed once per call.
7. :func:`single_term_path` — when every field is one ``D u`` or ``a · D u``, a
   :class:`SingleTerm` per field that the executor evaluates with one kernel call.
8. :func:`derivative_products` — product calls whose right operands are all plain
   derivatives of one field (``u ∂x u + v ∂y u``): the algebra may compute the
   derivatives inside the product's pass (:meth:`~.algebra.Algebra.derivative_product_sums`).

A new kind of term is a new record here and its case in the executor.  The
executor's own run-time steps (writing into the output, reusing products of
fields) are listed in :mod:`.rhs`.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Mapping, Sequence

from ..contract.terms import FieldFactor, Laplacian, Term
from ..particles.spmm import SparseOperator
from ..particles.walls import WallOperator
from ..stochastic.products import FieldCoupling, RandomCoupling
from .coefficients import ConstantCoefficient
from .problem import Problem

PARTS = ("all", "diffusion", "rest")


@dataclass(frozen=True, eq=False)
class TwoStepLaplacian:
    """A gradient-twice Laplacian applied as ``Σ_a outer_a (∂_a f)``, the ``∂_a f`` shared with other terms.

    Attributes
    ----------
    parts : tuple of (Derivative, SparseOperator or WallOperator, SparseOperator)
        Per axis: the first derivative's factor (its sharing key), its operator (a
        WallOperator where there are walls), the outer operator.
    """

    parts: tuple


@dataclass(frozen=True, eq=False)
class Operand:
    """One factor's array in a call: a field or product of fields, or an SPH derivative of one.

    Attributes
    ----------
    key : object
        Identity for sharing within one call: the factor, ``(factor, scale)`` when
        its operator is pre-scaled, or None for a product of leading fields.
    fields : tuple of int
        Indices of the fields whose (Galerkin) product the factor acts on.
    operator : None, SparseOperator, WallOperator or TwoStepLaplacian
        None for a plain field product.
    """

    key: object
    fields: tuple
    operator: object = None


@dataclass(frozen=True)
class ProductGroup:
    """``left ⊛ Σ_q c_q right_q``: the product terms of a field that share one left operand.

    Attributes
    ----------
    left : Operand
    rights : tuple of (float, Operand)
        Each right operand with its term's scalar.
    """

    left: Operand
    rights: tuple


@dataclass(frozen=True)
class GeneralTerm:
    """``scalar · coefficients(lead ⊛ factors…)``: a term that is not a single Galerkin product.

    Attributes
    ----------
    scalar : float
        1.0 where the scalar is folded into the first coefficient or the operator.
    coefficients : tuple of callable
        Random, field or spatial coefficients, applied in order (``X ↦ a X``).
    lead : tuple of int
        Leading plain fields, multiplied first.
    factors : tuple of Operand
        The remaining factors, multiplied left to right (no factor: the constant 1).
    term : Term
        The declared term it came from (for inspecting a plan; the executor does not read it).
    """

    scalar: float
    coefficients: tuple
    lead: tuple
    factors: tuple
    term: Term | None = None

    @property
    def writes_into_output(self) -> bool:
        """``D u`` or ``a · D u`` with a random or field coupling: may be written straight into the output."""
        c = self.coefficients
        return (not self.lead and len(self.factors) == 1 and self.scalar == 1.0 and len(c) <= 1
                and (not c or isinstance(c[0], (FieldCoupling, RandomCoupling))))


@dataclass(frozen=True)
class FieldPlan:
    """What one field's right-hand side adds up: product groups, general terms, forcing."""

    field: str
    index: int
    products: tuple
    terms: tuple
    forced: bool


@dataclass(frozen=True)
class SingleTerm:
    """A field whose right-hand side is one ``D u`` or ``a · D u``, evaluated by one kernel call.

    ``field`` is the differentiated field's index, ``operator`` its SPH
    derivative and ``coupling`` the coefficient's Galerkin coupling (a
    RandomCoupling or FieldCoupling; None for a plain ``D u``).
    """

    field: int
    operator: SparseOperator
    coupling: object = None


@dataclass(frozen=True)
class RhsPlan:
    """The typed plan of one right-hand side (see the module docstring).

    Attributes
    ----------
    fields : tuple of FieldPlan
        In the problem's field order.
    joint : tuple of int
        Fields whose product groups take one kernel pass together (empty: none).
    shared : frozenset
        Operand keys computed once per call.
    needs_one : bool
        Whether some term has no factor (the constant 1 is needed).
    single : tuple of SingleTerm or None
        The one-kernel path, where every field qualifies.
    fused : frozenset
        The product calls whose right operands are all plain derivatives (:func:`derivative_products`):
        ``"joint"`` for the joint fields' call, a field's index for its own.
    """

    fields: tuple
    joint: tuple
    shared: frozenset
    needs_one: bool
    single: tuple | None
    fused: frozenset = frozenset()


# ----------------------------------------------------------------------------- steps
def split_lead(term: Term, index: Mapping[str, int]) -> tuple[list, list]:
    """Step 1: the indices of the plain fields a term starts with, and its remaining factors."""
    factors = list(term.factors)
    lead = []
    while factors and isinstance(factors[0], FieldFactor):
        lead.append(index[factors.pop(0).field])
    return lead, factors


def fold_constant_coefficients(problem: Problem, algebra, term: Term) -> tuple[list, float]:
    """Step 2: where every coefficient of a term is constant, multiply them into its scalar.

    Their checks (e.g. positivity) still run through ``algebra.coefficient_fn``.

    Returns
    -------
    params : list of str
        The coefficients left to apply (empty once folded).
    scalar : float
    """
    params, constant = list(term.params), term.constant
    if all(isinstance(problem.coefficients[p], ConstantCoefficient) for p in params):
        for p in params:
            algebra.coefficient_fn(p)
            constant *= problem.coefficients[p].value
        params = []
    return params, constant


def prescales(params: Sequence[str], lead: Sequence[int], factors: Sequence) -> bool:
    """Step 3a: whether a term is ``c · D u`` with a constant c, whose operator then carries c (no extra pass)."""
    return not params and not lead and len(factors) == 1 and not isinstance(factors[0], FieldFactor)


def plan_operand(problem: Problem, factor, index: Mapping[str, int], scale: float, uses: Counter,
                 key=None) -> Operand:
    """Step 3: a factor as an :class:`Operand`, its operator pre-scaled by ``scale``; counts its uses."""
    ops = problem.operators
    parts = ops.laplacian_parts(factor, scale) if isinstance(factor, Laplacian) else None
    if isinstance(factor, FieldFactor):
        operator = None
    elif parts is not None:         # gradient twice, through the first derivatives
        operator = TwoStepLaplacian(tuple((d, ops.fast_operator(d), outer) for d, outer in parts))
        for d, _ in parts:
            uses[d] += 1
    else:
        operator = ops.fast_operator(factor, scale)
    operand = Operand(factor if key is None else key, tuple(index[name] for name in factor.fields), operator)
    uses[operand.key] += 1
    return operand


def as_product_pair(lead: Sequence[int], factors: Sequence[Operand]):
    """Step 4a: a product term as (left, right) operands of one Galerkin product, or None.

    ``u·v`` → (u, v); ``u·u·u`` → (u·u, u); ``u·D w`` → (u, D w); ``u·u·D w``
    → (u·u, D w); ``D a · D b`` → (D a, D b).  The left operand of a longer
    product is its (cached) Galerkin product prefix, evaluated in the same
    left-to-right order as a :class:`GeneralTerm`.
    """
    if not factors and len(lead) >= 2:
        return Operand(None, tuple(lead[:-1])), Operand(None, (lead[-1],))
    if len(factors) == 1 and lead:
        return Operand(None, tuple(lead)), factors[0]
    if len(factors) == 2 and not lead:
        return factors[0], factors[1]
    return None


def _same_operand(a: Operand, b: Operand) -> bool:
    return a.key == b.key and a.fields == b.fields and a.operator is b.operator


def group_bilinear(groups: list, left: Operand, scalar: float, right: Operand) -> None:
    """Step 4b: add ``scalar · left ⊛ right`` to the group of its left operand (bilinearity), or a new one."""
    for group_left, rights in groups:
        if _same_operand(group_left, left):
            rights.append((scalar, right))
            return
    groups.append((left, [(scalar, right)]))


def joint_fields(fields: Sequence[FieldPlan]) -> tuple:
    """Step 5: the fields whose product groups share the same left operands (at least two), or ()."""
    lefts = [[g.left for g in fp.products] for fp in fields]
    joint = [k for k, left in enumerate(lefts) if left]
    if len(joint) < 2 or any(len(lefts[k]) != len(lefts[joint[0]]) or
                             not all(map(_same_operand, lefts[k], lefts[joint[0]])) for k in joint):
        return ()
    return tuple(joint)


def shared_operands(uses: Counter) -> frozenset:
    """Step 6: operand keys used more than once in a call."""
    return frozenset(key for key, n in uses.items() if n > 1)


def single_term_path(fields: Sequence[FieldPlan], shared: frozenset) -> tuple | None:
    """Step 7: per field, a :class:`SingleTerm` when every field's right-hand side is one term
    ``D u`` or ``a · D u`` (a random or field coefficient, a plain derivative of one field,
    no walls, forcing or shared factors) — e.g. linear advection; else None.
    """
    out = []
    for fp in fields:
        if fp.products or fp.forced or len(fp.terms) != 1:
            return None
        term = fp.terms[0]
        if term.lead or len(term.factors) != 1 or term.scalar != 1.0 or len(term.coefficients) > 1:
            return None
        operand = term.factors[0]
        if len(operand.fields) != 1 or not isinstance(operand.operator, SparseOperator) or operand.key in shared:
            return None
        coupling = term.coefficients[0] if term.coefficients else None
        if coupling is not None and not isinstance(coupling, (RandomCoupling, FieldCoupling)):
            return None
        out.append(SingleTerm(operand.fields[0], operand.operator, coupling))
    return tuple(out)


def _plain_derivative(operand: Operand, shared: frozenset) -> bool:
    """A right operand that is one sparse (or wall) operator applied to one field, used only here."""
    return (len(operand.fields) == 1 and isinstance(operand.operator, (SparseOperator, WallOperator))
            and operand.key not in shared)


def derivative_products(fields: Sequence[FieldPlan], joint: tuple, shared: frozenset) -> frozenset:
    """Step 8: the product calls (``"joint"``, or a field's index) whose every group has one right operand,
    a plain derivative (:func:`_plain_derivative`)."""
    def fusable(products):
        return bool(products) and all(len(g.rights) == 1 and _plain_derivative(g.rights[0][1], shared)
                                      for g in products)
    calls = set()
    if joint and all(fusable(fields[k].products) for k in joint):
        calls.add("joint")
    for fp in fields:
        if fp.index not in joint and fusable(fp.products):
            calls.add(fp.index)
    return frozenset(calls)


# ---------------------------------------------------------------------------- planner
def plan_rhs(problem: Problem, algebra, part: str = "all", terms: Mapping[str, Sequence[Term]] | None = None
             ) -> RhsPlan:
    """Plan the right-hand side of ``terms`` (default: the problem's), or of one part of them.

    Parameters
    ----------
    problem : Problem
    algebra : Algebra
        Supplies the coefficients' couplings (and runs their checks).
    part : {"all", "diffusion", "rest"}
        All terms (and the forcing); only the diffusion terms ``a·Δu``
        (:attr:`~ssph_core.contract.terms.Term.is_diffusion`); or the rest and
        the forcing — the two halves of a split step.
    terms : mapping, optional
        ``{field: [Term, ...]}``: a subset of the declared terms to plan (e.g. one
        term, to measure it); fields left out have none.  Terms the operator does
        not declare are not supported (their coefficients and the triple tensor
        are built from the declared ones).

    Returns
    -------
    RhsPlan

    Raises
    ------
    ValueError
        For an unknown ``part``.
    """
    if part not in PARTS:
        raise ValueError(f"part = {part!r}: allowed: {', '.join(PARTS)}")
    terms = problem.terms if terms is None else terms
    index = {f: k for k, f in enumerate(problem.fields)}
    uses: Counter = Counter()
    fields = []
    for k, f in enumerate(problem.fields):
        groups, general = [], []
        for term in terms.get(f, ()):
            if part != "all" and term.is_diffusion != (part == "diffusion"):
                continue
            lead, factors = split_lead(term, index)
            params, scalar = fold_constant_coefficients(problem, algebra, term)
            prescale = prescales(params, lead, factors)
            operands = [plan_operand(problem, factor, index, scalar if prescale else 1.0, uses,
                                     key=(factor, scalar) if prescale else None) for factor in factors]
            if prescale:
                scalar = 1.0
            pair = None if params else as_product_pair(lead, operands)
            if pair is not None:
                group_bilinear(groups, pair[0], scalar, pair[1])
                continue
            coefficients = tuple(algebra.coefficient_fn(p, scalar if n == 0 else 1.0) for n, p in enumerate(params))
            general.append(GeneralTerm(1.0 if params else scalar, coefficients, tuple(lead), tuple(operands), term))
        forced = f in problem.forcing_exprs and part != "diffusion"
        fields.append(FieldPlan(f, k, tuple(ProductGroup(left, tuple(rights)) for left, rights in groups),
                                tuple(general), forced))
    shared = shared_operands(uses)
    joint = joint_fields(fields)
    return RhsPlan(tuple(fields), joint, shared,
                   any(not t.lead and not t.factors for fp in fields for t in fp.terms),
                   single_term_path(fields, shared), derivative_products(fields, joint, shared))

