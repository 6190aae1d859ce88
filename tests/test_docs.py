"""Every fenced code block of README.md and docs/*.md runs here, or says why not.

The blocks (``docs/examples/**`` and ``docs/report*/`` are not included), by the fence's language:

* ``python``: run with ``exec``, the blocks of one file in order in one namespace (a fresh one per
  file), so that a later block can use what an earlier one defined;
* none, ``bash``, ``sh``, ``shell``, ``console``: shell commands, one per line (comments stripped, a
  trailing backslash continues a line), each run with ``subprocess`` and without a shell, in the
  file's own temporary working directory; ``ssph`` is the command installed beside this
  interpreter, ``python`` this interpreter;
* ``toml``: a complete scene file (with ``name`` and ``operator``) is loaded and its ``Problem``
  built; a fragment needs a ``fragment`` or ``scene`` marker;
* any other language needs a ``skip`` marker.

A block's marker is an HTML comment on the line before its fence:

=========================================  ===============================================================
``<!-- docs-test: skip (reason) -->``      not run; the reason is required and shown by pytest
``<!-- docs-test: slow -->``               run only under ``pytest -m slow``; it may use what the file's
                                           earlier default blocks made (they are run first), and no
                                           other block may use what it makes (a slow python block
                                           runs in a copy of the file's namespace)
``<!-- docs-test: output -->``             program output, not commands
``<!-- docs-test: fails -->``              every command must exit non-zero with one line on stderr
``<!-- docs-test: fragment PATH -->``      TOML whose every key has the same value in the file PATH
                                           (relative to the repository); PATH is loaded if it is a scene
``<!-- docs-test: scene NAME -->``         TOML merged into the registered scene NAME, then loaded
=========================================  ===============================================================

``python tests/test_docs.py`` prints the blocks and what is done with each.
"""
from __future__ import annotations

import contextlib
import io
import os
import re
import shlex
import shutil
import subprocess
import sys
import textwrap
import tomllib
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import pytest

import ssph_core

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
DOC_FILES = [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]
BIN = Path(sys.executable).parent

SHELL = ("", "bash", "sh", "shell", "console")
KINDS = ("run", "skip", "slow", "output", "fails", "fragment", "scene")
FENCE = re.compile(r"^(?P<indent>[ \t]*)```(?P<lang>[\w+-]*)[ \t]*$")
MARKER = re.compile(r"^\s*<!--\s*docs-test:\s*(?P<body>.*?)\s*-->\s*$")      # a line of its own
SHELL_OPERATORS = {"&&", "||", "|", ";", ">", ">>", "<", "&"}
#: Seconds one command may take: a default block's, a slow block's.
TIMEOUT = {"run": 600, "fails": 120, "slow": 3600}


@dataclass
class Block:
    """One fenced block: where it is, its language, its text (dedented) and its marker."""

    path: Path
    line: int                 # 1-based line of the opening fence
    lang: str
    text: str
    kind: str = "run"
    arg: str = ""
    reason: str = ""
    problem: str = ""         # what is wrong with the block's marker, if anything

    @property
    def rel(self) -> str:
        return str(self.path.relative_to(ROOT)) if self.path.is_relative_to(ROOT) else str(self.path)

    @property
    def id(self) -> str:
        return f"{self.rel}:{self.line}:{self.lang or 'shell'}"

    @property
    def runs_by_default(self) -> bool:
        return self.kind in ("run", "fails", "fragment", "scene")


