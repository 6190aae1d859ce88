"""Memory and work guards (issue 17, item 6): every estimate is made before the allocation it guards,
and the refusal names the estimate, the limit and the knob, through the API and the CLI."""
import itertools
import random
import time

import numpy as np
import pytest

import ssph_core
from ssph_core.cli.commands import main
from ssph_core import memory
from ssph_core.engine import resources
from ssph_core.errors import SSPHError
from ssph_core.particles import sph
from ssph_core.stochastic import basis as basis_module
from ssph_core.stochastic.basis import (PolynomialBasis, askey_germ, basis_size, check_grid, make_distribution,
                                        multi_indices, rule_points, standard_normal_germ)


def boom(*args, **kwargs):
    raise AssertionError("allocated before the guard ran")


def test_basis_size_counts_the_multi_indices_without_building_them():
    rng = random.Random(3)
    for _ in range(200):
        p, q = rng.randint(0, 5), rng.randint(0, 7)
        caps = None if rng.random() < 0.3 else [rng.randint(0, 9) for _ in range(p)]
        assert basis_size(p, q, caps) == len(multi_indices(p, q, caps))
    assert basis_size(2, 60) == 1891 and basis_size(81, 3) == 95284
    t0 = time.perf_counter()
    assert basis_size(1, 2**63 - 1) == 2**63 and basis_size(3, 10**12, [1, 2, 10**12]) > 0
    assert time.perf_counter() - t0 < 20.0        # no enumeration: generous for a shared CI machine


def test_rule_points_are_the_points_tensor_rule_uses():
    germs = [standard_normal_germ(f"g{d}") for d in range(3)]
    b = PolynomialBasis(germs, multi_indices(3, 4))
    for dims, extra, budget in [([0], 8, 100_000), ([0, 1, 2], 8, 1000), ([0, 2], 32, 50), ([1], 0, 1)]:
        nodes, weights = b.tensor_rule(dims, extra, budget)
        points = rule_points([b.degree[d] for d in dims], extra, budget)
        assert nodes.shape[0] == np.prod(points) == weights.size


def test_tensor_grids_refuse_before_building_past_the_limit(monkeypatch):
    with pytest.raises(SSPHError, match=r"2\^81 = 2.42e\+24 nodes"):
        check_grid([2] * 81)
    b = PolynomialBasis([standard_normal_germ(f"g{d}") for d in range(81)], multi_indices(81, 1))
    monkeypatch.setattr(basis_module, "tensor_grid", boom)
    with pytest.raises(SSPHError, match="limit of 1e\\+08"):
        b.tensor_rule(range(81), extra=0)


def test_triple_nonzeros_is_exact_for_small_bases_and_close_for_larger():
    params = {"Normal": {"mu": 0.0, "sigma": 1.0}, "Uniform": {"lower": 0.0, "upper": 2.0},
              "Beta": {"alpha": 2.0, "beta": 3.0}}
    germs = [askey_germ(k, make_distribution(k, {"dist": k, **v}), v) for k, v in params.items()]
    for q in (1, 2, 3):
        b = PolynomialBasis(germs, multi_indices(3, q))
        assert b.triple_nonzeros(samples=b.size ** 2) == b.triple_tensor()[0].size
    b = PolynomialBasis(germs, multi_indices(3, 5))
    assert b.triple_nonzeros() == pytest.approx(b.triple_tensor()[0].size, rel=0.05)


