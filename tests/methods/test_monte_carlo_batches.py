"""Monte Carlo's batch schedule (issue 17, item 4): checked arguments, and results bit-identical for any batch.

The germ samples are drawn at once, every sample is marched with the same
arithmetic whatever batch it is in, and the power sums run in fixed chunks
of ``CHUNK`` samples aligned to the global sample index, so neither the batch
size nor the number of workers changes a single bit of the result.
"""
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

import ssph_core
from ssph_core import SSPHError
from ssph_core.methods.solvers import CHUNK

SMALL = {"particles.n": [64], "time.dt": 2e-3, "stochastic.order": 1, "time.t_end": 0.05}


def scene(name="advection-gaussian", **over):
    return ssph_core.load_scene(name, dict(SMALL, **over))


def same(a, b):
    return all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("mean", "std", "mean_se", "std_se"))


@pytest.mark.parametrize("name, value", [("samples", 1), ("samples", 0), ("samples", 2.5), ("samples", True),
                                         ("samples", "20"), ("batch", 0), ("batch", -1), ("batch", 7.0),
                                         ("seed", -1), ("seed", 1.5), ("seed", None)])
def test_monte_carlo_refuses_a_bad_count_naming_it(name, value):
    with pytest.raises(SSPHError) as info:
        ssph_core.monte_carlo("advection-gaussian", **{"samples": 20, "batch": 7, "seed": 0, name: value})
    msg = str(info.value)
    assert msg.startswith(f"monte_carlo: {name} = {value!r}, but {name} must be an integer ≥ ") and "\n" not in msg
    assert f"pass {name}=" in msg


def test_samples_below_two_still_says_why():
    with pytest.raises(SSPHError, match="at least 2 samples"):
        ssph_core.monte_carlo("advection-gaussian", samples=1)


@pytest.mark.parametrize("value", [0, -3, 2.0])
def test_collocation_refuses_a_bad_batch(value):
    with pytest.raises(SSPHError) as info:
        ssph_core.collocation("advection-gaussian", batch=value)
    assert str(info.value).startswith(f"collocation: batch = {value!r}, but batch must be an integer ≥ 1")


def test_numpy_integers_are_counts():
    s = scene()
    a = ssph_core.monte_carlo(s, samples=np.int64(20), batch=np.int32(7), seed=np.uint8(3))
    b = ssph_core.monte_carlo(s, samples=20, batch=7, seed=3)
    assert same(a, b) and type(a.meta["samples"]) is int and type(a.meta["batch"]) is int


@pytest.mark.parametrize("name", ["advection-gaussian", "burgers1d-random-ic"])
def test_any_batch_schedule_gives_bit_identical_statistics(name):
    """The probe's schedules (1000, 50, 7, 64) and the awkward ones: one sample per batch, 3, one short of all."""
    s = scene(name)
    ref = ssph_core.monte_carlo(s, samples=200, seed=0, batch=1000)
    for b in (50, 7, 64, 1, 3, 199):
        assert same(ref, ssph_core.monte_carlo(s, samples=200, seed=0, batch=b)), b


def test_a_last_chunk_of_one_sample_and_two_samples_in_batches_of_one():
    s = scene()
    n = CHUNK + 1
    assert same(ssph_core.monte_carlo(s, samples=n, batch=1000), ssph_core.monte_carlo(s, samples=n, batch=CHUNK))
    assert same(ssph_core.monte_carlo(s, samples=2, batch=1), ssph_core.monte_carlo(s, samples=2, batch=2))


def test_workers_give_the_in_process_result_for_any_batch():
    s = scene("burgers1d-random-ic")
    ref = ssph_core.monte_carlo(s, samples=200, seed=0, batch=1000)
    with ProcessPoolExecutor(2) as pool:
        for b in (7, 50):
            sol = ssph_core.monte_carlo(s, samples=200, seed=0, batch=b, executor=pool)
            assert same(ref, sol) and sol.meta["workers"] == 2, b


@pytest.mark.parametrize("batch, stop_in_batch", [(10, 3), (50, 3)])
def test_an_interrupted_run_keeps_the_statistics_of_the_samples_done(batch, stop_in_batch):
    """The partial result over the first n samples is bit for bit the run of n samples (before and after
    the first CHUNK samples fix the shift)."""
    from ssph_core import hookimpl
    from ssph_core.engine.integrate import heun
    n_steps = 25                       # t_end / dt
    calls = {"n": 0}

    def interrupting(rhs, t, u, dt):
        calls["n"] += 1
        if calls["n"] == (stop_in_batch - 1) * n_steps + 5:
            raise KeyboardInterrupt
        return heun(rhs, t, u, dt)
    mod = type("m", (), {"ssph_integrators": staticmethod(hookimpl(lambda: {"interrupting": interrupting}))})
    with ssph_core.contract.registry.activate(mod):
        s = scene(**{"time.integrator": "interrupting"})
        with pytest.raises(ssph_core.Interrupted) as info:
            ssph_core.monte_carlo(s, samples=200, seed=4, batch=batch)
    part = info.value.partial
    done = (stop_in_batch - 1) * batch
    assert part.meta["samples_completed"] == done
    assert same(part, ssph_core.monte_carlo(scene(**{"time.integrator": "heun"}), samples=done, seed=4))


def test_cli_workers_survive_a_parent_that_ran_threaded_kernels(tmp_path):
    """`ssph mc --workers 2` with batches large enough for the threaded SpMM in the parent.

    A forked pool inherited the parent's OpenMP runtime and its workers died ("fork() called from a
    process already using GNU OpenMP"); the CLI's pool now spawns its workers.
    """
    import subprocess
    import sys
    cli = [sys.executable, "-c", "import sys; from ssph_core.cli import main; sys.exit(main())"]
    args = ["mc", "burgers1d-random-ic", "--samples", "2000", "--set", "time.t_end=0.002", "--quiet"]
    one = subprocess.run([*cli, *args, "--out", str(tmp_path / "a")],
                         capture_output=True, text=True, timeout=600)
    two = subprocess.run([*cli, *args, "--workers", "2", "--out", str(tmp_path / "b")],
                         capture_output=True, text=True, timeout=600)
    assert one.returncode == 0 and two.returncode == 0, two.stderr[-2000:]
    assert same(ssph_core.Solution.load(tmp_path / "a"), ssph_core.Solution.load(tmp_path / "b"))
