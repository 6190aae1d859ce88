"""Scene expressions cannot write into the engine's arrays, and hostile ones end in a SceneError.

Issue 17: numpy functions take an output array as a positional argument
(``sin(x, x)`` wrote into the particle coordinates), some values raised
tracebacks (a complex power, ``where(x)``, thousands of terms or signs), and
the limits on an expression's size are checked before anything walks it.
"""
import ast

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import ssph_core
from ssph_core.engine.algebra import GalerkinAlgebra
from ssph_core.engine.problem import Problem
from ssph_core.errors import SceneError
from ssph_core.scene import expressions
from ssph_core.scene.expressions import ARITY, FUNCTIONS, MAX_DEPTH, MAX_LENGTH, MAX_NODES, parse

SMALL = {"particles.n": [32], "time.t_end": 0.01, "stochastic.order": 1}


def load(**over):
    """advection-gaussian at 32 particles, t_end 0.01, order 1, with ``over`` (``initial__u=...``)."""
    return ssph_core.load_scene("advection-gaussian", {**SMALL, **{k.replace("__", "."): v for k, v in over.items()}})


# --- 1. no output arguments: every call's arity is checked when the scene is loaded -----------------------

@pytest.mark.parametrize("text, fn, arity", [
    ("sin(x, x)", "sin", 1), ("maximum(x, 0.5, x)", "maximum", 2), ("minimum(x, x, x)", "minimum", 2),
    ("exp(x, x)", "exp", 1), ("heaviside(x, 0.5, x)", "heaviside", 2), ("where(x < 0.5, x, x, x)", "where", 3),
    ("abs(x, x)", "abs", 1), ("maxabs(x, x)", "maxabs", 1), ("sqrt()", "sqrt", 1),
    ("1 + cos(sin(x), x)", "cos", 1),
])
def test_an_output_argument_is_refused_at_load(text, fn, arity):
    with pytest.raises(SceneError, match=rf"initial\.u = .*{fn} takes exactly {arity} argument") as info:
        load(initial__u=text)
    assert "\n" not in str(info.value)


def test_sin_x_x_leaves_the_particles_untouched():
    scene = load()
    problem = Problem(scene)
    before = problem.particles.x.copy()
    coords = problem.operators.coordinates()
    with pytest.raises(SceneError, match=r"initial\.u = 'sin\(x, x\)': sin takes exactly 1 argument"):
        parse("sin(x, x)", "initial.u", ["x"])
    with pytest.raises(SceneError, match=r"parameters\.c = 'maximum\(x, 0\.5, x\)': maximum takes exactly 2"):
        ssph_core.load_scene("advection-gaussian", {**SMALL, "parameters.c": "maximum(x, 0.5, x)"})
    # the valid neighbours evaluate without touching the coordinates they are given
    for text in ("sin(x)", "maximum(x, 0.5)", "where(x < 0.5, x, 1)", "x", "+x", "heaviside(x, x)"):
        parse(text, "initial.u", ["x"])(**coords)
    assert np.array_equal(problem.particles.x, before)


def test_a_result_never_aliases_an_input():
    problem = Problem(load())
    before = problem.particles.x.copy()
    coords = problem.operators.coordinates()
    for text in ("x", "(x)", "where(1 < 2, x, x)"):
        out = parse(text, "initial.u", ["x"])(**coords)
        assert not np.may_share_memory(out, problem.particles.x)
        out[...] = 5.0                                      # a caller writing into the result
    assert np.array_equal(problem.particles.x, before)


def test_a_solve_does_not_move_the_particles():
    scene = load(initial__u="maximum(sin(2*pi*x), 0.5)")
    problem = Problem(scene)
    before = problem.particles.x.copy()
    GalerkinAlgebra(problem, problem.basis()).initial("u")
    assert np.array_equal(problem.particles.x, before)
    a, b = ssph_core.solve(scene), ssph_core.solve(scene)
    assert np.array_equal(a.mean, b.mean)


# --- 2. values that raised tracebacks --------------------------------------------------------------------

def test_a_complex_power_is_not_a_real_number():
    scene = load(initial__u="(-8)**(1/3)")
    with pytest.raises(SceneError, match=r"initial\.u = '\(-8\)\*\*\(1/3\)' is not a real number"):
        ssph_core.solve(scene)
    with pytest.raises(SceneError, match="not a real number"):
        ssph_core.monte_carlo(scene, samples=4, batch=4)
    with pytest.raises(SceneError, match=r"parameters\.c = .* is not a real number"):
        ssph_core.solve(load(parameters__c="(-8)**(1/3)"))


def test_where_with_one_argument():
    with pytest.raises(SceneError, match=r"initial\.u = 'where\(x\)': where takes exactly 3 arguments"):
        load(initial__u="where(x)")