def _marker(block: Block, comment: str) -> None:
    """Set the block's kind, argument and reason from the text of its marker (or say what is wrong)."""
    m = re.fullmatch(r"(?P<kind>[\w-]+)(?:\s+(?P<arg>[^()\s]+))?\s*(?:\((?P<reason>.*)\))?", comment)
    if not m or m["kind"] not in KINDS:
        block.problem = f"unknown marker {comment!r}; allowed kinds: {', '.join(KINDS)}"
        return
    block.kind, block.arg, block.reason = m["kind"], m["arg"] or "", (m["reason"] or "").strip()
    lang = block.lang
    if block.kind == "skip" and not block.reason:
        block.problem = "a skipped block needs a reason: <!-- docs-test: skip (why) -->"
    elif block.kind in ("fragment", "scene") and (lang != "toml" or not block.arg):
        block.problem = f"'{block.kind}' needs a TOML block and an argument: <!-- docs-test: {block.kind} X -->"
    elif block.kind in ("output", "fails") and lang not in SHELL:
        block.problem = f"'{block.kind}' applies to shell blocks, not to a {lang} block"
    elif block.kind == "fragment" and not (ROOT / block.arg).is_file():
        block.problem = f"fragment of {block.arg}: no such file in the repository"
    elif block.arg and block.kind not in ("fragment", "scene"):
        block.problem = f"'{block.kind}' takes no argument (got {block.arg!r})"


def doc_blocks(path: Path) -> list[Block]:
    """The fenced blocks of a Markdown file, with their markers (the comment on the line before the fence)."""
    lines = path.read_text().splitlines()
    blocks, i = [], 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        start, body = i, []
        i += 1
        while i < len(lines) and lines[i].strip() != "```":
            body.append(lines[i])
            i += 1
        if i == len(lines):
            raise ValueError(f"{path}:{start + 1}: a fenced block is not closed")
        block = Block(path, start + 1, m["lang"], textwrap.dedent("\n".join(body) + "\n"))
        comment = MARKER.match(lines[start - 1]) if start else None
        if comment:
            _marker(block, comment["body"])
        elif block.lang not in ("python", "toml", *SHELL):
            block.problem = f"a ```{block.lang} block is neither run nor marked: add <!-- docs-test: skip (why) -->"
        blocks.append(block)
        i += 1
    return blocks


BLOCKS = [b for path in DOC_FILES for b in doc_blocks(path)]


def _param(block: Block):
    marks = []
    if block.kind == "slow":
        marks.append(pytest.mark.slow)
    elif block.kind == "skip":
        marks.append(pytest.mark.skip(reason=f"docs-test: skip ({block.reason})"))
    elif block.kind == "output":
        marks.append(pytest.mark.skip(reason="docs-test: output (program output, not commands)"))
    return pytest.param(block, id=block.id, marks=marks)


# ------------------------------------------------------------------- running the blocks
@dataclass
class PythonFile:
    """The outcome of a file's default python blocks, run once in order in one namespace."""

    namespace: dict = field(default_factory=dict)
    outcome: dict = field(default_factory=dict)   # block line -> (error text or None, stdout)


