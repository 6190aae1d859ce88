import copy
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import ssph_core
from ssph_core import memory
from ssph_core.engine import resources
from ssph_core.errors import SceneError, SSPHError
from ssph_core.contract.registry import registry
from ssph_core.scene.loading import validate

SCENES = {name: tomllib.loads(Path(e.obj).read_text()) for name, e in registry().entries["scenes"].items()
          if not name.startswith("heat")}
JUNK = st.one_of(st.none(), st.booleans(), st.integers(-10**12, 10**12), st.text(max_size=20),
                 st.floats(allow_nan=True, allow_infinity=True), st.lists(st.integers(-5, 5), max_size=4),
                 st.just({}), st.just([]), st.just(float("nan")), st.just(-1), st.just(0), st.just(1e308))
CASES = {"n": 0, "rejected": 0}


def paths(d, prefix=()):
    for k, v in d.items():
        yield prefix + (k,)
        if isinstance(v, dict):
            yield from paths(v, prefix + (k,))


@st.composite
def mutated(draw):
    data = copy.deepcopy(SCENES[draw(st.sampled_from(sorted(SCENES)))])
    for _ in range(draw(st.integers(1, 3))):
        keys = list(paths(data))
        path = draw(st.sampled_from(keys))
        parent = data
        for k in path[:-1]:
            parent = parent[k]
        action = draw(st.sampled_from(["delete", "replace", "rename", "add"]))
        if action == "delete":
            parent.pop(path[-1], None)
        elif action == "replace":
            parent[path[-1]] = draw(JUNK)
        elif action == "rename":
            parent[path[-1] + draw(st.sampled_from(["x", "_", "s"]))] = parent.pop(path[-1])
        else:
            parent[draw(st.text(min_size=1, max_size=8))] = draw(JUNK)
    return data


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=mutated())
def test_mutated_scenes_raise_only_scene_errors(data):
    CASES["n"] += 1
    try:
        validate(data, "<mutated>")
    except SceneError as exc:
        CASES["rejected"] += 1
        assert str(exc).strip() and str(exc) != "<mutated>: "


@settings(max_examples=100, deadline=None)
@given(text=st.text(max_size=200))
def test_junk_text_raises_only_scene_errors(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("junk") / "scene.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(SceneError) as info:
        ssph_core.load_scene(str(path))
    assert str(info.value).strip()


def test_report_how_many_mutations_ran():
    print(f"\nmutated scenes: {CASES['n']} cases, {CASES['rejected']} rejected with a SceneError, "
          f"{CASES['n'] - CASES['rejected']} still valid")


@pytest.mark.parametrize("payload", ["__import__('os').system('echo pwned')", "().__class__", "x.__class__",
                                     "lambda: 1", "[1, 2]", "open('/etc/passwd')", "'a' * 10"])
def test_expressions_cannot_run_code(payload):
    with pytest.raises(SceneError):
        ssph_core.load_scene("advection-gaussian", {"initial.u": payload})


def test_huge_powers_overflow_instead_of_hanging(small):
    scene = small("advection-gaussian", initial__u="9**9**9**9 * x")     # parses; evaluates in floats
    with pytest.raises(SceneError, match="could not be evaluated"):
        ssph_core.solve(scene)


def test_memory_guard_refuses_with_the_estimate_and_the_knob(monkeypatch):
    monkeypatch.setattr(memory, "available_memory", lambda: 2**20)
    scene = ssph_core.load_scene("advection-random-ic")
    with pytest.raises(SSPHError, match=r"needs about .* GiB.*lower stochastic.order"):
        ssph_core.solve(scene)
    with pytest.raises(SSPHError, match=r"--batch"):
        ssph_core.monte_carlo(scene, samples=5000)


def test_same_seed_gives_bit_identical_monte_carlo(small):
    scene = small("advection-random-ic", stochastic__order=1, particles__n=[32], time__dt=1e-2)
    a = ssph_core.monte_carlo(scene, samples=50, seed=3, batch=50)
    b = ssph_core.monte_carlo(scene, samples=50, seed=3, batch=50)
    assert np.array_equal(a.mean, b.mean) and np.array_equal(a.std, b.std)
    assert a.meta["seed"] == 3 and "numpy" in a.meta["versions"] and "platform" in a.meta["versions"]


def test_monte_carlo_on_an_executor_is_bit_identical(small):
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
    scene = small("advection-random-ic", stochastic__order=1, particles__n=[32], time__dt=1e-2)
    one = ssph_core.monte_carlo(scene, samples=90, seed=4, batch=20)
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("fork")) as pool:
        two = ssph_core.monte_carlo(scene, samples=90, seed=4, batch=20, executor=pool)
    with ThreadPoolExecutor(2) as pool:
        threads = ssph_core.monte_carlo(scene, samples=90, seed=4, batch=20, executor=pool)
    for other in (two, threads):
        assert np.array_equal(one.mean, other.mean) and np.array_equal(one.std, other.std)
        assert np.array_equal(one.std_se, other.std_se)


def test_monte_carlo_on_a_local_dask_cluster_is_bit_identical(small):
    distributed = pytest.importorskip("distributed")
    scene = small("advection-random-ic", stochastic__order=1, particles__n=[32], time__dt=1e-2)
    one = ssph_core.monte_carlo(scene, samples=60, seed=2, batch=20)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c, \
            distributed.Client(c) as client:
        on_dask = ssph_core.monte_carlo(scene, samples=60, seed=2, batch=20, executor=client.get_executor())
    assert np.array_equal(one.mean, on_dask.mean) and np.array_equal(one.std, on_dask.std)