@pytest.mark.parametrize("text, limit", [
    ("+".join(["x"] * 3000), f"{MAX_LENGTH} allowed"),
    ("-" * 5000 + "x", f"{MAX_LENGTH} allowed"),
    ("-" * 1000 + "x", f"more than {MAX_DEPTH} levels"),
    ("+".join(["x"] * 600), f"more than {MAX_DEPTH} levels"),
    ("sin(" * 150 + "x" + ")" * 150, f"more than {MAX_DEPTH} levels"),      # Python allows 200 parentheses
    ("sin(" * 300 + "x" + ")" * 300, "too many nested parentheses"),
    ("+".join(["(x+x+x+x+x+x+x+x+x+x)"] * 60), f"more than {MAX_NODES} terms"),
    ("+".join(["(" + "*".join(["x"] * 20) + ")"] * 40), f"more than {MAX_NODES} terms"),
])
def test_huge_or_deep_expressions_name_the_key_and_the_limit(text, limit):
    with pytest.raises(SceneError, match=rf"initial\.u = .*{limit}") as info:
        load(initial__u=text)
    assert "\n" not in str(info.value) and len(str(info.value)) < 600


def test_the_limits_leave_the_built_in_scenes_alone():
    text = "+".join(["x"] * (MAX_DEPTH - 1))                 # depth MAX_DEPTH: accepted
    assert parse(text, "initial.u", ["x"])(x=np.ones((2, 1)))[0, 0] == MAX_DEPTH - 1


def test_the_parsers_own_recursion_error_becomes_a_scene_error(monkeypatch):
    def deep(*args, **kwargs):
        raise RecursionError("maximum recursion depth exceeded during ast construction")
    monkeypatch.setattr(expressions.ast, "parse", deep)
    with pytest.raises(SceneError, match=rf"initial\.u = .*nested more than {MAX_DEPTH} levels"):
        parse("-x", "initial.u", ["x"])


# --- the grammar, at random ------------------------------------------------------------------------------

NAMES = ["x", "h", "dx", "c", "pi", "e"]
NUMBERS = st.one_of(st.integers(-20, 20).map(str), st.sampled_from(["0", "0.5", "1e308", "1e309", "1e-320", "3"]),
                    st.floats(allow_nan=False, allow_infinity=False).map(repr))
LEAVES = st.one_of(st.sampled_from(NAMES), NUMBERS)


def _grow(inner):
    return st.one_of(
        st.tuples(inner, st.sampled_from(["+", "-", "*", "/", "**", "%"]), inner)
          .map(lambda t: f"({t[0]} {t[1]} {t[2]})"),
        st.tuples(st.sampled_from(["-", "+"]), inner).map("".join),
        st.tuples(inner, st.sampled_from(["<", "<=", ">", ">="]), inner).map(" ".join),
        st.tuples(st.sampled_from(sorted(FUNCTIONS)), st.lists(inner, max_size=4))
          .map(lambda t: f"{t[0]}({', '.join(t[1])})"),
    )


def _deep(kind_n):
    kind, n = kind_n
    return {"minus": "-" * n + "x", "sum": "+".join(["x"] * (n + 1)), "sin": "sin(" * n + "x" + ")" * n,
            "paren": "(" * n + "x" + ")" * n, "power": "**".join(["x"] * (n + 1))}[kind]


EXPRESSIONS = st.one_of(
    st.recursive(LEAVES, _grow, max_leaves=25),
    st.tuples(st.sampled_from(["minus", "sum", "sin", "paren", "power"]), st.integers(0, 3000)).map(_deep),
)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(text=EXPRESSIONS)
def test_random_expressions_raise_only_scene_errors_and_never_write_their_inputs(text):
    rng = np.random.default_rng(0)
    values = {"x": np.linspace(0.0, 1.0, 8)[:, None], "c": rng.normal(0.0, 1.0, (1, 5)), "h": 0.05, "dx": 1 / 32}
    saved = {k: np.copy(v) for k, v in values.items()}
    try:
        expr = parse(text, "initial.u", ["x", "c", "h", "dx"])
        for node in ast.walk(expr.tree):              # what parse accepted keeps to the arities
            if isinstance(node, ast.Call):
                assert len(node.args) == ARITY[node.func.id]
        out = expr(**values)
    except SceneError as exc:
        assert str(exc).startswith("initial.u") and "\n" not in str(exc)
    else:
        assert not np.iscomplexobj(out)
        for k, v in values.items():
            if isinstance(v, np.ndarray):
                assert not np.may_share_memory(out, v)
    for k, v in values.items():
        assert np.array_equal(v, saved[k]), f"{text!r} wrote into {k}"
