"""Safe arithmetic expressions for scene files.

Scene files are data and are never executed as Python.  Expressions such as
``"alpha * sin(beta * x)"`` are parsed with :mod:`ast` and evaluated by walking
the tree, with a whitelist of operators, functions and constants; anything
else (attributes, subscripts, calls to unknown names, lambdas, ...) is refused
with a :class:`~ssph_core.errors.SceneError`.

Evaluation cannot write into the arrays it is given: every call is checked
against its function's arity (:data:`ARITY`) when the text is parsed, so no
positional ``out`` argument reaches numpy, and a result that could share
memory with an input is copied.  Expressions are bounded in size
(:data:`MAX_LENGTH`, :data:`MAX_NODES`, :data:`MAX_DEPTH`) before anything
walks them recursively, and a result that is not a real number (a negative
number to a fractional power) is refused.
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
#: How many arguments each function takes (exactly; numpy's optional ``out`` positional is never reachable).
ARITY = {name: 1 for name in FUNCTIONS} | {"minimum": 2, "maximum": 2, "heaviside": 2, "where": 3}
_USAGE = {"minimum": "minimum(a, b)", "maximum": "maximum(a, b)", "heaviside": "heaviside(a, value_at_0)",
          "where": "where(condition, a, b)"}
#: The longest expression text accepted (characters).
MAX_LENGTH = 2000
#: The most expression nodes (names, numbers, operations, calls) an expression may have.
MAX_NODES = 1000
#: The deepest nesting of operations and calls an expression may have.
MAX_DEPTH = 100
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
    key : str
        The dotted scene key it came from (for messages; ``""`` if none).
    """

    text: str
    tree: ast.Expression
    names: frozenset
    key: str = ""

    def __call__(self, **values):
        """Evaluate the expression elementwise (numpy broadcasting).

        Parameters
        ----------
        **values : float or numpy.ndarray
            A value for every name in ``names``; extra names are ignored.

        Returns
        -------
        float or numpy.ndarray
            The result; comparisons give 0.0 or 1.0.  It never is, nor shares
            memory with, one of the input arrays, and the inputs are not written.

        Raises
        ------
        SceneError
            If a name is missing, the arithmetic fails or the result is not a real number.
        """
        where = f"{self.key} = {_shown(self.text)!r}" if self.key else f"expression {_shown(self.text)!r}"
        missing = self.names - values.keys()
        if missing:
            raise SceneError(f"{where} uses unknown name(s) {sorted(missing)}")
        try:
            with np.errstate(all="ignore"):
                out = _eval(self.tree.body, values, where)
        except (ArithmeticError, ValueError, TypeError) as exc:
            raise SceneError(f"{where} could not be evaluated: {exc}; change the expression") from None
        if np.iscomplexobj(out):
            raise SceneError(f"{where} is not a real number; change the expression so it is real")
        if isinstance(out, np.ndarray) and any(isinstance(v, np.ndarray) and np.may_share_memory(out, v)
                                               for v in values.values()):
            out = out.copy()        # e.g. "x" itself: the caller may write into the result
        return out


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
        If ``text`` is not a number or string, is not valid syntax, is larger
        than :data:`MAX_LENGTH` characters, :data:`MAX_NODES` nodes or
        :data:`MAX_DEPTH` levels, calls a function with other than its
        :data:`ARITY`, or uses anything not allowed.
    """
    if isinstance(text, bool) or not isinstance(text, (str, int, float)):
        raise SceneError(f"{key}: expected a number or an expression string, got {text!r}")
    src = str(text)
    shown = _shown(src)
    if len(src) > MAX_LENGTH:
        raise SceneError(f"{key} = {shown!r}: the expression is {len(src)} characters long, more than the "
                         f"{MAX_LENGTH} allowed; shorten it")
    try:
        tree = ast.parse(src, mode="eval")
    except SyntaxError as exc:
        raise SceneError(f"{key} = {shown!r}: not a valid expression ({exc.msg})") from None
    except (RecursionError, MemoryError):      # the parser's own limit on nesting
        raise SceneError(f"{key} = {shown!r}: the expression is nested more than {MAX_DEPTH} levels deep; "
                         f"simplify it") from None
    except ValueError as exc:                   # e.g. a null character
        raise SceneError(f"{key} = {shown!r}: not a valid expression ({exc})") from None
    _check_size(tree, key, shown)
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Name):
            names.add(node.id)
        elif isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS or node.keywords:
                raise SceneError(f"{key} = {src!r}: only calls to {', '.join(sorted(FUNCTIONS))} are allowed")
            fn, arity = node.func.id, ARITY[node.func.id]
            if len(node.args) != arity:
                usage = _USAGE.get(fn, f"{fn}(a)")
                raise SceneError(f"{key} = {shown!r}: {fn} takes exactly {arity} argument{'s' * (arity > 1)} "
                                 f"({usage}), got {len(node.args)}; call it as {usage}")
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
    return Expression(src, tree, frozenset(free), key)


def _shown(src: str) -> str:
    """``src``, cut to 80 characters for a one-line message."""
    return src if len(src) <= 80 else src[:77] + "..."


def _check_size(tree, key, shown):
    """Refuse a parse tree with more than MAX_NODES expression nodes or nested deeper than MAX_DEPTH.

    Iterative (an explicit stack), so it runs before anything walks the tree recursively.
    """
    count, stack = 0, [(tree.body, 1)]
    while stack:
        node, depth = stack.pop()
        count += 1
        if count > MAX_NODES:
            raise SceneError(f"{key} = {shown!r}: the expression has more than {MAX_NODES} terms and operations; "
                             f"shorten it")
        if depth > MAX_DEPTH:
            raise SceneError(f"{key} = {shown!r}: the expression is nested more than {MAX_DEPTH} levels deep "
                             f"(each operator of a chain such as a + b + c counts as a level); simplify it")
        stack.extend((child, depth + 1) for child in ast.iter_child_nodes(node) if isinstance(child, ast.expr))


def _eval(node, values, text):
    """Evaluate a checked parse-tree node with ``values`` bound to the free names (``text`` names it in errors)."""
    if isinstance(node, ast.Constant):
        return float(node.value)  # floats overflow instead of building huge integers
    if isinstance(node, ast.Name):
        if node.id in values:
            return values[node.id]
        return CONSTANTS[node.id]
    if isinstance(node, ast.BinOp):
        left, right = _eval(node.left, values, text), _eval(node.right, values, text)
        out = _BINARY[type(node.op)](left, right)
        if isinstance(out, complex):       # a negative float to a fractional power (numpy gives nan)
            raise SceneError(f"{text} is not a real number (({left!r}) ** {right!r} is complex); change the "
                             f"expression so it is real")
        return out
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