class DocsRun:
    """Per documentation file: a temporary working directory, and its python blocks run once."""

    def __init__(self, factory):
        self.factory = factory
        self.dirs: dict[Path, Path] = {}
        self.files: dict[Path, PythonFile] = {}
        self.shell_done: set[tuple[Path, int]] = set()

    def workdir(self, path: Path) -> Path:
        if path not in self.dirs:
            self.dirs[path] = self.factory.mktemp(re.sub(r"\W", "-", path.stem))
        return self.dirs[path]

    @contextlib.contextmanager
    def _in(self, path: Path, out: io.StringIO):
        old = Path.cwd()
        os.chdir(self.workdir(path))
        try:
            with contextlib.redirect_stdout(out):
                yield
        finally:
            os.chdir(old)

    def _exec(self, block: Block, namespace: dict) -> tuple[str | None, str]:
        out = io.StringIO()
        try:
            with self._in(block.path, out):
                exec(compile(block.text, block.id, "exec"), namespace)
        except Exception:          # the block's error, reported by its own test
            return traceback.format_exc(), out.getvalue()
        return None, out.getvalue()

    def python_file(self, path: Path) -> PythonFile:
        """Run the file's default python blocks in order (once per session); stop at the first failure."""
        if path not in self.files:
            state = PythonFile(namespace={"__name__": f"docs:{path.name}"})
            failed = None
            for block in (b for b in BLOCKS if b.path == path and b.lang == "python" and b.kind == "run"):
                if failed is not None:
                    state.outcome[block.line] = (f"not run: the block at line {failed} failed first", "")
                    continue
                state.outcome[block.line] = self._exec(block, state.namespace)
                if state.outcome[block.line][0] is not None:
                    failed = block.line
            self.files[path] = state
        return self.files[path]

    def python(self, block: Block) -> str:
        """Run (or look up) a python block; fail with its traceback; return what it printed."""
        state = self.python_file(block.path)
        if block.kind == "slow":
            error, out = self._exec(block, dict(state.namespace))
        else:
            error, out = state.outcome[block.line]
        if error is not None:
            pytest.fail(f"{block.id} raised:\n{error}\nits output:\n{out[-3000:]}", pytrace=False)
        return out

    def shell(self, block: Block) -> list[subprocess.CompletedProcess]:
        """Run a shell block's commands in order; each must succeed (or, marked ``fails``, fail on one line).

        A slow block first runs the file's earlier default shell blocks that have not run in this session.
        """
        if block.kind == "slow":
            for earlier in BLOCKS:
                if earlier.path == block.path and earlier.line < block.line and earlier.lang in SHELL \
                        and earlier.kind == "run" and (earlier.path, earlier.line) not in self.shell_done:
                    self.shell(earlier)
        self.shell_done.add((block.path, block.line))
        env = dict(os.environ, MPLBACKEND="Agg", PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}")
        done = []
        for lineno, argv in shell_commands(block):
            where = f"{block.rel}:{lineno}: {shlex.join(argv)}"
            try:
                proc = subprocess.run(resolve(argv), cwd=self.workdir(block.path), env=env, capture_output=True,
                                      text=True, timeout=TIMEOUT[block.kind])
            except subprocess.TimeoutExpired:
                pytest.fail(f"{where}: did not finish in {TIMEOUT[block.kind]} s", pytrace=False)
            tail = f"\n--- stdout ---\n{proc.stdout[-3000:]}\n--- stderr ---\n{proc.stderr[-3000:]}"
            if block.kind == "fails":
                lines = proc.stderr.strip().splitlines()
                assert proc.returncode != 0, f"{where}: marked 'fails' but exited 0{tail}"
                assert len(lines) == 1, f"{where}: exited {proc.returncode} with {len(lines)} lines on stderr, " \
                                        f"expected one{tail}"
            else:
                assert proc.returncode == 0, f"{where}: exited {proc.returncode}{tail}"
            done.append(proc)
        return done


@pytest.fixture(scope="session")
def docs_run(tmp_path_factory):
    return DocsRun(tmp_path_factory)


def shell_commands(block: Block) -> list[tuple[int, list[str]]]:
    """``(line number, argv)`` per command of a shell block: comments stripped, ``\\`` continues a line."""
    commands, pending, first = [], "", None
    for k, line in enumerate(block.text.splitlines()):
        if first is None:
            first = block.line + 1 + k
        if line.rstrip().endswith("\\"):
            pending += line.rstrip()[:-1] + " "
            continue
        argv = shlex.split(pending + line, comments=True)
        pending, lineno, first = "", first, None
        if not argv:
            continue
        ops = SHELL_OPERATORS & set(argv)
        if ops:
            raise AssertionError(f"{block.rel}:{lineno}: {' '.join(sorted(ops))} needs a shell; write one command "
                                 f"per line or mark the block <!-- docs-test: skip (why) -->")
        commands.append((lineno, argv))
    return commands


