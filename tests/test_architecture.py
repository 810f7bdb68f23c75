"""The dependency rules of docs/architecture.md, read from the source's import statements.

Every import counts, those inside functions too (a lazy import is still a dependency); those
under ``if TYPE_CHECKING:`` count only for the rules, not as cycles, since they never run.
``from package import module`` depends on that module, not on the package's ``__init__``.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sim", "protocols", "console")
NETWORKING = ("zenoh", "viser", "websockets", "socket", "http", "urllib", "requests")
"""Top-level modules that talk to the network or serve a UI."""


@dataclass(frozen=True)
class Import:
    """One imported module as a source file names it."""

    importer: str
    module: str
    line: int
    type_checking_only: bool


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _project_modules() -> dict[str, Path]:
    return {
        _module_name(path): path for package in PACKAGES for path in (ROOT / package).rglob("*.py")
    }


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def imports_of(name: str, path: Path, modules: dict[str, Path]) -> list[Import]:
    """Every module ``path`` imports: absolute names, relative ones resolved."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: list[Import] = []

    def visit(node: ast.AST, type_checking: bool) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for statement in node.body:
                visit(statement, True)
            for statement in node.orelse:
                visit(statement, type_checking)
            return
        if isinstance(node, ast.Import):
            for alias in node.names:
                found.append(Import(name, alias.name, node.lineno, type_checking))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                source = ".".join([*base, *([node.module] if node.module else [])])
            else:
                source = node.module or ""
            for alias in node.names:
                submodule = f"{source}.{alias.name}"
                target = submodule if submodule in modules else source
                found.append(Import(name, target, node.lineno, type_checking))
        for child in ast.iter_child_nodes(node):
            visit(child, type_checking)

    visit(ast.parse(path.read_text(), str(path)), False)
    return found


@pytest.fixture(scope="module")
def all_imports() -> list[Import]:
    modules = _project_modules()
    return [found for name, path in modules.items() for found in imports_of(name, path, modules)]


def _breaking(imports: list[Import], importer_prefix: str, forbidden: tuple[str, ...]) -> list[str]:
    """``module:line imports X`` for each import of ``forbidden`` under ``importer_prefix``."""
    return [
        f"{i.importer}:{i.line} imports {i.module}"
        for i in imports
        if (i.importer == importer_prefix or i.importer.startswith(importer_prefix + "."))
        and any(i.module == f or i.module.startswith(f + ".") for f in forbidden)
    ]


def test_the_reader_sees_imports_in_functions_relative_ones_and_type_checking_blocks(tmp_path):
    """The rules below can only fail if the reader finds what they look for."""
    source = tmp_path / "sim" / "devices" / "fake.py"
    source.parent.mkdir(parents=True)
    source.write_text(
        "from typing import TYPE_CHECKING\n"
        "from . import base\n"
        "if TYPE_CHECKING:\n"
        "    from console.ui.app import ConsoleApp\n"
        "def later():\n"
        "    import zenoh\n"
    )
    modules = {"sim.devices.base": Path(), "sim.devices": Path()}
    found = imports_of("sim.devices.fake", source, modules)
    assert Import("sim.devices.fake", "sim.devices.base", 2, False) in found
    assert Import("sim.devices.fake", "console.ui.app", 4, True) in found
    assert Import("sim.devices.fake", "zenoh", 6, False) in found
    assert _breaking(found, "sim", ("zenoh",)) == ["sim.devices.fake:6 imports zenoh"]


def test_sim_imports_neither_the_console_nor_protocols_nor_networking(all_imports):
    assert _breaking(all_imports, "sim", ("console", "protocols", *NETWORKING)) == []


def test_controllers_import_neither_mujoco_nor_networking(all_imports):
    """Controllers get measurements as plain numbers: unit-testable without a simulator."""
    assert _breaking(all_imports, "sim.control", ("mujoco", "mjviser", *NETWORKING)) == []


def test_protocols_never_import_the_console(all_imports):
    assert _breaking(all_imports, "protocols", ("console",)) == []


def test_there_is_no_import_cycle(all_imports):
    """Among the project's modules, over the imports that run (``TYPE_CHECKING`` ones do not)."""
    modules = set(_project_modules())
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for i in all_imports:
        if not i.type_checking_only and i.module in modules and i.module != i.importer:
            graph[i.importer].add(i.module)
    cycles = _cycles(graph)
    assert cycles == [], f"import cycles: {cycles}"


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, successors = work[-1]
            for succ in successors:
                if succ not in index:
                    index[succ] = low[succ] = len(index)
                    stack.append(succ)
                    on_stack.add(succ)
                    work.append((succ, iter(sorted(graph[succ]))))
                    break
                if succ in on_stack:
                    low[node] = min(low[node], index[succ])
            else:
                work.pop()
                if work:
                    parent = work[-1][0]
                    low[parent] = min(low[parent], low[node])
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


def test_the_cycle_finder_finds_a_cycle_and_passes_a_chain():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []
