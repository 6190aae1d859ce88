"""The diffusion check: no declared diffusion term ``a · Δu`` may have a negative diffusivity.

Before time stepping, every declared diffusion term ``a · Δf`` in the
equation of f, of any operator, is checked (:meth:`DiffusionCheck.check_diffusion`,
which both algebras inherit): its diffusivity — the term's constant times its
parameters — must not be negative, i.e. ``E[a Φ_i Φ_j]`` positive semidefinite
at every particle (Galerkin), ``a ≥ 0`` in every sample (Monte Carlo,
collocation); ``a = 0`` (no diffusion) is allowed.  A negative diffusivity is
anti-diffusion, whose short waves grow at any step.  The messages name the
parameter, the cause (a law whose range or Gauss nodes reach below 0, a
negative constant, the term's declared sign) and the remedy.
"""
from __future__ import annotations

import numpy as np

from ..errors import SceneError
from .coefficients import ConstantCoefficient, FieldCoefficient, RandomCoefficient, input_law
from .problem import Problem


#: A computed lowest value above ``−DIFFUSION_TOLERANCE × max |a|`` counts as ≥ 0 (round-off of E[a Φ_i Φ_j]).
DIFFUSION_TOLERANCE = 1e-12

#: Why a negative diffusivity is refused, in every message of :meth:`Algebra.check_diffusion`.
ANTI_DIFFUSION = "anti-diffusion, a backward heat equation: its short waves grow without bound at any time step"