def resolve(argv: list[str]) -> list[str]:
    """``ssph`` is the installed command of this environment, ``python`` this interpreter."""
    name = argv[0]
    if name == "ssph":
        exe = BIN / "ssph"
        assert exe.exists(), f"{exe}: the ssph command is not installed in this environment (pip install -e .)"
        return [str(exe), *argv[1:]]
    if name in ("python", "python3"):
        return [sys.executable, *argv[1:]]
    found = shutil.which(name, path=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}")
    assert found, f"{name}: no such command"
    return [found, *argv[1:]]


def _subset(fragment, full, key=""):
    """Every key of ``fragment`` has the same value in ``full`` (an AssertionError naming the first that differs)."""
    if isinstance(fragment, dict):
        assert isinstance(full, dict), f"{key}: a table in the docs, {full!r} in the file"
        for k, v in fragment.items():
            sub = f"{key}.{k}" if key else k
            assert k in full, f"{sub}: not in the file"
            _subset(v, full[k], sub)
    else:
        assert fragment == full, f"{key}: {fragment!r} in the docs, {full!r} in the file"


def _overrides(table: dict, prefix: str = "") -> dict:
    """A TOML fragment as dotted-key overrides; an input's or a random field's table is one value (replaced)."""
    out = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        whole = re.fullmatch(r"stochastic\.(inputs|fields)\.\w+", key)
        if isinstance(v, dict) and not whole:
            out.update(_overrides(v, key + "."))
        else:
            out[key] = v
    return out


def check_toml(block: Block, workdir: Path) -> None:
    """A scene file is loaded; a fragment is compared with its file or merged into its scene and loaded."""
    from ssph_core.engine.problem import Problem
    data = tomllib.loads(block.text)
    if block.kind == "fragment":
        target = ROOT / block.arg
        full = tomllib.loads(target.read_text())
        _subset(data, full)
        if "name" in full and "operator" in full:
            Problem(ssph_core.load_scene(target))
    elif block.kind == "scene":
        Problem(ssph_core.load_scene(block.arg, overrides=_overrides(data)))
    else:
        assert "name" in data and "operator" in data, (
            f"{block.id}: a TOML block without a marker must be a complete scene (name, operator); mark a "
            f"fragment <!-- docs-test: fragment PATH --> or <!-- docs-test: scene NAME -->")
        path = workdir / f"{data['name']}.toml"
        path.write_text(block.text)
        Problem(ssph_core.load_scene(path))


# ----------------------------------------------------------------------------- the tests
@pytest.mark.parametrize("block", [_param(b) for b in BLOCKS])
def test_doc_block(block, docs_run):
    assert not block.problem, f"{block.id}: {block.problem}"
    if block.lang == "python":
        docs_run.python(block)
    elif block.lang == "toml":
        check_toml(block, docs_run.workdir(block.path))
    else:
        docs_run.shell(block)


def test_every_block_is_run_or_says_why():
    assert BLOCKS, "no fenced blocks found"
    problems = [f"{b.id}: {b.problem}" for b in BLOCKS if b.problem]
    assert not problems, "\n".join(problems)
    for path in DOC_FILES:                   # a marker is on the line right before a fence, nowhere else
        lines = path.read_text().splitlines()
        for k, line in enumerate(lines):
            if MARKER.match(line):
                assert k + 1 < len(lines) and FENCE.match(lines[k + 1]), \
                    f"{path.relative_to(ROOT)}:{k + 1}: a docs-test marker not followed by a fenced block"


