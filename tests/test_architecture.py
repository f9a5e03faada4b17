"""The package's import structure: no import circle, and lazy imports only where they pay.

The module-level imports of ``cartpole_lab/**/*.py`` (``if TYPE_CHECKING:`` blocks left out) form
a graph that must have no cycle; importing ``a.b.c`` also runs the packages ``a`` and ``a.b``, so
those count as edges too (except the packages that contain the importing module, which Python
initializes first). An import of a project module inside a function is allowed only to keep a
heavy optional dependency (torch, CasADi, pygame, Ray) from loading, and must say so in a comment
on its line or the line above.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "cartpole_lab"
LAZY_REASONS = ("torch", "casadi", "pygame", "ray")


@dataclass(frozen=True)
class Import:
    module: str  # the importing module
    line: int
    targets: tuple[str, ...]  # project modules it runs
    lazy: bool  # inside a function


def _modules() -> dict[str, tuple[Path, bool]]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        is_package = parts[-1] == "__init__"
        if is_package:
            parts = parts[:-1]
        out[".".join(parts)] = (path, is_package)
    return out


def _is_type_checking(node: ast.AST) -> bool:
    test = getattr(node, "test", None)
    return isinstance(node, ast.If) and (
        (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING")
        or (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")
    )


def _targets(node: ast.Import | ast.ImportFrom, package: str, modules: dict) -> tuple[str, ...]:
    """The project modules an import statement runs (``package``: the importer's package)."""
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        base = node.module or ""
        if node.level:
            anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
            base = ".".join(anchor + ([node.module] if node.module else []))
        # ``from X import a``: the submodule X.a where it is one, else the names of X
        subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in modules]
        names = subs if len(subs) == len(node.names) else [base, *subs]
    return tuple(n for n in names if n in modules)


def _walk(node: ast.AST, in_function: bool, out: list[tuple[ast.Import | ast.ImportFrom, bool]]) -> None:
    for child in ast.iter_child_nodes(node):
        if _is_type_checking(child):
            continue
        if isinstance(child, ast.Import | ast.ImportFrom):
            out.append((child, in_function))
        inner = in_function or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
        _walk(child, inner, out)


def _imports(modules: dict[str, tuple[Path, bool]]) -> list[Import]:
    found: list[Import] = []
    for name, (path, is_package) in modules.items():
        package = name if is_package else name.rpartition(".")[0]
        statements: list[tuple[ast.Import | ast.ImportFrom, bool]] = []
        _walk(ast.parse(path.read_text(), str(path)), False, statements)
        for node, lazy in statements:
            hit = _targets(node, package, modules)
            if hit:
                found.append(Import(name, node.lineno, hit, lazy))
    return found


def _graph(modules: dict[str, tuple[Path, bool]], imports: list[Import]) -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for imp in imports:
        if imp.lazy:
            continue
        for target in imp.targets:
            parts = target.split(".")
            for i in range(1, len(parts) + 1):  # importing a.b.c runs a, a.b and a.b.c
                step = ".".join(parts[:i])
                explicit = step == target
                if step == imp.module or step not in modules:
                    continue
                if imp.module.startswith(step + ".") and not explicit:
                    continue  # an enclosing package: already being initialized
                if imp.module.startswith(step + ".") and explicit and modules[step][1]:
                    # names taken from an enclosing package: a circle unless defined before
                    graph[imp.module].add(step)
                    continue
                graph[imp.module].add(step)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            advanced = False
            for child in children:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                    advanced = True
                    break
                if child in on_stack:
                    low[node] = min(low[node], index[child])
            if advanced:
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    components.append(sorted(component))
    return components


@pytest.fixture(scope="module")
def structure() -> tuple[dict[str, tuple[Path, bool]], list[Import]]:
    modules = _modules()
    return modules, _imports(modules)


def test_the_cycle_finder_finds_a_circle() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert _cycles(graph) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


@pytest.mark.slow
def test_no_import_circle_among_module_level_imports(structure) -> None:
    modules, imports = structure
    assert len(modules) > 50  # the walk found the package
    cycles = _cycles(_graph(modules, imports))
    assert cycles == [], "import circles: " + "; ".join(" -> ".join(c) for c in cycles)


@pytest.mark.slow
def test_function_level_imports_of_the_project_say_why_they_are_lazy(structure) -> None:
    modules, imports = structure
    unexplained = []
    for imp in imports:
        if not imp.lazy:
            continue
        lines = modules[imp.module][0].read_text().splitlines()
        window = " ".join(lines[max(0, imp.line - 2) : imp.line]).lower()
        comments = [part.split("#", 1)[1] for part in lines[max(0, imp.line - 2) : imp.line] if "#" in part]
        if not any(reason in " ".join(comments).lower() for reason in LAZY_REASONS):
            unexplained.append(f"{imp.module}:{imp.line}: {window.strip()}")
    assert unexplained == [], f"{len(unexplained)} unexplained function-level imports:\n" + "\n".join(
        unexplained
    )
