"""Triple-product kernels generated for one tensor (ssph_core.stochastic.generated) against the generic kernel."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ssph_core.stochastic import generated
from ssph_core.stochastic.basis import PolynomialBasis, askey_germ, make_distribution, multi_indices
from ssph_core.errors import SSPHError
from ssph_core.stochastic.products import TripleProduct


def germ(name, dist="Normal"):
    params = {"mu": 0.0, "sigma": 1.0} if dist == "Normal" else {"lower": -1.0, "upper": 1.0}
    return askey_germ(name, make_distribution(name, {"dist": dist, **params}), params)


@pytest.fixture(scope="module")
def kernel_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("kernels")


@pytest.fixture(scope="module")
def bases():
    """A 2-D Hermite basis of order 3 (P = 10) and a Hermite × Legendre basis of order 2 (P = 6)."""
    return [PolynomialBasis([germ("a"), germ("b")], multi_indices(2, 3)),
            PolynomialBasis([germ("a"), germ("b", "Uniform")], multi_indices(2, 2))]


@pytest.fixture(scope="module")
def pairs(bases, kernel_dir):
    """(generic, generated) triple products per basis, compiled into a temporary kernel directory."""
    mp = pytest.MonkeyPatch()
    mp.setenv("SSPH_KERNEL_DIR", str(kernel_dir))
    out = []
    for b in bases:
        generic = TripleProduct(*b.triple_tensor(), b.size)
        special = TripleProduct(*b.triple_tensor(), b.size)
        assert special.specialise()
        out.append((generic, special))
    mp.undo()
    return out


@settings(max_examples=25, deadline=None)
@given(which=st.integers(0, 1), n=st.sampled_from([1, 5, 63, 64, 65, 200]), seed=st.integers(0, 10_000),
       scale=st.floats(-3, 3), add=st.booleans())
def test_generated_product_and_square_equal_the_generic_kernel(pairs, which, n, seed, scale, add):
    generic, special = pairs[which]
    rng = np.random.default_rng(seed)
    x, y, start = (rng.normal(size=(n, generic.size)) for _ in range(3))
    for second in (y, x):
        ref = scale * generic(x, second) + (start if add else 0.0)
        out = start.copy()
        if second is x:
            special.generated.square(x, scale, out, add)
        else:
            special.generated.product(x, second, scale, out, add)
        assert np.allclose(out, ref, rtol=1e-13, atol=1e-13)


#: (outputs, products per output) whose generic kernels other default tests compile too; each other
#: count is a kernel specialisation of its own (~10 s of compiling), left to the slow run.
SHARED_COUNTS = [(1, 1), (1, 2), (2, 2)]


@settings(max_examples=10, deadline=None)
@given(n=st.sampled_from([7, 130]), counts=st.sampled_from(SHARED_COUNTS), seed=st.integers(0, 1000))
def test_sums_through_generated_kernels_equal_the_generic_sums(pairs, n, counts, seed):
    """Several outputs sharing their left operands; a right operand that is a second view of
    its left one (``U[0]`` taken twice) goes through the symmetric kernel."""
    check_generated_sums(pairs, n, *counts, seed)


@pytest.mark.slow
@settings(max_examples=10, deadline=None)
@given(n=st.sampled_from([7, 130]), fields=st.integers(1, 2), terms=st.integers(1, 3), seed=st.integers(0, 1000))
def test_sums_through_generated_kernels_equal_the_generic_sums_at_any_count(pairs, n, fields, terms, seed):
    """As above, with one or two outputs of one to three products each."""
    check_generated_sums(pairs, n, fields, terms, seed)


def check_generated_sums(pairs, n, fields, terms, seed):
    """The generated kernels' sums of ``fields`` outputs of ``terms`` products equal the generic kernel's."""
    generic, special = pairs[0]
    rng = np.random.default_rng(seed)
    state = rng.normal(size=(terms, n, generic.size))
    xs = [state[q] for q in range(terms)]
    ys = [[state[0] if (f + q) % 2 == 0 else rng.normal(size=(n, generic.size)) for q in range(terms)]
          for f in range(fields)]
    scales = [list(rng.normal(size=terms)) for _ in range(fields)]
    ref = generic.sums(xs, ys, scales, [np.empty((n, generic.size)) for _ in range(fields)])
    calls = {"product": 0, "square": 0}
    kernels = special.generated

    class Spy:                       # count which generated kernel each (output, pair) went through
        def __getattr__(self, name):
            def call(*args):
                calls[name] += 1
                return getattr(kernels, name)(*args)
            return call

    special.generated = Spy()
    try:
        got = special.sums(xs, ys, scales, [np.empty((n, generic.size)) for _ in range(fields)])
    finally:
        special.generated = kernels
    for a, b in zip(got, ref):
        assert np.allclose(a, b, rtol=1e-13, atol=1e-13)
    squares = sum(1 for f in range(fields) for q in range(terms) if q == 0 and (f + q) % 2 == 0)
    assert calls == {"square": squares, "product": fields * terms - squares}


def test_an_output_that_is_also_an_input_takes_the_generic_kernel(pairs):
    """The generated path writes an output before reading later operands; overlapping arrays go generic."""
    generic, special = pairs[0]
    rng = np.random.default_rng(3)
    x1, y1, x2, y2 = (rng.normal(size=(70, generic.size)) for _ in range(4))
    ref = generic.sum([(x1, y1), (x2, y2)], [1.0, -2.0])
    for alias in (y2, x2, y1):
        a = alias.copy()
        ops = [(x1, a if alias is y1 else y1), (a if alias is x2 else x2, a if alias is y2 else y2)]
        assert np.allclose(special.sum(ops, [1.0, -2.0], out=a), ref, rtol=1e-13, atol=1e-13)
    # the plain fast path, a Fortran-ordered operand (taken by the generic kernel) and x ⊛ x through two views
    assert np.allclose(special.sum([(x1, y1), (x2, y2)], [1.0, -2.0]), ref, rtol=1e-13, atol=1e-13)
    assert np.allclose(special.sum([(x1, y1), (np.asfortranarray(x2), y2)], [1.0, -2.0]), ref,
                       rtol=1e-13, atol=1e-13)
    state = np.stack([x1, y1])
    assert np.allclose(special.sum([(state[0], state[0])], [0.5]), 0.5 * generic(x1, x1), rtol=1e-13, atol=1e-13)


def test_generated_source_is_cached_under_the_kernel_directory(pairs, kernel_dir):
    _, special = pairs[0]
    x = np.ones((3, special.size))
    special.generated.product(x, x, 1.0, np.empty_like(x), False)      # numba compiles on first call
    files = list(kernel_dir.glob("ssph_triple_*.py"))
    assert len(files) == 2
    texts = {f.read_text() for f in files}
    assert generated.source(special.i, special.j, special.k, special.v, special.size) in texts
    assert any(kernel_dir.glob("__pycache__/*.nbi")), "numba wrote no on-disk cache index"


def test_square_merges_the_symmetric_terms(bases):
    b = bases[0]
    i, j, k, v = b.triple_tensor()
    full = sum(len(row) for row in generated._terms(i, j, k, v, b.size, symmetric=False))
    half = sum(len(row) for row in generated._terms(i, j, k, v, b.size, symmetric=True))
    assert half < 0.7 * full


def test_unwritable_kernel_directory_compiles_in_memory(tmp_path, monkeypatch):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    monkeypatch.setenv("SSPH_KERNEL_DIR", str(blocker / "kernels"))
    tp = TripleProduct(np.array([0, 1, 1]), np.array([1, 0, 1]), np.array([1, 1, 0]), np.array([1.0, 1.0, 0.5]), 2)
    assert tp.specialise()
    x, y = np.arange(6.0).reshape(3, 2), np.ones((3, 2))
    ref = TripleProduct(tp.i, tp.j, tp.k, tp.v, 2)(x, y)
    assert np.allclose(tp.generated.product(x, y, 1.0, np.empty((3, 2)), False), ref)


def test_large_bases_keep_the_generic_kernel():
    size = generated.MAX_SIZE + 1
    tp = TripleProduct(np.array([0]), np.array([0]), np.array([0]), np.array([1.0]), size)
    assert not tp.specialise() and tp.generated is None


def test_policy_follows_the_environment_and_refuses_unknown_values(monkeypatch, small):
    from ssph_core.engine.algebra import GalerkinAlgebra
    from ssph_core.engine.problem import Problem
    from ssph_core.scene.loading import as_scene as _scene
    scene = small("burgers1d-random-ic")        # a reduced scene: little product work
    problem = Problem(_scene(scene))
    algebra = GalerkinAlgebra(problem, problem.basis(2))
    monkeypatch.setenv("SSPH_GENERATED_KERNELS", "auto")
    assert not algebra.generated_products() and algebra.triple.generated is None
    monkeypatch.setenv("SSPH_GENERATED_KERNELS", "0")
    assert not algebra.generated_products()
    monkeypatch.setenv("SSPH_GENERATED_KERNELS", "1")
    assert algebra.generated_products()
    many = Problem(_scene(small("burgers1d-random-ic", particles__n=[4096])))
    assert not GalerkinAlgebra(many, many.basis(2)).generated_products()     # the parallel kernel's regime
    monkeypatch.setenv("SSPH_GENERATED_KERNELS", "auto")
    auto = Problem(_scene(small("burgers1d-random-ic", particles__n=[512], time__dt="auto", time__t_end=5.0)))
    assert not GalerkinAlgebra(auto, auto.basis(5)).generated_products()     # step count unknown yet
    monkeypatch.setenv("SSPH_GENERATED_KERNELS", "sometimes")
    with pytest.raises(SSPHError, match="SSPH_GENERATED_KERNELS"):
        algebra.generated_products()


def test_a_solve_with_generated_kernels_equals_the_generic_one(monkeypatch, small, tmp_path):
    """Order 3 Burgers through the shocks: the same statistics to rounding, and the metadata says so."""
    from ssph_core.methods.solvers import solve
    scene = small("burgers1d-random-ic")
    monkeypatch.setenv("SSPH_KERNEL_DIR", str(tmp_path))
    monkeypatch.setenv("SSPH_GENERATED_KERNELS", "0")
    plain = solve(scene, order=3)
    monkeypatch.setenv("SSPH_GENERATED_KERNELS", "1")
    special = solve(scene, order=3)
    assert "generated_products" in special.meta["problem"]["built"] and "generated_products" not in plain.meta["problem"]["built"]
    scale = np.abs(plain.std).max()
    assert np.abs(special.mean - plain.mean).max() <= 1e-12 * np.abs(plain.mean).max()
    assert np.abs(special.std - plain.std).max() <= 1e-10 * scale
