import os

import pytest
from hypothesis import settings

import ssph_core

# CI (.ci/run sets SSPH_CI=1) runs the property tests and the fuzz on a fixed sequence of examples, so that a
# landing does not depend on the draw; without it every run draws new examples and may find new cases.
settings.register_profile("ci", derandomize=True)
if os.environ.get("SSPH_CI"):
    settings.load_profile("ci")


def pytest_configure(config):
    """The default run takes the generic product kernel everywhere but where a test asks for more.

    A kernel generated for one tensor (``ssph_core.stochastic.generated``) compiles for 8-19 s on a
    machine without the kernel cache, and with ``SSPH_GENERATED_KERNELS = "auto"`` the scene runs of
    the default tests generated seven of them (about 80 s of a clean machine's run).  The generated
    kernels are tested against the generic one, and in a solve, in tests/stochastic/test_generated.py,
    which sets the variable itself; the slow run (``-m slow``) and an explicit setting keep "auto".
    """
    if (config.getoption("markexpr") or "").strip() == "not slow":      # the default run (pyproject's addopts)
        os.environ.setdefault("SSPH_GENERATED_KERNELS", "0")


@pytest.fixture
def small(request):
    """Load a built-in scene at reduced resolution for fast tests."""
    def load(name, **over):
        base = {"particles.n": [128], "time.dt": 2e-3, "stochastic.order": 3}
        base.update({k.replace("__", "."): v for k, v in over.items()})
        return ssph_core.load_scene(name, overrides=base)
    return load
