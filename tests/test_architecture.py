"""The project's shape, read from its source: imports flow one way, rooms hold what they say.

- no two files import each other, directly or round a circle;
- ``needle_gym``'s library packages never import the agents (only ``needle_gym/commands/``, the
  command line, joins the two; the library finds agents by name through ``needle_gym.registry``);
- the project's own modules are imported at the top of a file, where a reader sees them;
- no package holds more than a fifth of the code, and no module name means two things.
"""

from __future__ import annotations

import ast
from collections import Counter
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# import name -> folder in the checkout (the wheel installs agents/ as needle_gym_agents)
PACKAGES = {"needle_gym": ROOT / "needle_gym", "needle_gym_agents": ROOT / "agents"}
LIBRARY_EXEMPT = ("needle_gym.commands", "needle_gym.cli", "needle_gym.__main__")


def module_files() -> dict[str, Path]:
    """Every module of the two packages by its import name."""
    out = {}
    for name, folder in PACKAGES.items():
        for path in folder.rglob("*.py"):
            parts = [name, *path.relative_to(folder).with_suffix("").parts]
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


MODULES = module_files()


def imported(name: str, path: Path) -> list[tuple[str, int, bool]]:
    """``(module, line, at_top)`` for each of the project's modules that file ``name`` imports
    (``from package import module`` counts as importing the module)."""
    tree = ast.parse(path.read_text())
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    top = {id(node) for node in tree.body}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([node.module] if node.module else []))
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base
                       for a in node.names]  # fmt: skip
        else:
            continue
        for target in targets:
            while target and target not in MODULES:
                target = target.rpartition(".")[0]
            if target and target != name:
                found.append((target, node.lineno, id(node) in top))
    return found


IMPORTS = {name: imported(name, path) for name, path in MODULES.items()}


def cycles() -> list[list[str]]:
    """The strongly connected components of more than one file (Tarjan's algorithm)."""
    graph = {n: sorted({t for t, _, _ in imps}) for n, imps in IMPORTS.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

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
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return found


def test_the_analysis_sees_the_known_edges():
    # the checks below are only as good as the parser: it must see real imports
    assert ("needle_gym.benchmark.backends", True) in {
        (t, top) for t, _, top in IMPORTS["needle_gym.benchmark.runner"]
    }
    assert any(t.startswith("needle_gym.") for t, _, _ in IMPORTS["needle_gym_agents.pd"])
    assert cycles() == [] or all(len(c) > 1 for c in cycles())


def test_no_import_circles():
    assert cycles() == []


def test_the_library_never_imports_the_agents():
    bad = [(n, t, line) for n, imps in IMPORTS.items() for t, line, _ in imps
           if n.startswith("needle_gym") and not n.startswith("needle_gym_agents")
           and not n.startswith(LIBRARY_EXEMPT) and t.startswith("needle_gym_agents")]  # fmt: skip
    assert bad == []


def test_the_projects_modules_are_imported_at_the_top():
    lazy = [(n, t, line) for n, imps in IMPORTS.items() for t, line, top in imps if not top]
    assert lazy == []


def package_of(name: str) -> str:
    """The folder a module is in: ``needle_gym.envs`` for ``needle_gym.envs.task``, the top
    package for its own top-level files."""
    top, *rest = name.split(".")
    inside = [p for p in rest[:-1]] if MODULES[name].name != "__init__.py" else rest
    return ".".join([top, *inside[:1]])


def test_no_package_holds_more_than_a_fifth_of_the_code():
    lines = Counter()
    for name, path in MODULES.items():
        lines[package_of(name)] += len(path.read_text().splitlines())
    biggest, count = lines.most_common(1)[0]
    assert package_of("needle_gym.envs.task") == "needle_gym.envs"
    assert count / sum(lines.values()) <= 0.20, lines.most_common(3)


def test_no_module_name_means_two_things():
    # a command's module is named for its subcommand: the same thing, one layer out
    names = Counter(n.rpartition(".")[2] for n in MODULES
                    if not n.startswith("needle_gym.commands") and n.count(".") >= 1
                    and not MODULES[n].name == "__init__.py")  # fmt: skip
    assert [n for n, c in names.items() if c > 1] == []


@pytest.mark.parametrize("package", ["needle_gym.benchmark", "needle_gym.paper"])
def test_the_public_surfaces_are_small(package):
    tree = ast.parse(MODULES[package].read_text())
    exported = next(ast.literal_eval(node.value) for node in tree.body
                    if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") ==
                    "__all__")  # fmt: skip
    assert 0 < len(exported) <= 12