class DiffusionCheck:
    """The check of every declared diffusion term's diffusivity (see :meth:`Algebra.check_diffusion`).

    The algebra supplies :meth:`Algebra.lowest`, :meth:`Algebra.coefficient_bound` and
    ``_witness(name, value, where)``: where its view of ``a`` takes the value ``value``.
    """

    problem: Problem

    def check_diffusion(self) -> None:
        """Refuse a diffusion term whose diffusivity can be negative (see :meth:`Algebra.check_diffusion`)."""
        if getattr(self, "_diffusion_checked", False):
            return
        for f, terms in self.problem.terms.items():
            for term in terms:
                if term.is_diffusion and term.factors[0].fields == (f,):     # a·Δf in f's own equation
                    self._check_term(f, term)
        self._diffusion_checked = True

    def _nonnegative(self, name: str, sign: float) -> tuple[bool, float, str]:
        """Whether ``sign · a ≥ 0`` (to round-off), with the lowest value and where."""
        low, where = self.lowest(name, sign)
        ok = low >= 0 or low >= -DIFFUSION_TOLERANCE * self.coefficient_bound(name)
        return ok, low, where

    def _check_term(self, f: str, term) -> None:
        """Check one diffusion term of field ``f`` (see :meth:`check_diffusion`)."""
        p = self.problem
        scale, varying = float(term.constant), []
        for name in term.params:
            c = p.coefficients[name]
            if isinstance(c, ConstantCoefficient):
                scale *= c.value
            else:
                varying.append(name)
        if scale == 0.0:
            return                                    # no diffusion
        sign = 1.0 if scale > 0 else -1.0
        if not varying:
            if scale < 0:
                raise SceneError(self._negative_constant(f, term, scale))
            return
        if len(varying) == 1:
            name = varying[0]
            ok, low, where = self._nonnegative(name, sign)
            if ok:
                return
            if sign < 0 and self._nonnegative(name, 1.0)[0]:       # a ≥ 0: the term's sign makes it negative
                raise SceneError(self._sign_message(f, term, [name]))
            raise SceneError(self._can_be_negative(term, name, sign * low, where))
        # several random factors: each must keep one sign, and the product of the signs be that of the term
        negative = []
        for name in varying:
            ok, low, where = self._nonnegative(name, 1.0)
            if ok:
                continue
            if not self._nonnegative(name, -1.0)[0]:
                raise SceneError(self._can_be_negative(term, name, low, where))
            negative.append((name, low, where))
        if sign * (-1.0) ** len(negative) < 0:
            if negative:
                raise SceneError(self._can_be_negative(term, *negative[0]))
            raise SceneError(self._sign_message(f, term, varying))

    def _factor_text(self, term) -> str:
        """The diffusivity of a term as a product, e.g. ``-0.5 × nu``."""
        parts = ([f"{term.constant:g}"] if term.constant != 1.0 else []) + list(term.params)
        return " × ".join(parts)

    def _negative_constant(self, f: str, term, scale: float) -> str:
        """The message for a constant negative diffusivity."""
        p = self.problem
        negative = [n for n in term.params if p.coefficients[n].value < 0]
        if term.constant < 0:                          # the declared sign (the parameters' signs cancel)
            return self._sign_message(f, term, [])
        name = negative[0]
        return (f"parameters.{name} = {p.coefficients[name].value:g}: the term '{term}' of field '{f}' has the "
                f"negative diffusivity {scale:.3g} ({ANTI_DIFFUSION}); give {name} a value ≥ 0 (0: no diffusion)")

    def _sign_message(self, f: str, term, nonnegative: list) -> str:
        """The message for a term that is anti-diffusion by its declared sign (or a constant parameter's).

        ``nonnegative`` lists its random parameters, all ≥ 0 here.
        """
        p = self.problem
        constants = [n for n in term.params if isinstance(p.coefficients[n], ConstantCoefficient)]
        because = " and ".join(f"{self._binding(n)} is ≥ 0" for n in nonnegative)
        negative = [n for n in constants if p.coefficients[n].value < 0]
        if negative and term.constant > 0:
            c = negative[0]
            return (f"parameters.{c} = {p.coefficients[c].value:g}: the term '{term}' of field '{f}' is "
                    f"anti-diffusion: its diffusivity {self._factor_text(term)} is negative ({c} < 0"
                    f"{f', while {because}' if because else ''}; {ANTI_DIFFUSION}); give {c} a value ≥ 0")
        value = ""
        if not nonnegative:
            value = f" = {term.constant * float(np.prod([p.coefficients[n].value for n in constants])):.3g}"
        names = " and ".join(nonnegative)
        return (f"operator {p.operator.name!r}: the term '{term}' of field '{f}' is anti-diffusion: its diffusivity "
                f"{self._factor_text(term)}{value} is negative{f', as {because}' if because else ''} "
                f"({ANTI_DIFFUSION}); fix the sign of the term in the operator's rhs() (diffusion is "
                f"+a · laplacian(u) with a ≥ 0)" + (f", or bind {names} ≤ 0 if the operator means it so"
                                                   if len(nonnegative) == 1 else ""))

    def _binding(self, name: str) -> str:
        """What the scene binds parameter ``name`` to, in a few words: ``nu ~ Uniform(0.005, 0.015)``."""
        p = self.problem
        c, text = p.coefficients[name], p.param_exprs[name].text.strip()
        if isinstance(c, RandomCoefficient) and text in p.input_names:
            return f"{name} ~ {input_law(p, text)['text']}"
        if isinstance(c, FieldCoefficient):
            return f"{name} (the random field stochastic.fields.{c.name})"
        return f"{name} = {text!r}"

    def _can_be_negative(self, term, name: str, value: float, where: str) -> str:
        """The message for parameter ``name`` that changes sign (or has the wrong one): the cause and the remedy.

        ``value`` is where ``a`` makes the diffusivity negative (its lowest value, or its highest
        where the rest of the term is negative).
        """
        p = self.problem
        c, text = p.coefficients[name], p.param_exprs[name].text.strip()
        witness = self._witness(name, value, where)
        rest = self._factor_text(term)
        sign = f" (the diffusivity is {rest}, negative where {name} > 0)" if value > 0 else ""
        galerkin, verb = hasattr(self, "basis"), "can be"
        if isinstance(c, RandomCoefficient) and text in p.input_names:
            law = input_law(p, text)
            if value < 0 and law["upper"] is not None and law["upper"] <= 0:
                verb = "is"
            if not law["known"]:
                head = f"its law is {law['text']}, and {witness}"
                advice = f"give it a positive law in stochastic.inputs.{text} (e.g. LogNormal)"
            elif law["lower"] is None:
                head = f"its law {law['text']} has unbounded support, and {witness}"
                advice = (f"give it a positive law in stochastic.inputs.{text} (e.g. LogNormal), or a law whose "
                          f"Gauss nodes stay above 0 (a larger mean, a smaller spread or a lower stochastic.order)"
                          if galerkin else
                          f"give it a positive law in stochastic.inputs.{text} (e.g. LogNormal, or TruncNormal "
                          f"with lower ≥ 0)")
            else:
                upper = "∞)" if law["upper"] is None else f"{law['upper']:g}]"
                head = f"its law {law['text']} has the range [{law['lower']:g}, {upper} ({witness})"
                advice = (f"give it a positive law in stochastic.inputs.{text} (e.g. LogNormal, or Uniform with "
                          f"lower > 0)")
        elif isinstance(c, FieldCoefficient):
            head = f"it is the Gaussian random field stochastic.fields.{c.name} (unbounded support), and {witness}"
            advice = (f"lower the field's variance (stochastic.fields.{c.name}.variance)"
                      + (", use a lower stochastic.order," if galerkin else "")
                      + f" or use a positive (e.g. lognormal) model of {name}")
        elif isinstance(c, RandomCoefficient):
            head = f"parameters.{name} = {text!r} of random inputs: {witness}"
            advice = f"change parameters.{name} so that it is ≥ 0 for every value of its inputs"
        else:
            head = f"parameters.{name} = {text!r}: {witness}"
            advice = f"change parameters.{name} so that it is ≥ 0 everywhere (0: no diffusion)"
        return f"parameters.{name}: the diffusivity of term '{term}' {verb} negative{sign}: {head}; {advice}"
