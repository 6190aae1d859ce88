"""Planted bugs in the Fisher–KPP operator, and which checks of ``ssph_core.testing`` catch each.

Each bug is a subclass of :class:`~ssph_fisher.FisherKPP` whose ``rhs`` is the
wrong PDE in one way a plugin author could plausibly write it.  None has a
closed form, so ``check_exact`` cannot judge any of them; the table shows
which of the remaining checks catch them::

    python docs/examples/ssph-fisher/planted_bugs.py        # prints the markdown table

(needs ``ssph_core.testing``, i.e. the ``test`` extra: hypothesis).
"""
from __future__ import annotations

import time

from ssph_core import Field, hookimpl, laplacian, load_scene, Param
from ssph_core.contract.registry import activate
from ssph_core.errors import SSPHError

from . import FisherKPP, SCENE
from .reference import make_solver

u, r, D = Field("u"), Param("r"), Param("D")


class WrongSign(FisherKPP):
    """The reaction's sign flipped: ``u_t = D u_xx − r u (1 − u)``."""
    name = "fisher-bug-wrong-sign"
    label = "wrong sign of the reaction: −r u (1 − u)"

    def rhs(self):
        return {"u": D * laplacian(u) - r * u + r * u * u}


class DoubleDiffusivity(FisherKPP):
    """``2D`` for ``D``: ``u_t = 2D u_xx + r u (1 − u)``."""
    name = "fisher-bug-2d"
    label = "2D instead of D"

    def rhs(self):
        return {"u": 2 * D * laplacian(u) + r * u - r * u * u}


class MeanRate(FisherKPP):
    """The mean rate 1.0 in place of the random ``Param("r")``: no randomness reaches the solution."""
    name = "fisher-bug-mean-rate"
    label = "the mean of r (1.0) instead of random r"

    def rhs(self):
        return {"u": D * laplacian(u) + 1.0 * u - 1.0 * u * u}


class MissingQuadratic(FisherKPP):
    """The ``− r u²`` term forgotten: exponential growth ``u_t = D u_xx + r u``."""
    name = "fisher-bug-missing-u2"
    label = "missing −r u² term"

    def rhs(self):
        return {"u": D * laplacian(u) + r * u}


class CubicForQuadratic(FisherKPP):
    """``u³`` for ``u²``: ``u_t = D u_xx + r u (1 − u²)`` (a different reaction)."""
    name = "fisher-bug-u3"
    label = "u³ instead of u²"

    def rhs(self):
        return {"u": D * laplacian(u) + r * u - r * u * u * u}


class SquaredRate(FisherKPP):
    """``r²`` for ``r``: the right mean nearly (E[r²] = 1.083), twice the spread."""
    name = "fisher-bug-r-squared"
    label = "r² instead of r"

    def rhs(self):
        return {"u": D * laplacian(u) + r * r * u - r * r * u * u}


class ConstantForField(FisherKPP):
    """A wrong factor: the initial mean 0.5 in place of the field in ``r u · u`` (linearised reaction)."""
    name = "fisher-bug-constant-for-field"
    label = "a constant (0.5) instead of the field u in r u·u"

    def rhs(self):
        return {"u": D * laplacian(u) + r * u - 0.5 * r * u}


BUGS = (WrongSign, DoubleDiffusivity, MeanRate, MissingQuadratic, CubicForQuadratic, SquaredRate,
        ConstantForField)
"""The planted bugs, in the table's order."""

ORDERS = (1, 2, 3)
"""The PC orders check_against_reference runs."""
MEAN_TOL = 1e-3
"""Relative L2 error of the mean allowed at every order (the correct operator: 1.4e-4 at 64 particles)."""
STD_TOL = {1: 1e-2, 2: 2e-3, 3: 2e-3}
"""Relative L2 error of the std allowed per order (the correct operator: 4.2e-3, 2.5e-4, 2.4e-4)."""


class BugPlugin:
    """An inline plugin registering the planted bugs (``activate(ssph_fisher, BugPlugin)``)."""

    @staticmethod
    @hookimpl
    def ssph_operators():
        """The planted bugs' operator classes."""
        return list(BUGS)


def checks():
    """The checks of the table, by column name: each ``check(scene, reference)`` raises AssertionError when it catches.

    Returns
    -------
    dict
        Column name to a callable.
    """
    from ssph_core import testing
    return {
        "check_against_reference": lambda scene, ref: testing.check_against_reference(
            scene, None, orders=ORDERS, mean_tol=MEAN_TOL, std_tol=STD_TOL, reference=ref),
        "check_galerkin_projection": lambda scene, ref: testing.check_galerkin_projection(scene),
        "check_deterministic_reduction": lambda scene, ref: testing.check_deterministic_reduction(scene),
        "check_linear_fields": lambda scene, ref: testing.check_linear_fields(scene),
        "check_particle_order": lambda scene, ref: testing.check_particle_order(scene),
    }


def table(bugs=BUGS, include_correct: bool = True) -> list[dict]:
    """Run every check of :func:`checks` on each bug (and the correct operator): one row per operator.

    Parameters
    ----------
    bugs : sequence of FisherKPP subclasses
        The operators to judge.
    include_correct : bool
        Start with a row for the correct :class:`~ssph_fisher.FisherKPP`.

    Returns
    -------
    list of dict
        ``{"operator", "bug", "results": {check: "caught" | "passed" | "raised <SSPHError subclass>"},
        "errors": {order: {...}} | None, "seconds"}`` per row; ``errors`` are check_against_reference's
        (also where it catches).
    """
    import ssph_fisher
    from ssph_core import testing
    rows = []
    operators = ([FisherKPP] if include_correct else []) + list(bugs)
    with activate(ssph_fisher, BugPlugin):
        reference = testing.reference_statistics(load_scene(str(SCENE)), make_solver(), vectorized=True)
        for op in operators:
            scene = load_scene(str(SCENE), {"operator": op.name})
            start = time.perf_counter()
            results, errs = {}, None
            for name, check in checks().items():
                try:
                    value = check(scene, reference)
                    results[name] = "passed"
                    if name == "check_against_reference":
                        errs = value
                except AssertionError as exc:
                    results[name] = "caught"
                    if name == "check_against_reference":
                        errs = exc.errors           # the errors by order, also where it fails
                except SSPHError as exc:           # e.g. a run that blows up: shown, not counted as caught
                    results[name] = f"raised {type(exc).__name__}"
            rows.append({"operator": op.name, "bug": getattr(op, "label", "none (the correct operator)"),
                         "results": results, "errors": errs, "seconds": time.perf_counter() - start})
    return rows


def markdown(rows) -> str:
    """The rows of :func:`table` as a markdown table (bug × check, and the reference errors at the highest order).

    Parameters
    ----------
    rows : list of dict
        From :func:`table`.

    Returns
    -------
    str
    """
    names = list(rows[0]["results"])
    top = max(ORDERS)
    head = ["bug", *names, f"reference error at order {top} (mean / std)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        e = row["errors"][top] if row["errors"] else None
        err = f"{e['mean']:.2g} / {e['std']:.2g}" if e else "—"
        lines.append("| " + " | ".join([f"{row['bug']} (`{row['operator']}`)",
                                        *[row["results"][n] for n in names], err]) + " |")
    return "\n".join(lines)


def main() -> None:
    """Print the planted-bug table (markdown)."""
    print(markdown(table()))
