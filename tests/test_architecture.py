"""The package's structure, checked from its source: no import circles, layers only import downwards,
the core never imports a plugin, and no module imports another module's private names.

Imports are read with :mod:`ast` from every module of ``ssph_core`` and ``ssph_plugins``, at any
depth (imports inside functions count); imports under ``if TYPE_CHECKING:`` are annotations only
and do not count.
"""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("ssph_core", "ssph_plugins")

#: What each part of the core may import (besides itself and the standard/third-party libraries);
#: the same rules stand in each subpackage's ``__init__`` docstring.
BASE = {"errors", "files", "memory", "version"}             # small modules every layer may use
ALLOWED = {name: BASE for name in BASE} | {
    "contract": BASE,
    "geometry": BASE,
    "particles": BASE | {"geometry"},
    "stochastic": BASE,
    "output": BASE | {"contract", "stochastic", "geometry", "particles"},
    "scene": BASE | {"contract", "stochastic", "geometry"},
    "engine": BASE | {"contract", "scene", "geometry", "particles", "stochastic"},
    "methods": BASE | {"contract", "scene", "geometry", "particles", "stochastic", "engine", "output"},
}
TOP = {"cli", "testing", "builtins", "__init__"}    # the faces of the package: may import any layer


def modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


MODULES = modules()


def _is_package(name: str) -> bool:
    return MODULES[name].name == "__init__.py"


def _type_checking_nodes(tree) -> set:
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for child in node.body:
                skip |= {id(n) for n in ast.walk(child)}
    return skip


def imports(name: str):
    """(target module, imported names, line) for every runtime import of module ``name``."""
    tree = ast.parse(MODULES[name].read_text())
    skip = _type_checking_nodes(tree)
    package = name if _is_package(name) else name.rpartition(".")[0]
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, [], node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            names = [a.name for a in node.names]
            submodules = [n for n in names if f"{target}.{n}" in MODULES]
            for n in submodules:
                yield f"{target}.{n}", [], node.lineno
            rest = [n for n in names if n not in submodules]
            if rest or not submodules:
                yield target, rest, node.lineno


def graph() -> dict[str, set]:
    return {name: {t for t, _, _ in imports(name) if t in MODULES} for name in MODULES}


def test_no_import_circles():
    g = graph()
    state, stack, circles = {}, [], []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(g[node]):
            if state.get(nxt) == "open":
                circles.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = "done"

    for node in sorted(g):
        if node not in state:
            visit(node)
    assert not circles, "import circles: " + "; ".join(" -> ".join(c) for c in circles)


def test_the_core_never_imports_a_plugin():
    bad = [f"{name}:{line} imports {target}" for name in MODULES if name.startswith("ssph_core")
           for target, _, line in imports(name) if target.split(".")[0] == "ssph_plugins"]
    assert not bad, bad


def _layer(name: str) -> str:
    parts = name.split(".")
    return "__init__" if len(parts) == 1 else parts[1]


def test_layers_only_import_downwards():
    bad = []
    for name in MODULES:
        if not name.startswith("ssph_core.") or _layer(name) in TOP:
            continue
        mine = _layer(name)
        for target, _, line in imports(name):
            if not target.startswith("ssph_core"):
                continue
            theirs = _layer(target)
            if theirs != mine and theirs not in ALLOWED[mine]:
                bad.append(f"{name}:{line} ({mine}) imports {target} ({theirs})")
    assert not bad, "\n".join(bad)


def test_no_private_name_is_imported_from_another_module():
    bad = []
    for name in MODULES:
        tree = ast.parse(MODULES[name].read_text())
        aliases = {}
        found = list(imports(name))          # parsed once per module, not once per imported name
        for target, names, line in found:
            if target in MODULES and target != name:
                bad += [f"{name}:{line} imports {n} from {target}" for n in names
                        if n.startswith("_") and not n.startswith("__")]
        for node in ast.walk(tree):        # `import a.b as m` / `from a import b` (a module), then m._x
            if isinstance(node, ast.Import):
                aliases.update({(a.asname or a.name): a.name for a in node.names if a.name in MODULES})
            elif isinstance(node, ast.ImportFrom) and node.module:
                for a in node.names:
                    for target, _, _ in found:
                        if target.endswith(f".{a.name}") and target in MODULES:
                            aliases[a.asname or a.name] = target
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and \
                    node.value.id in aliases and node.attr.startswith("_") and not node.attr.startswith("__"):
                bad.append(f"{name}:{node.lineno} uses {aliases[node.value.id]}.{node.attr}")
    assert not bad, "\n".join(bad)


def test_every_subpackage_says_what_it_holds_and_may_import():
    for name, path in MODULES.items():
        if name.startswith("ssph_core.") and path.name == "__init__.py":
            doc = ast.get_docstring(ast.parse(path.read_text())) or ""
            assert "May import" in doc, f"{name}/__init__.py: its docstring does not say what it may import"


@pytest.mark.parametrize("bad, message", [
    ("from ..methods.solvers import solve\n", "imports ssph_core.methods.solvers"),
    ("from ssph_plugins.advection import Advection\n", "imports ssph_plugins"),
])
def test_the_checks_catch_what_they_look_for(tmp_path, monkeypatch, bad, message):
    """A planted upward import in the particles layer is caught by the walk (the checks can fail)."""
    path = ROOT / "ssph_core" / "particles" / "kernels.py"
    monkeypatch.setitem(MODULES, "ssph_core.particles.kernels", tmp_path / "kernels.py")
    (tmp_path / "kernels.py").write_text(path.read_text() + bad)
    with pytest.raises(AssertionError, match=message):
        test_layers_only_import_downwards() if "methods" in bad else test_the_core_never_imports_a_plugin()


def test_the_tests_mirror_the_package():
    """tests/<subpackage>/ for each layer's tests, tests/plugins/ for the built-in plugins' scenes."""
    layers = {p.parent.name for p in (ROOT / "ssph_core").glob("*/__init__.py")} | {"plugins"}
    folders = {p.name for p in (ROOT / "tests").iterdir() if p.is_dir() and not p.name.startswith((".", "_"))}
    assert folders <= layers, f"test folders that mirror no subpackage: {sorted(folders - layers)}"
    assert not list((ROOT / "tests").glob("*/__init__.py")), "test folders are not packages (unique file names)"


def test_every_public_function_and_class_has_a_docstring():
    missing = []
    for name, path in MODULES.items():
        if not name.startswith("ssph_core"):
            continue
        tree = ast.parse(path.read_text())
        stack = [(tree, "")]
        while stack:
            node, prefix = stack.pop()
            for child in ast.iter_child_nodes(node):
                if isinstance(child, (ast.FunctionDef, ast.ClassDef)) and not child.name.startswith("_"):
                    if not ast.get_docstring(child):
                        missing.append(f"{name}:{child.lineno} {prefix}{child.name}")
                    if isinstance(child, ast.ClassDef):
                        stack.append((child, f"{child.name}."))
    assert not missing, "\n".join(missing)
