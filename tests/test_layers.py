"""The package's layer rules, read from its imports with ``ast`` (no module is imported).

The rules, as data:

- :data:`MAY_IMPORT`: which of forceqp's parts each part may import from. The control core
  (control, plants, robots, solvers, adaptation) imports nothing from scenario/, loop/, the
  tools (bench/) or the CLI; data flows one way.
- no import cycle between modules (imports inside functions count too);
- no module imports a ``_private`` name from another module;
- imports stand at module top; a function may import only a third-party module that its
  module's docstring names (an optional or heavy dependency deferred on purpose);
- the package top holds at most eight plain modules.
"""

from __future__ import annotations

import ast
import pathlib

import pytest

SRC = pathlib.Path(__file__).resolve().parents[1] / "src" / "forceqp"

#: part -> the parts it may import from (a part is a subpackage or a top-level module).
CORE = ("control", "plants", "robots", "solvers", "adaptation")
BASE = ("errors", "version")
MAY_IMPORT: dict[str, tuple[str, ...]] = {
    "errors": (),
    "version": (),
    "robots": BASE,
    "adaptation": BASE,
    "solvers": BASE,
    "plants": ("robots", *BASE),
    "control": ("plants", "robots", "solvers", "adaptation", *BASE),
    "scenario": (*CORE, *BASE),
    "loop": ("scenario", *CORE, *BASE),
    "bench": ("loop", "scenario", *CORE, *BASE),
    "cli": ("bench", "loop", "scenario", *CORE, *BASE),
    "__main__": ("cli",),
    "__init__": ("loop", "scenario", *CORE, *BASE),
}
MAX_TOP_MODULES = 8


def module_name(path: pathlib.Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def part_of(module: str) -> str:
    """``forceqp.control.controller`` -> ``control``; ``forceqp`` -> ``__init__``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def modules() -> dict[str, pathlib.Path]:
    return {module_name(p): p for p in sorted(SRC.rglob("*.py"))}


MODULES = modules()


def resolve(module: str, path: pathlib.Path, node: ast.ImportFrom) -> str:
    """The absolute module an ImportFrom names (relative levels resolved)."""
    if node.level == 0:
        return node.module or ""
    pkg = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    base = pkg.split(".")
    if node.level > 1:
        base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports(module: str, path: pathlib.Path):
    """(target module, imported names, in a function?, line) of every forceqp import, and
    (third-party top module, line) of every import inside a function."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    ours, deferred = [], []

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            nested = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef))
            if isinstance(child, ast.ImportFrom):
                target = resolve(module, path, child)
                if target == "forceqp" or target.startswith("forceqp."):
                    names = [a.name for a in child.names]
                    # "from . import x": x may be a module
                    subs = [f"{target}.{n}" for n in names if f"{target}.{n}" in MODULES]
                    for t in subs or [target]:
                        ours.append((t, names, in_function, child.lineno))
                elif in_function and child.level == 0:
                    deferred.append((target.split(".")[0], child.lineno))
            elif isinstance(child, ast.Import):
                for a in child.names:
                    if a.name.startswith("forceqp"):
                        ours.append((a.name, [], in_function, child.lineno))
                    elif in_function:
                        deferred.append((a.name.split(".")[0], child.lineno))
            visit(child, nested)

    visit(tree, False)
    return ours, deferred, ast.get_docstring(tree) or ""


GRAPH = {m: imports(m, p) for m, p in MODULES.items()}


def test_the_rules_cover_every_part():
    parts = {part_of(m) for m in MODULES}
    assert parts <= set(MAY_IMPORT), f"parts without a rule: {sorted(parts - set(MAY_IMPORT))}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_module_imports_only_from_the_parts_below_it(module):
    mine = part_of(module)
    bad = [(t, line) for t, _, _, line in GRAPH[module][0]
           if part_of(t) != mine and part_of(t) not in MAY_IMPORT[mine]
           and not (t == "forceqp" and mine != "__init__" and False)]
    assert not bad, f"{module} ({mine}) imports {bad}; allowed: {MAY_IMPORT[mine]}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_private_names_across_modules(module):
    bad = [(t, n, line) for t, names, _, line in GRAPH[module][0] for n in names
           if n.startswith("_") and not n.startswith("__") and t != module]
    assert not bad, f"{module} imports private names {bad}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_at_module_top(module):
    ours, deferred, doc = GRAPH[module]
    inside = [(t, line) for t, _, in_fn, line in ours if in_fn]
    assert not inside, f"{module} imports forceqp modules inside functions: {inside}"
    std_ok = {"importlib", "multiprocessing", "concurrent", "html", "io", "queue", "subprocess"}
    unnamed = [(m, line) for m, line in deferred if m not in std_ok and m not in doc]
    assert not unnamed, (f"{module} defers imports of {unnamed} without naming them in its "
                         "docstring (say why they are deferred)")


def test_no_import_cycles():
    edges = {m: sorted({t for t, *_ in GRAPH[m][0] if t in MODULES and t != m}) for m in MODULES}
    # a package's __init__ importing its own submodules is not a cycle through them
    for m in edges:
        edges[m] = [t for t in edges[m] if not (t.startswith(m + ".") and MODULES[m].name == "__init__.py")]
    state: dict[str, int] = {}
    stack: list[str] = []

    def dfs(m):
        state[m] = 1
        stack.append(m)
        for t in edges[m]:
            if state.get(t) == 1:
                cycle = stack[stack.index(t):] + [t]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if t not in state:
                dfs(t)
        stack.pop()
        state[m] = 2

    for m in sorted(edges):
        if m not in state:
            dfs(m)


def test_package_top_holds_few_plain_modules():
    top = sorted(p.name for p in SRC.glob("*.py"))
    assert len(top) <= MAX_TOP_MODULES, f"{len(top)} plain modules at the top: {top}"


def test_the_checker_sees_a_violation(tmp_path):
    """The reader itself: a deferred forceqp import and a private name are found."""
    src = tmp_path / "forceqp" / "control"
    src.mkdir(parents=True)
    f = src / "bad.py"
    f.write_text("def g():\n    from ..scenario.parse import _Reader\n")
    ours, deferred, _ = imports("forceqp.control.bad", f)
    assert ours == [("forceqp.scenario.parse", ["_Reader"], True, 2)]
    assert part_of(ours[0][0]) not in MAY_IMPORT["control"]
