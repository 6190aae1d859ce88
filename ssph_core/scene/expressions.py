"""Safe arithmetic expressions for scene files.

Scene files are data and are never executed as Python.  Expressions such as
``"alpha * sin(beta * x)"`` are parsed with :mod:`ast` and evaluated by walking
the tree, with a whitelist of operators, functions and constants; anything
else (attributes, subscripts, calls to unknown names, lambdas, ...) is refused
with a :class:`~ssph_core.errors.SceneError`.
"""
from __future__ import annotations

import ast
import operator
from dataclasses import dataclass

import numpy as np

from ..errors import SceneError

FUNCTIONS = {
    name: getattr(np, name) for name in (
        "sin", "cos", "tan", "exp", "log", "sqrt", "abs", "tanh", "sinh", "cosh",
        "arctan", "arcsin", "arccos", "minimum", "maximum", "where", "sign", "heaviside")
}
FUNCTIONS["maxabs"] = lambda a: np.max(np.abs(a), axis=0, keepdims=True)
"""``maxabs(e)``: the largest |e| over the particles, per sample (the normalisation of paper Eq. 43)."""
CONSTANTS = {"pi": np.pi, "e": np.e}
_BINARY = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
           ast.Div: operator.truediv, ast.Pow: operator.pow, ast.Mod: operator.mod}
_UNARY = {ast.UAdd: operator.pos, ast.USub: operator.neg}
_COMPARE = {ast.Lt: operator.lt, ast.LtE: operator.le, ast.Gt: operator.gt, ast.GtE: operator.ge}


@dataclass(frozen=True)
class Expression:
    """A parsed, whitelisted expression and the free names it uses.

    Parameters
    ----------
    text : str
        The source text.
    tree : ast.Expression
        Its parse tree, checked by :func:`parse`.
    names : frozenset of str
        The free names (not functions or constants) it uses.
    """

    text: str
    tree: ast.Expression
    names: frozenset

    def __call__(self, **values):
        """Evaluate the expression elementwise (numpy broadcasting).

        Parameters
        ----------
        **values : float or numpy.ndarray
            A value for every name in ``names``; extra names are ignored.

        Returns
        -------
        float or numpy.ndarray
            The result; comparisons give 0.0 or 1.0.

        Raises
        ------
        SceneError
            If a name is missing or the arithmetic fails.
        """
        missing = self.names - values.keys()
        if missing:
            raise SceneError(f"expression {self.text!r} uses unknown name(s) {sorted(missing)}")
        try:
            with np.errstate(all="ignore"):
                return _eval(self.tree.body, values, self.text)
        except (ArithmeticError, ValueError, TypeError) as exc:
            raise SceneError(f"expression {self.text!r} could not be evaluated: {exc}") from None


def parse(text, key: str, allowed_names) -> Expression:
    """Parse ``text`` (a string or a number) for scene key ``key``.

    ``allowed_names`` are the free names it may use (coordinates, inputs,
    fields); unknown names, and any syntax outside the whitelist, raise
    SceneError naming the key.

    Parameters
    ----------
    text : str or int or float
        The expression.
    key : str
        The dotted scene key it came from, for messages.
    allowed_names : iterable of str
        Free names it may use besides the functions and constants.

    Returns
    -------
    Expression

    Raises
    ------
    SceneError
        If ``text`` is not a number or string, is not valid syntax, or uses anything not allowed.
    """
    if isinstance(text, bool) or not isinstance(text, (str, int, float)):
        raise SceneError(f"{key}: expected a number or an expression string, got {text!r}")
    src = str(text)
    try:
        tree = ast.parse(src, mode="eval")
    except SyntaxError as exc:
        raise SceneError(f"{key} = {src!r}: not a valid expression ({exc.msg})") from None
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Name):
            names.add(node.id)
        elif isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS or node.keywords:
                raise SceneError(f"{key} = {src!r}: only calls to {', '.join(sorted(FUNCTIONS))} are allowed")
        elif not isinstance(node, (ast.Expression, ast.BinOp, ast.UnaryOp, ast.Constant, ast.Compare,
                                   ast.Load, *(_BINARY), *(_UNARY), *(_COMPARE))):
            raise SceneError(f"{key} = {src!r}: {type(node).__name__} is not allowed in a scene expression")
        if isinstance(node, ast.Constant) and not isinstance(node.value, (int, float)):
            raise SceneError(f"{key} = {src!r}: only numeric constants are allowed")
    free = {n for n in names if n not in FUNCTIONS and n not in CONSTANTS}
    unknown = free - set(allowed_names)
    if unknown:
        raise SceneError(f"{key} = {src!r}: unknown name(s) {sorted(unknown)}; allowed: "
                         f"{', '.join(sorted(set(allowed_names) | CONSTANTS.keys()))}")
    return Expression(src, tree, frozenset(free))


def _eval(node, values, text):
    """Evaluate a checked parse-tree node with ``values`` bound to the free names."""
    if isinstance(node, ast.Constant):
        return float(node.value)  # floats overflow instead of building huge integers
    if isinstance(node, ast.Name):
        if node.id in values:
            return values[node.id]
        return CONSTANTS[node.id]
    if isinstance(node, ast.BinOp):
        return _BINARY[type(node.op)](_eval(node.left, values, text), _eval(node.right, values, text))
    if isinstance(node, ast.UnaryOp):
        return _UNARY[type(node.op)](_eval(node.operand, values, text))
    if isinstance(node, ast.Compare):
        left = _eval(node.left, values, text)
        out = True
        for op, comp in zip(node.ops, node.comparators):
            right = _eval(comp, values, text)
            out = np.logical_and(out, _COMPARE[type(op)](left, right))
            left = right
        return out.astype(float)
    if isinstance(node, ast.Call):
        return FUNCTIONS[node.func.id](*[_eval(a, values, text) for a in node.args])
    raise SceneError(f"expression {text!r}: cannot evaluate {type(node).__name__}")
