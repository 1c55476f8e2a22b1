"""The house rules, read from the source: layers, cycles, imports at the top, function size.

These tests parse the code (no import): they fail when a change breaks the layout the
README describes, so that the structure is kept by the test run rather than by memory.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: the folders whose code the rules cover
SOURCES = ("alice_gym", "agents", "demos", "benchmarks")
#: the layers of alice_gym, bottom first: a module may import only its own layer and those below
LAYERS = ("alice_gym.core", "alice_gym.bodies", "alice_gym.alice", "alice_gym.suite",
          "alice_gym.cli")
#: the limits of one function (the body without its docstring; self and cls do not count)
MAX_BODY_LINES = 80
MAX_PARAMETERS = 8
#: optional dependencies (the extras): the only imports that may wait inside a function
OPTIONAL = ("torch", "stable_baselines3", "sb3_contrib", "rl_zoo3", "minari", "ray")


def _python_files() -> Iterator[Path]:
    for folder in SOURCES:
        yield from sorted((ROOT / folder).rglob("*.py"))


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(path: Path, roots: tuple[str, ...] = ("alice_gym", "agents")
             ) -> Iterator[tuple[str, bool, int]]:
    """``(imported module, inside a function, line)`` for every import of ``path`` whose top
    package is one of ``roots`` (by default the internal ones)."""
    module = _module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]

    def visit(node: ast.AST, in_function: bool) -> Iterator[tuple[str, bool, int]]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                continue
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef))
            names: list[str] = []
            if isinstance(child, ast.Import):
                names = [alias.name for alias in child.names]
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    parts = package.split(".")[: len(package.split(".")) - child.level + 1]
                    base = ".".join(parts + ([base] if base else []))
                names = [base]
            for name in names:
                if name.split(".")[0] in roots:
                    yield name, in_function, child.lineno
            yield from visit(child, inner)

    yield from visit(ast.parse(path.read_text()), False)


def _layer(module: str) -> int | None:
    for rank, layer in enumerate(LAYERS):
        if module == layer or module.startswith(layer + "."):
            return rank
    return None


def _known_modules() -> set[str]:
    return {_module_name(p) for p in _python_files()}


def _resolve(name: str, known: set[str]) -> str:
    """The module an import names (``from pkg import sub`` names the package: keep it)."""
    while name not in known and "." in name:
        name = name.rpartition(".")[0]
    return name


def test_imports_follow_the_layers() -> None:
    wrong = []
    for path in _python_files():
        module = _module_name(path)
        own = _layer(module)
        for name, _, line in _imports(path):
            if name.split(".")[0] == "agents" and module.startswith("alice_gym"):
                wrong.append(f"{path.relative_to(ROOT)}:{line} imports {name} (agents sits on top)")
            target = _layer(name)
            if own is not None and target is not None and target > own:
                wrong.append(f"{path.relative_to(ROOT)}:{line} imports {name}, a higher layer")
    assert not wrong, "\n".join(wrong)


def test_no_import_cycle() -> None:
    known = _known_modules()
    graph: dict[str, set[str]] = {m: set() for m in known}
    for path in _python_files():
        module = _module_name(path)
        for name, _, _ in _imports(path):
            target = _resolve(name, known)
            if target != module and target in known:
                graph[module].add(target)
    # a package's __init__ importing its own submodules is how packages export: not a cycle
    for module, targets in graph.items():
        graph[module] = {t for t in targets if not t.startswith(module + ".")}
    seen: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[str] = []

    def walk(node: str) -> None:
        seen[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if seen.get(nxt) == 1:
                cycles.append(" -> ".join(stack[stack.index(nxt):] + [nxt]))
            elif nxt not in seen:
                walk(nxt)
        stack.pop()
        seen[node] = 2

    for module in sorted(graph):
        if module not in seen:
            walk(module)
    assert not cycles, "\n".join(cycles)


def _needs_optional(known: set[str]) -> set[str]:
    """The internal modules that import an optional dependency at their top, directly or
    through another such module (importing one of them may wait inside a function)."""
    top = {_module_name(p): {_resolve(n, known) for n, inner, _ in _imports(p) if not inner}
           for p in _python_files()}
    needs = {_module_name(p) for p in _python_files()
             if any(not inner for _, inner, _ in _imports(p, OPTIONAL))}
    grew = True
    while grew:
        more = {m for m, targets in top.items() if m not in needs and targets & needs}
        needs |= more
        grew = bool(more)
    return needs


def test_internal_imports_sit_at_the_top_of_the_module() -> None:
    known = _known_modules()
    optional = _needs_optional(known)
    inside = [f"{path.relative_to(ROOT)}:{line} imports {name} inside a function"
              for path in _python_files() for name, in_function, line in _imports(path)
              if in_function and _resolve(name, known) not in optional]
    assert not inside, "\n".join(inside)


def _functions() -> Iterator[tuple[Path, ast.FunctionDef | ast.AsyncFunctionDef]]:
    for path in _python_files():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                yield path, node


def _body_lines(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    body = node.body
    first = body[0]
    docstring = (isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant)
                 and isinstance(first.value.value, str))
    if docstring:
        if len(body) == 1:
            return 0
        first = body[1]
    end = node.end_lineno or node.lineno
    return end - first.lineno + 1


def _parameters(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    args = node.args
    named = [a.arg for a in args.posonlyargs + args.args + args.kwonlyargs
             if a.arg not in ("self", "cls")]
    return len(named) + (args.vararg is not None) + (args.kwarg is not None)


@pytest.mark.parametrize("limit", ["lines", "parameters"])
def test_functions_stay_small(limit: str) -> None:
    too_big = []
    for path, node in _functions():
        value = _body_lines(node) if limit == "lines" else _parameters(node)
        cap = MAX_BODY_LINES if limit == "lines" else MAX_PARAMETERS
        if value > cap:
            too_big.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}: {value} {limit}")
    assert not too_big, "\n".join(too_big)
