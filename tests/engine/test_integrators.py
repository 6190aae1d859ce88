import numpy as np
import pytest

from ssph_core.errors import StabilityError
from ssph_core.engine.integrate import BUILTIN_INTEGRATORS, ORDER, integrate, time_grid


@pytest.mark.parametrize("name", sorted(BUILTIN_INTEGRATORS))
def test_observed_order_on_linear_ode(name):
    lam = np.array([-1.0 + 2.0j])
    step = BUILTIN_INTEGRATORS[name]
    errs = []
    for n in (20, 40, 80):
        dt = 1.0 / n
        u = np.ones(1, complex)
        for k in range(n):
            u = step(lambda t, v: lam * v, k * dt, u, dt)
        errs.append(abs(u[0] - np.exp(lam[0])))
    observed = np.log2(errs[1] / errs[2])
    assert observed == pytest.approx(ORDER[name], abs=0.2)


def test_heun_is_algorithm_3():
    rhs = lambda t, u: -2.0 * u + t
    u, dt = np.array([1.0]), 0.1
    r0 = rhs(0.0, u)
    pred = u + dt * r0
    expected = u + dt / 2 * (r0 + rhs(dt, pred))
    assert np.allclose(BUILTIN_INTEGRATORS["heun"](rhs, 0.0, u, dt), expected)


def test_blow_up_stops_with_the_packages_error():
    u0 = np.ones((1, 4, 1))
    n, dt, snaps = time_grid(0.5, 50.0, 3)
    with pytest.raises(StabilityError, match=r"step \d+ .*field 'u'.*try time.dt") as info:
        integrate(lambda t, u: 10.0 * u, u0, BUILTIN_INTEGRATORS["heun"], dt, n, snaps, ("u",), "heun")
    assert info.value.step is not None and info.value.step < n


def test_time_grid_ends_exactly_at_t_end():
    n, dt, snaps = time_grid(0.3, 1.0, 5)
    assert n * dt == pytest.approx(1.0) and snaps[0] == 0 and snaps[-1] == n