def test_the_block_reader_and_its_markers(tmp_path):
    doc = tmp_path / "sample.md"
    doc.write_text(textwrap.dedent("""\
        <!-- docs-test: skip (a reason) -->
        ```
        pip install x
        ```
        <!-- docs-test: skip -->
        ```python
        pass
        ```
        1. item

           <!-- docs-test: fragment pyproject.toml -->
           ```toml
           [project]
           name = "ssph"
           ```
        <!-- docs-test: fails -->
        ```python
        ```
        ```yaml
        a: 1
        ```
        <!-- docs-test: sloow -->
        ```
        ssph list   # a comment
        ssph run advection-gaussian \\
            --set stochastic.order=2
        ```
        """))
    got = [(b.line, b.lang, b.kind, b.arg, b.reason, bool(b.problem)) for b in doc_blocks(doc)]
    assert got == [(2, "", "skip", "", "a reason", False), (6, "python", "skip", "", "", True),
                   (12, "toml", "fragment", "pyproject.toml", "", False), (17, "python", "fails", "", "", True),
                   (19, "yaml", "run", "", "", True), (23, "", "run", "", "", True)]
    last = doc_blocks(doc)[-1]
    assert [argv for _, argv in shell_commands(last)] == [
        ["ssph", "list"], ["ssph", "run", "advection-gaussian", "--set", "stochastic.order=2"]]
    last.text = "ssph list && ssph run x\n"
    with pytest.raises(AssertionError, match="needs a shell"):
        shell_commands(last)
    _subset({"project": {"name": "ssph"}}, tomllib.loads((ROOT / "pyproject.toml").read_text()))
    with pytest.raises(AssertionError, match="project.name"):
        _subset({"project": {"name": "other"}}, tomllib.loads((ROOT / "pyproject.toml").read_text()))
    assert _overrides({"stochastic": {"order": 2, "inputs": {"c": {"dist": "Uniform", "lower": 0, "upper": 1}}},
                       "domain": {"walls": "dirichlet"}}) == {
        "stochastic.order": 2, "stochastic.inputs.c": {"dist": "Uniform", "lower": 0, "upper": 1},
        "domain.walls": "dirichlet"}


def test_the_setup_and_test_commands_of_the_readme_are_marked_not_to_run():
    readme = [b for b in BLOCKS if b.rel == "README.md" and b.lang in SHELL]
    setup = next(b for b in readme if "python3 -m venv .venv" in b.text)
    tests = next(b for b in readme if b.text.strip() == "python -m pytest -q")
    assert setup.kind == "skip" and tests.kind == "skip"


def test_the_architecture_walk_through_runs_and_matches_solve(docs_run):
    blocks = [b for b in BLOCKS if b.rel == "docs/architecture.md" and b.lang == "python"]
    assert len(blocks) == 1 and blocks[0].kind == "run"
    out = docs_run.python(blocks[0])                                      # its asserts compare with solve()
    assert "['c * dx(u)']" in out and "random" in out and "['RandomCoupling']" in out
    built = docs_run.python_file(blocks[0].path).namespace["problem"].built
    assert "gradient" in built and not any(b.startswith(("laplacian", "triple")) for b in built)


def test_the_plugin_tutorial_operator_is_the_example_plugins():
    block = next(b.text for b in BLOCKS if b.rel == "docs/plugins.md" and "class Heat(Operator)" in b.text)
    assert "from ssph_core import" in block
    namespace = {}
    exec(compile(block, "docs/plugins.md", "exec"), namespace)
    from ssph_heat import Heat
    assert namespace["Heat"]().terms() == Heat().terms()
    assert namespace["Heat"].parameters == Heat.parameters


def test_the_plugin_api_is_exported_at_the_top_level():
    for name in ("Operator", "Field", "Param", "Term", "dx", "dy", "dz", "laplacian", "hookimpl", "ExtremeCase"):
        assert name in ssph_core.__all__ and hasattr(ssph_core, name), name


if __name__ == "__main__":
    from collections import Counter
    for b in BLOCKS:
        print(f"{b.id:45} {b.kind:9} {b.arg or b.reason}")
    counts = Counter(b.kind for b in BLOCKS)
    print(f"{len(BLOCKS)} blocks: {sum(b.runs_by_default for b in BLOCKS)} run by default, "
          + ", ".join(f"{n} {k}" for k, n in sorted(counts.items())))
