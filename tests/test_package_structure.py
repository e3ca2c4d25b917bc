"""The package's shape: no import cycle between its modules, no module over 600 lines.

The checker reads the source with :mod:`ast` (nothing is imported) and draws an arrow A -> B for
every import in A of a module B of the same package:

* absolute (``import dualadapt.x``, ``from dualadapt.x import y``) and relative (``from .x import
  y``, ``from ..x import y``, ``from . import x``) imports; ``from P import y`` names the module
  ``P.y`` where that is a module, else ``P`` itself;
* imports inside functions count as much as those at the top of a module: a lazy import puts off
  the moment the module is loaded, not the dependence on it, and a circle of lazy imports is still
  a circle in the design;
* entering a subpackage from outside runs its ``__init__.py`` first, so ``from ..studies.pools
  import x`` is also an arrow to ``dualadapt.studies`` (the face and whatever the face imports);
  a module's own packages are not entered (they are already running when it is imported), nor
  is the top package, which every module lies in.

Imports in strings (code run in a fresh interpreter) and through :mod:`importlib` are not read.
"""

from __future__ import annotations

import ast
import textwrap
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "src" / "dualadapt"
MAX_LINES = 600


def module_names(root: Path) -> dict[str, Path]:
    """``{dotted name: file}`` of every module of the package in ``root`` (a package's
    ``__init__.py`` under the package's name)."""
    names = {}
    for path in sorted(root.rglob("*.py")):
        parts = (root.name, *path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        names[".".join(parts)] = path
    return names


def _packages_of(name: str) -> list[str]:
    """The packages above module ``name``, outermost first: ``a.b.c`` -> ``a``, ``a.b``."""
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def import_graph(root: Path) -> dict[str, set[str]]:
    """``{module: the package's modules it imports}`` (module docstring)."""
    modules = module_names(root)
    top = root.name
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, path in modules.items():
        is_package = path.name == "__init__.py"
        here = name if is_package else name.rpartition(".")[0]  # the package a relative import starts in
        targets = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, ast.Import):
                targets |= {a.name for a in node.names if a.name == top or a.name.startswith(top + ".")}
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = here.split(".")
                    base = base[:len(base) - (node.level - 1)]
                    source = ".".join(base + ([node.module] if node.module else []))
                else:
                    source = node.module or ""
                    if not (source == top or source.startswith(top + ".")):
                        continue
                for alias in node.names:
                    sub = f"{source}.{alias.name}"
                    targets.add(sub if sub in modules else source)
        own = set(_packages_of(name)) | {name}
        for target in targets:
            # the target, each package entered to reach it (its __init__ runs first), as far as known
            for m in [*_packages_of(target), target]:
                if m in modules and m not in own and m != top:
                    graph[name].add(m)
                elif m == top and target == top and m != name:
                    graph[name].add(m)  # (an explicit import of the package's face)
    return graph


def import_cycles(root: Path) -> list[list[str]]:
    """Every set of modules that import each other in a circle (the strongly connected components
    of the import graph with more than one module), each as one circle through them, sorted."""
    graph = import_graph(root)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[set[str]] = []

    def visit(v: str) -> None:  # Tarjan's algorithm
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                components.append(comp)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(_circle_through(graph, comp) for comp in components)


def _circle_through(graph: dict[str, set[str]], comp: set[str]) -> list[str]:
    """One circle of imports inside ``comp``, from its first module back to it (breadth first,
    so the shortest one)."""
    start = min(comp)
    paths = {start: [start]}
    queue = [start]
    while queue:
        v = queue.pop(0)
        for w in sorted(graph[v] & comp):
            if w == start:
                return paths[v] + [start]
            if w not in paths:
                paths[w] = paths[v] + [w]
                queue.append(w)
    return sorted(comp)  # (not reached: a component of two modules or more holds a circle)


