"""``ssph bench``'s accounting: counted multiply-adds and bytes of a right-hand side, and its bound."""
import numpy as np
import pytest

from ssph_core.cli import bench
from ssph_core.particles.spmm import SparseOperator
import scipy.sparse as sp


def test_the_counter_counts_each_kernel_call_once_and_restores_the_methods():
    mat = sp.random(50, 50, density=0.1, random_state=0, format="csr")
    op = SparseOperator(mat)
    x = np.random.default_rng(0).random((50, 7))
    original = SparseOperator.apply
    with bench.KernelCounter() as counter:
        op @ x
        op.apply(x)
        op.apply_right(x, np.eye(7))
    assert SparseOperator.apply is original
    kinds = [c[0] for c in counter.calls]
    assert kinds == ["sparse operator", "sparse operator", "sparse operator × coupling"]
    assert counter.calls[0][1] == mat.nnz * 7
    assert counter.calls[0][2] == mat.nnz * 12 + 2 * x.nbytes


def test_rhs_bound_on_a_small_2d_scene():
    r = bench.rhs_bound(n=16, order=2, repeat=2, gemm=2e10, bandwidth=2e10)
    assert r["particles"] == 256 and r["P"] == 21
    assert r["calls"]["triple product"] >= 1 and r["calls"]["sparse operator"] >= 2
    assert r["multiply_adds"] > 0 and r["bytes"] > 0
    assert max(r["bytes"], r["multiply_adds"]) / 2e10 * (1 - 1e-9) <= r["bound_s"] <= \
        (r["bytes"] + r["multiply_adds"]) / 2e10 * (1 + 1e-9)
    assert r["seconds"] > 0 and r["state_bytes"] == 2 * 256 * 21 * 8


def test_copy_bandwidth_is_a_rate():
    assert bench.copy_bandwidth(size_mib=8, repeat=1) > 1e8


def test_the_kernel_form_ceiling_is_measured_on_one_thread():
    loop, gemm = bench.update_ceiling(repeat=1)
    assert loop > 1e8 and gemm > 1e8
    o, x, y = bench._rows()
    x[:], y[:] = 2.0, 3.0
    bench.update_loop(o, x, y, 4)                          # v = 1e-12 · r for r = 0 … 3
    assert np.allclose(o, 6e-12 * (0 + 1 + 2 + 3)) and o.ctypes.data % 32 == 0


@pytest.mark.slow      # compiles the bench-only two-output product kernels: ~20 s on a clean machine
def test_product_rates_time_the_2d_burgers_call_beside_the_single_product(monkeypatch):
    """The 2-D shape also times the call a 2-D Burgers right-hand side makes, counted at 4 x nnz x N."""
    monkeypatch.setattr(bench, "CASES", [("1-D", 2, 2, 40), ("2-D", 5, 1, 70)])
    rows = bench.product_rates(repeat=1)
    assert "generic_two_outputs" not in rows[0]
    two = rows[1]["generic_two_outputs"]
    assert two["fma_per_s"] == pytest.approx(4 * rows[1]["nnz"] * 70 / two["seconds"])
    assert rows[1]["generic"]["seconds"] > 0


def test_stream_bandwidth_is_a_rate_and_copies():
    assert bench.stream_bandwidth(1 << 20, repeat=1) > 1e8
    a, b = np.arange(10.0), np.zeros(10)
    bench._stream_copy(a, b)
    np.testing.assert_array_equal(a, b)


def test_the_counter_counts_heuns_two_passes_over_the_state():
    from ssph_core.engine import integrate
    u = np.ones((2, 300, 256))            # above integrate.PARALLEL_MIN_SIZE: the parallel passes
    assert u.size >= integrate.PARALLEL_MIN_SIZE
    original = integrate._euler_predictor
    with bench.KernelCounter() as counter:
        integrate.heun(lambda t, x: -x, 0.0, u, 0.1)
    assert integrate._euler_predictor is original
    assert counter.calls == [("state update", u.size, 3 * u.nbytes), ("state update", u.size, 4 * u.nbytes)]


def test_step_bound_counts_one_strang_heun_step_of_the_2d_scene():
    """Strang splitting with one diffusion substep per half: per step 4 diffusion evaluations (2 Laplacians
    each), 2 of the rest (one fused call each), and 3 Heun steps of 2 passes; set-up calls cancel."""
    r = bench.step_bound(n=64, order=2, steps=5, gemm=2e10, bandwidth=2e10)
    assert r["particles"] == 4096 and r["P"] == 21 and r["run_steps"] == 500
    assert r["calls"] == pytest.approx({"sparse operator": 8, "derivatives and triple product, fused": 2,
                                        "state update": 6})
    # each call counts the larger of its two terms: the sum lies between the larger and the sum of both totals
    assert max(r["bytes"], r["multiply_adds"]) / 2e10 * (1 - 1e-9) <= r["bound_s"] <= \
        (r["bytes"] + r["multiply_adds"]) / 2e10 * (1 + 1e-9)
    assert r["seconds"] > 0 and r["bound_s"] > 0
    assert sum(k["bound_s"] for k in r["kinds"].values()) == pytest.approx(r["bound_s"])
    assert all(k["seconds"] > 0 for k in r["kinds"].values())


def test_step_bound_needs_more_than_two_steps():
    with pytest.raises(ValueError, match="steps = 2"):
        bench.step_bound(n=8, order=1, steps=2)


def test_step_bound_refuses_an_automatic_step(monkeypatch):
    import ssph_core
    original = ssph_core.load_scene
    monkeypatch.setattr(ssph_core, "load_scene",
                        lambda name, overrides=None: original(name, dict(overrides or {}, **{"time.dt": "auto"})))
    with pytest.raises(ValueError, match="time.dt = 'auto'"):
        bench.step_bound(n=16, order=1, steps=3)
