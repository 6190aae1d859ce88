"""Code blocks of the docs that are complete programs run here, and say what they claim."""
import re
import textwrap
from pathlib import Path

import ssph_core

DOCS = Path(__file__).resolve().parents[1] / "docs"


def python_blocks(path: Path) -> list[str]:
    """The ```python blocks of a Markdown file, dedented (blocks inside list items are indented)."""
    return [textwrap.dedent(b) for b in re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.S)]


def test_the_architecture_walk_through_runs_and_matches_solve(capsys):
    blocks = python_blocks(DOCS / "architecture.md")
    assert len(blocks) == 1
    namespace = {}
    exec(compile(blocks[0], "docs/architecture.md", "exec"), namespace)      # its asserts compare with solve()
    out = capsys.readouterr().out
    assert "['c * dx(u)']" in out and "random" in out and "['RandomCoupling']" in out
    built = namespace["problem"].built
    assert "gradient" in built and not any(b.startswith(("laplacian", "triple")) for b in built)


def test_the_plugin_tutorial_operator_is_the_example_plugins():
    block = next(b for b in python_blocks(DOCS / "plugins.md") if "class Heat(Operator)" in b)
    assert "from ssph_core import" in block
    namespace = {}
    exec(compile(block, "docs/plugins.md", "exec"), namespace)
    from ssph_heat import Heat
    assert namespace["Heat"]().terms() == Heat().terms()
    assert namespace["Heat"].parameters == Heat.parameters


def test_the_plugin_api_is_exported_at_the_top_level():
    for name in ("Operator", "Field", "Param", "Term", "dx", "dy", "dz", "laplacian", "hookimpl", "ExtremeCase"):
        assert name in ssph_core.__all__ and hasattr(ssph_core, name), name
