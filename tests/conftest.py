import pytest

import ssph_core


@pytest.fixture
def small(request):
    """Load a built-in scene at reduced resolution for fast tests."""
    def load(name, **over):
        base = {"particles.n": [128], "time.dt": 2e-3, "stochastic.order": 3}
        base.update({k.replace("__", "."): v for k, v in over.items()})
        return ssph_core.load_scene(name, overrides=base)
    return load
