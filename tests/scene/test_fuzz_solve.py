"""Fuzz: mutated built-in scenes through load_scene and a short solve raise only the package's own errors.

Each case mutates none to three keys of a built-in scene (values of other types, extreme and
non-finite numbers, junk expressions, deleted keys), then runs a small S-SPH or Monte Carlo
solve.  Any exception other than an :class:`~ssph_core.errors.SSPHError` (SceneError,
StabilityError, ...) fails the test.  Resolution keys that were not mutated are made small so
that each case takes a fraction of a second.  ``SSPH_FUZZ_EXAMPLES`` sets the number of cases
(500 by default, a few seconds).
"""
import copy
import os
import tomllib
from pathlib import Path

from hypothesis import HealthCheck, given, settings, strategies as st

import ssph_core
from ssph_core.contract.registry import registry
from ssph_core.errors import SSPHError
from ssph_core.scene.loading import validate
from test_robustness import paths          # every dotted key path of a scene table (tests/scene/)

SCENES = {name: tomllib.loads(Path(e.obj).read_text()) for name, e in registry().entries["scenes"].items()
          if e.origin.startswith("built-in") and not name.endswith("-full")}   # the same cases wherever it runs
NUMBERS = st.one_of(st.integers(-10**9, 10**9), st.floats(allow_nan=True, allow_infinity=True),
                    st.sampled_from([0, -1, 1e-300, 1e300, 2**63 - 1, float("nan"), float("inf")]))
EXPRESSIONS = st.sampled_from(["sin(x, x)", "1/(x-x)", "(-8)**(1/3)", "where(x)", "x" + "+x" * 700,
                               "-" * 300 + "x", "maximum(x, 0.5, x)", "1e309*x", "exp(1000*x)", "x**x",
                               "nosuch(x)", "x.__class__", "alpha * sin(beta * x)", "0.5"])
JUNK = st.one_of(st.none(), st.booleans(), NUMBERS, EXPRESSIONS, st.text(max_size=12),
                 st.lists(NUMBERS, min_size=1, max_size=3), st.just({}), st.just([]))
SMALL = {("particles", "n"): lambda dim: [24] * dim if dim == 1 else [6] * dim,
         ("time", "t_end"): lambda dim: 0.004, ("time", "snapshots"): lambda dim: 2,
         ("stochastic", "order"): lambda dim: 1}
COUNT = {"cases": 0, "refused": 0, "ran": 0, "large": 0}


def _too_large(scene) -> bool:
    """More than 4,096 particles, 4,000 steps or order 4 (the guards allow far more; a test need not run it)."""
    tim, n = scene.data["time"], 1
    for k in scene.data["particles"]["n"]:
        n *= int(k)
    steps = tim["t_end"] / tim["dt"] if isinstance(tim["dt"], (int, float)) else 1
    substeps = tim["substeps"] if isinstance(tim["substeps"], int) else 1
    return n > 4096 or steps * substeps > 4000 or scene.data["stochastic"]["order"] > 4


@st.composite
def mutated_scene(draw):
    name = draw(st.sampled_from(sorted(SCENES)))
    data = copy.deepcopy(SCENES[name])
    touched = set()
    for _ in range(draw(st.sampled_from([0, 1, 1, 1, 2, 3]))):
        path = draw(st.sampled_from(list(paths(data))))
        parent = data
        for k in path[:-1]:
            parent = parent[k]
        if draw(st.integers(0, 4)) and not isinstance(parent.get(path[-1]), dict):      # mostly replace
            parent[path[-1]] = draw(JUNK)
        else:
            parent.pop(path[-1], None)
        touched.add(path)
    dim = len(SCENES[name]["domain"]["lower"])          # of the scene before mutation
    for path, value in SMALL.items():
        if path not in touched and isinstance(data.get(path[0]), dict) and path[1] in data[path[0]]:
            data[path[0]][path[1]] = value(dim)
    return data, draw(st.sampled_from(["s-sph", "mc"]))


@settings(max_examples=int(os.environ.get("SSPH_FUZZ_EXAMPLES", "500")), deadline=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(case=mutated_scene())
def test_mutated_scenes_solve_or_raise_only_the_packages_errors(case):
    data, method = case
    COUNT["cases"] += 1
    try:
        scene = validate(data, "<fuzz>")
        if _too_large(scene):           # valid, but more work than a unit test should do: validated only
            COUNT["large"] += 1
            return
        if method == "s-sph":
            ssph_core.solve(scene)
        else:
            ssph_core.monte_carlo(scene, samples=4, seed=0, batch=2)
        COUNT["ran"] += 1
    except SSPHError as exc:
        COUNT["refused"] += 1
        assert str(exc).strip()


def test_report_the_fuzz_counts():
    print(f"\nfuzzed solves: {COUNT['cases']} cases, {COUNT['refused']} refused with the package's own error, "
          f"{COUNT['ran']} ran, {COUNT['large']} valid but too large to run in a test")
