import os

import pytest
from hypothesis import settings

import ssph_core

# CI (.ci/run sets SSPH_CI=1) runs the property tests and the fuzz on a fixed sequence of examples, so that a
# landing does not depend on the draw; without it every run draws new examples and may find new cases.
settings.register_profile("ci", derandomize=True)
if os.environ.get("SSPH_CI"):
    settings.load_profile("ci")


@pytest.fixture
def small(request):
    """Load a built-in scene at reduced resolution for fast tests."""
    def load(name, **over):
        base = {"particles.n": [128], "time.dt": 2e-3, "stochastic.order": 3}
        base.update({k.replace("__", "."): v for k, v in over.items()})
        return ssph_core.load_scene(name, overrides=base)
    return load
