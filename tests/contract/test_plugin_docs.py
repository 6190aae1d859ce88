import inspect
import re
from pathlib import Path

from ssph_core.contract import hookspecs

DOC = (Path(__file__).parents[2] / "docs" / "plugins.md").read_text()


def specs():
    return {name: fn for name, fn in vars(hookspecs).items() if name.startswith("ssph_") and callable(fn)}


def test_every_hook_spec_is_documented_with_its_exact_signature():
    documented = dict(re.findall(r"^### `(ssph_\w+)(\(.*\))`", DOC, flags=re.M))
    for name, fn in specs().items():
        assert name in documented, f"docs/plugins.md does not document hook {name}"
        assert documented[name] == str(inspect.signature(fn)), f"{name}: docs say {documented[name]}"
    assert set(documented) == set(specs()), f"docs document hooks that do not exist: {set(documented) - set(specs())}"


def test_every_hook_has_a_test():
    tests = (Path(__file__).parent / "test_plugins.py").read_text()
    for name in specs():
        assert f"{name}=" in tests, f"tests/test_plugins.py registers no third-party {name}"
