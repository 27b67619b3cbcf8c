"""The import graph of armctl/, read with ``ast``: no circles between modules, and nothing
below armctl/cli/ imports armctl.cli.

Every ``import`` and ``from ... import`` counts, at module level and inside functions alike
(an import inside a function still ties the two modules together; it only hides the circle
until the function runs). ``from pkg import name`` is an edge to ``pkg.name`` when that is a
module, else to ``pkg`` (its ``__init__``); importing ``a.b.c`` is also an edge to the packages
``a.b`` and ``a`` it runs first (unless the importer is inside them). Imports under
``if TYPE_CHECKING:`` are left out: they never run.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import armctl

PACKAGE = Path(armctl.__file__).parent


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _type_checking_only(node: ast.AST) -> bool:
    test = node.test if isinstance(node, ast.If) else None
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _runtime_nodes(node: ast.AST):
    """Every node below ``node`` except the bodies of ``if TYPE_CHECKING:``."""
    for child in ast.iter_child_nodes(node):
        if _type_checking_only(child):
            for other in child.orelse:  # type: ignore[attr-defined]
                yield other
                yield from _runtime_nodes(other)
            continue
        yield child
        yield from _runtime_nodes(child)


def imported_modules(name: str, path: Path) -> dict[str, int]:
    """The armctl modules ``name`` imports -> the line of the first such import."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found: dict[str, int] = {}
    for node in _runtime_nodes(tree):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                source = ".".join([*base, *([node.module] if node.module else [])])
            else:
                source = node.module or ""
            targets = [
                f"{source}.{a.name}" if f"{source}.{a.name}" in MODULES else source
                for a in node.names
            ]
        for t in targets:
            for m in (*_new_packages(name, t), t):
                if m in MODULES and m != name:
                    found.setdefault(m, node.lineno)
    return found


def _new_packages(name: str, target: str) -> list[str]:
    """The packages importing ``target`` runs first (``import a.b.c`` runs a/__init__.py and
    a/b/__init__.py) that are not already running for ``name`` (its own parents)."""
    own = {".".join(name.split(".")[:i]) for i in range(1, name.count(".") + 1)}
    parts = target.split(".")
    return [p for p in (".".join(parts[:i]) for i in range(1, len(parts))) if p not in own]


GRAPH = {name: imported_modules(name, path) for name, path in MODULES.items()}


def strongly_connected(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """Tarjan's components of more than one module (each one holds a circle)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def a_cycle(graph: dict[str, dict[str, int]], comp: list[str]) -> list[str]:
    """One circle through the first module of ``comp``: a -> b -> ... -> a."""
    members, start = set(comp), comp[0]
    path, seen = [start], {start}

    def walk(v: str) -> bool:
        for w in sorted(graph[v]):
            if w == start:
                return True
            if w in members and w not in seen:
                seen.add(w)
                path.append(w)
                if walk(w):
                    return True
                path.pop()
        return False

    walk(start)
    return [*path, start]


def describe(graph: dict[str, dict[str, int]], cycle: list[str]) -> str:
    hops = [f"{a} (line {graph[a][b]}) -> {b}" for a, b in zip(cycle, cycle[1:], strict=False)]
    return "\n    ".join(hops)


def test_the_graph_reader_sees_both_kinds_of_import() -> None:
    # module level: the engine imports its cursor; inside a function: main imports typer's
    # commands' common helpers (a start-up import of the CLI)
    assert "armctl.runner.cursor" in GRAPH["armctl.runner.engine"]
    assert "armctl.cli.common" in GRAPH["armctl.cli.main"]
    # `from armctl.log import topics` names the module armctl.log.topics
    assert "armctl.log.topics" in GRAPH["armctl.runner.publish"]
    # importing armctl.control.steps runs armctl/control/__init__.py first
    assert _new_packages("armctl.protocol.compiler", "armctl.control.steps") == ["armctl.control"]
    assert _new_packages("armctl.control.run", "armctl.control.steps") == []


def test_the_circle_finder_finds_a_circle() -> None:
    graph = {"a": {"b": 1}, "b": {"c": 2}, "c": {"a": 3, "d": 4}, "d": {}}
    comps = strongly_connected(graph)
    assert comps == [["a", "b", "c"]]
    assert a_cycle(graph, comps[0]) == ["a", "b", "c", "a"]
    assert "c (line 3) -> a" in describe(graph, a_cycle(graph, comps[0]))


def test_no_import_circles_between_modules() -> None:
    comps = strongly_connected(GRAPH)
    report = "\n".join(
        f"  {len(c)} modules: {', '.join(c)}\n    {describe(GRAPH, a_cycle(GRAPH, c))}"
        for c in comps
    )
    assert not comps, f"import circles in armctl/:\n{report}"


def _in_cli(name: str) -> bool:
    return name == "armctl.cli" or name.startswith("armctl.cli.")


def test_nothing_below_cli_imports_cli() -> None:
    # armctl/__main__.py (``python -m armctl``) is the command itself, above cli/
    bad = [
        f"{name} (line {line}) imports {target}"
        for name, targets in GRAPH.items()
        if not _in_cli(name) and name != "armctl.__main__"
        for target, line in targets.items()
        if _in_cli(target)
    ]
    assert not bad, "the library imports the CLI:\n  " + "\n  ".join(bad)


def test_the_architecture_page_names_modules_that_exist() -> None:
    root = PACKAGE.parent
    text = (root / "docs" / "architecture.md").read_text(encoding="utf-8")
    paths = set(re.findall(r"(?<![\w/.])((?:[a-z_]+/)+[a-z_]+\.py)", text))
    assert len(paths) >= 15  # the page draws the rooms with their modules
    missing = [p for p in sorted(paths) if not (PACKAGE / p).exists() and not (root / p).exists()]
    assert not missing, f"docs/architecture.md names modules that do not exist: {missing}"


def _imports_inside_functions(path: Path) -> list[tuple[int, int]]:
    """(first line, last line) of every import statement inside a function body."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: list[tuple[int, int]] = []

    def walk(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if _type_checking_only(child):
                continue
            if in_function and isinstance(child, (ast.Import, ast.ImportFrom)):
                found.append((child.lineno, child.end_lineno or child.lineno))
            walk(child, in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)))

    walk(tree, False)
    return found