def test_a_billion_particles_are_refused_before_the_lattice(monkeypatch, capsys):
    monkeypatch.setattr(sph, "lattice", boom)
    scene = ssph_core.load_scene("advection-gaussian", {"particles.n": [1_000_000_000]})
    with pytest.raises(SSPHError, match=r"1,000,000,000 particles.*GiB, more than the limit.*lower particles.n"):
        ssph_core.solve(scene)
    with pytest.raises(SSPHError, match="lower particles.n"):
        ssph_core.monte_carlo(scene, samples=10)
    assert main(["run", "advection-gaussian", "--quiet", "--set", "particles.n=[1000000000]"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ssph: error: the lattice of 'advection-gaussian'") and err.count("\n") == 1


def test_order_60_is_refused_by_the_triple_tensor_estimate(monkeypatch):
    monkeypatch.setattr(PolynomialBasis, "triple_tensor", boom)
    # Hermite germs: their triple tensor at P = 1,891 has ~6e9 non-zeros (the scene's Legendre germs ~3e8, which fit)
    scene = ssph_core.load_scene("burgers1d-random-ic", {"stochastic.order": 60, "stochastic.basis": "askey"})
    t0 = time.perf_counter()
    with pytest.raises(SSPHError, match=r"triple tensor .* P = 1,891 .*non-zeros.*GiB, more than the limit"):
        ssph_core.solve(scene)
    assert time.perf_counter() - t0 < 60          # refused from the estimate, long before any build


@pytest.mark.parametrize("order", [2**63 - 1, 1001, -1])
def test_an_order_out_of_range_is_refused_through_the_api(monkeypatch, order):
    monkeypatch.setattr("ssph_core.engine.problem.multi_indices", boom)
    scene = ssph_core.load_scene("advection-gaussian")
    with pytest.raises(SSPHError, match=f"order = {order}: the total degree must be in 0 … 1000"):
        ssph_core.solve(scene, order=order)
    with pytest.raises(SSPHError, match="must be in 0 … 1000"):
        ssph_core.collocation(scene, order=order)


def test_81_germs_are_refused_before_the_projection_of_the_initial_condition(monkeypatch):
    monkeypatch.setattr(PolynomialBasis, "tensor_rule", boom)
    scene = ssph_core.load_scene("burgers2d-fourier-ic-full", {"particles.n": [10, 10], "stochastic.order": 1})
    with pytest.raises(SSPHError, match=r"projecting initial.u over 81 germs .* 2\^81 = 2.42e\+24 nodes"):
        ssph_core.solve(scene)
    monkeypatch.setattr("ssph_core.methods.solvers.tensor_grid", boom)
    with pytest.raises(SSPHError, match=r"collocation .* 2\^81 = 2.42e\+24 nodes over 81 germs"):
        ssph_core.collocation(scene)


def test_the_memory_message_has_the_estimate_the_limit_and_the_knob(monkeypatch):
    monkeypatch.setattr(memory, "available_memory", lambda: 10 * 2**30)
    with pytest.raises(SSPHError) as info:
        resources.check_memory(9 * 2**30, "this run", "the knob")
    assert str(info.value) == ("this run needs about 9.00 GiB, more than the limit of 8.00 GiB (80% of the "
                               "10.00 GiB available); lower the knob")
    resources.check_memory(8 * 2**30, "this run", "the knob")
    with pytest.raises(SSPHError, match=r"needs about 1e\+66 GiB"):
        resources.check_memory(2**30 * 10**66, "this run", "the knob")


def test_the_work_guard_refuses_with_the_estimate_and_the_limit(monkeypatch):
    monkeypatch.setenv("SSPH_MAX_WORK", "1e4")
    scene = ssph_core.load_scene("advection-gaussian", {"particles.n": [32], "stochastic.order": 2})
    with pytest.raises(SSPHError, match=r"multiply-adds, more than the limit of 1e\+04 .*SSPH_MAX_WORK"):
        ssph_core.solve(scene)
    monkeypatch.setenv("SSPH_MAX_WORK", "none")
    with pytest.raises(SSPHError, match="SSPH_MAX_WORK = 'none'"):
        resources.work_limit()
    monkeypatch.delenv("SSPH_MAX_WORK")
    assert resources.work_limit() == resources.MAX_WORK


@pytest.mark.parametrize("value, refused", [("0", True), ("-2", True), ("two", True), ("1", False),
                                            ("", False), (" 4 ", False)])
def test_numba_num_threads_is_checked(value, refused):
    if refused:
        with pytest.raises(SSPHError, match=f"NUMBA_NUM_THREADS = '{value}'"):
            resources.check_environment({"NUMBA_NUM_THREADS": value})
    else:
        resources.check_environment({"NUMBA_NUM_THREADS": value})
    resources.check_environment({})


def test_valid_scenes_pass_the_guards_unchanged(small):
    for name in ("advection-gaussian", "burgers1d-random-ic", "advection-random-field"):
        scene = small(name)
        sol = ssph_core.solve(scene)
        assert np.all(np.isfinite(sol.mean))


def test_lattice_estimate_bounds_the_real_pairs():
    from ssph_core.particles.kernels import CUBIC_SPLINE
    for n, h in itertools.product(([64], [16, 16], [6, 6, 6]), (1.2, 1.6)):
        dim = len(n)
        p = sph.lattice(n, [0.0] * dim, [1.0] * dim, [True] * dim, h)
        pairs = sph.pairs_for(p, CUBIC_SPLINE)
        assert pairs.i.size <= p.n * resources.lattice_neighbours(n, [0.0] * dim, [1.0] * dim, h, 2.0)
