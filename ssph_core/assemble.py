"""Turn a problem's declared terms into one right-hand side ``R(t, U)``.

For each field f: ``R_f = Σ_terms constant · (coefficients applied to
Π factors)`` (the Galerkin form is Eq. 23; Alg. 3 lines 9–10).  Factors are
fields, or SPH derivatives of fields applied as one sparse product to all
columns.  Only the derivative matrices the terms use are built, and each
distinct derivative is applied once per evaluation.
"""
from __future__ import annotations

import numpy as np

from .problem import Problem
from .terms import FieldFactor


def build_rhs(problem: Problem, algebra):
    """Return ``rhs(t, U)`` for a state ``U`` of shape (fields, particles, columns)."""
    index = {f: k for k, f in enumerate(problem.fields)}
    plan = []
    for f in problem.fields:
        terms = []
        for term in problem.terms[f]:
            mats = []
            for factor in term.factors:
                mat = None if isinstance(factor, FieldFactor) else problem.derivative_matrix(factor)
                mats.append((factor, index[factor.field], mat))
            terms.append((term.constant, term.params, mats))
        plan.append(terms)
    one = algebra.one() if any(not mats for terms in plan for _, _, mats in terms) else None

    def rhs(t, U):
        out = np.zeros_like(U)
        cache = {}
        for k, terms in enumerate(plan):
            for constant, params, mats in terms:
                value = None
                for factor, fi, mat in mats:
                    if factor not in cache:
                        cache[factor] = U[fi] if mat is None else mat @ U[fi]
                    value = cache[factor] if value is None else algebra.product(value, cache[factor])
                if value is None:
                    value = one
                for p in params:
                    value = algebra.coefficient(p, value)
                out[k] += constant * value
        return out

    return rhs