def long_modules(root: Path, limit: int = MAX_LINES) -> dict[str, int]:
    """``{file, relative to root's parent: lines}`` of every module longer than ``limit`` lines."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        count = len(path.read_text(encoding="utf-8").splitlines())
        if count > limit:
            out[str(path.relative_to(root.parent))] = count
    return out


def _describe(cycles: list[list[str]]) -> str:
    return "\n".join(f"  {' -> '.join(c)}" for c in cycles)


# -- the package ---------------------------------------------------------------------------------
def test_no_module_of_the_package_imports_itself_in_a_circle():
    cycles = import_cycles(PACKAGE)
    assert not cycles, f"import cycles between the package's modules:\n{_describe(cycles)}"


def test_no_module_of_the_package_is_over_600_lines():
    long = long_modules(PACKAGE)
    assert not long, "modules over 600 lines: " + ", ".join(f"{p} ({n} lines)" for p, n in long.items())


def test_the_graph_holds_the_arrows_it_should():
    """A reader that found no import would pass every check: a few arrows known to be there."""
    graph = import_graph(PACKAGE)
    assert "dualadapt.mujoco.loop" in graph["dualadapt.simulate"]  # (a lazy import, in a function)
    assert "dualadapt.loop_parts" in graph["dualadapt.mujoco.loop"]
    assert {"dualadapt.studies", "dualadapt.studies.perturbations"} <= graph["dualadapt.tuning.setup"]  # (the face)
    assert "dualadapt.cli.app" in graph["dualadapt.cli"]
    assert "dualadapt.scenario" in graph["dualadapt.config.build"]
    assert "dualadapt" not in graph["dualadapt.cli.app"]  # (the version has a module of its own)


# -- the checker can fail ------------------------------------------------------------------------
def _package(tmp_path: Path, files: dict[str, str]) -> Path:
    root = tmp_path / "pkg"
    for rel, text in {"__init__.py": "", **files}.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text))
    return root


def test_a_circle_of_imports_is_found_and_named(tmp_path):
    root = _package(tmp_path, {
        "a.py": "from .b import f\n",
        "b.py": "def f():\n    from . import c\n",  # (lazy: still an arrow)
        "c.py": "import pkg.a\n",
        "d.py": "from .a import f\n",  # (imports the circle, is not on it)
    })
    assert import_cycles(root) == [["pkg.a", "pkg.b", "pkg.c", "pkg.a"]]


def test_a_circle_through_a_subpackage_face_is_found(tmp_path):
    root = _package(tmp_path, {
        "core.py": "from .room.low import x\n",  # enters room: its face runs first
        "room/__init__.py": "from .high import y\n",
        "room/low.py": "x = 1\n",
        "room/high.py": "from ..core import z\n",
    })
    assert import_cycles(root) == [["pkg.core", "pkg.room", "pkg.room.high", "pkg.core"]]
    # a module importing a sibling through its own package's face runs no face: no circle
    root = _package(tmp_path / "ok", {
        "room/__init__.py": "from .high import y\n",
        "room/low.py": "x = 1\n",
        "room/high.py": "from .low import x\nfrom . import low\n",
    })
    assert import_cycles(root) == []


def test_a_long_module_is_named_with_its_count(tmp_path):
    root = _package(tmp_path, {"long.py": "x = 1\n" * 601, "short.py": "x = 1\n" * 600})
    assert long_modules(root) == {"pkg/long.py": 601}


@pytest.mark.parametrize("source, expected", [
    ("from ..up import a\n", {"pkg.up"}),
    ("from .. import up\n", {"pkg.up"}),
    ("from . import sibling\n", {"pkg.room.sibling"}),
    ("from .sibling import name\n", {"pkg.room.sibling"}),
    ("import pkg.up, os\n", {"pkg.up"}),
    ("from pkg import face_name\n", {"pkg"}),
])
def test_each_form_of_import_is_read(tmp_path, source, expected):
    root = _package(tmp_path, {"up.py": "", "room/__init__.py": "", "room/sibling.py": "", "room/m.py": source})
    assert import_graph(root)["pkg.room.m"] == expected