def unexplained_lazy_imports(path: Path) -> list[int]:
    """Lines of imports inside functions without a reason: a comment on the statement, on the
    line above it, or on the first statement of the run of imports it belongs to."""
    lines = path.read_text(encoding="utf-8").splitlines()
    spans = _imports_inside_functions(path)
    ends = {last for _, last in spans}
    explained: set[int] = set()
    bad = []
    for first, last in sorted(spans):
        above = lines[first - 2].strip() if first > 1 else ""
        own = any("#" in line for line in lines[first - 1 : last])
        if own or above.startswith("#") or (first - 1 in ends and first - 1 in explained):
            explained.add(last)
        else:
            bad.append(first)
    return bad


def test_an_import_inside_a_function_says_why() -> None:
    # a known-good and a known-bad function, so that the rule itself can fail
    sample = PACKAGE.parent / "tests" / "data" / "import_reasons_sample.py"
    assert unexplained_lazy_imports(sample) == [15]
    bad = [
        f"{path.relative_to(PACKAGE.parent)}:{line}"
        for path in MODULES.values()
        for line in unexplained_lazy_imports(path)
    ]
    assert not bad, (
        "imports inside functions need a one-line reason ('# lazy: scipy, only for a fit'), "
        "else they belong at the top of the module:\n  " + "\n  ".join(bad)
    )


def _lazy_packages() -> dict[str, set[str]]:
    """Packages whose ``__init__`` hands out names lazily (a module ``__getattr__``, PEP 562)
    -> the names it defines itself."""
    out: dict[str, set[str]] = {}
    for name, path in MODULES.items():
        if path.name != "__init__.py":
            continue
        body = ast.parse(path.read_text(encoding="utf-8")).body
        if not any(isinstance(n, ast.FunctionDef) and n.name == "__getattr__" for n in body):
            continue
        own: set[str] = set()
        for n in body:
            if isinstance(n, (ast.FunctionDef, ast.ClassDef)):
                own.add(n.name)
            elif isinstance(n, (ast.Import, ast.ImportFrom)):
                own.update((a.asname or a.name).split(".")[0] for a in n.names)
            elif isinstance(n, ast.Assign):
                own.update(t.id for t in n.targets if isinstance(t, ast.Name))
        out[name] = own
    return out


def test_the_library_imports_names_from_the_modules_that_define_them() -> None:
    # `from armctl.protocol import compile_protocol` runs the package's __getattr__, an import
    # the graph cannot see (and a circle it cannot find): inside armctl, name the module
    lazy = _lazy_packages()
    assert {"armctl", "armctl.protocol", "armctl.runner"} <= set(lazy)
    bad = []
    for name, path in MODULES.items():
        for node in _runtime_nodes(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and not node.level and node.module in lazy:
                bad += [
                    f"{name} (line {node.lineno}): from {node.module} import {a.name}"
                    for a in node.names
                    if f"{node.module}.{a.name}" not in MODULES and a.name not in lazy[node.module]
                ]
    assert not bad, "import these from their own modules:\n  " + "\n  ".join(bad)
