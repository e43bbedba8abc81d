"""The package's structure: no import cycles, no private names across modules, small modules.

A small script over `ast`: every ``import`` of the package's modules - at module level
*and* inside functions, so that a cycle cannot hide behind a deferred import - is an
edge of the module graph; the graph must have no cycle. A name starting with ``_``
(other than dunders) may not be imported from another module, and no module may grow
past `MAX_LINES`;
the top level holds at most `MAX_TOP_LEVEL` modules besides the subpackages; and every
module (private ones included) has its row in the module tables of
``docs/architecture.rst``, which names no module that does not exist.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

PACKAGE = "specutils_colorcal"
ROOT = Path(__file__).resolve().parent.parent / PACKAGE
MAX_LINES = 800


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


MODULES = _modules()


def _resolve(module: str, is_package: bool, level: int, name: str | None) -> str:
    """Absolute module name of a relative import ``from .<name> import ...``."""
    base = module.split(".") if is_package else module.split(".")[:-1]
    if level > 1:
        base = base[: len(base) - (level - 1)]
    return ".".join(base + ([name] if name else []))


def _imports(module: str, path: Path):
    """(imported module, imported names, line) of every import in ``module``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_package = path.name == "__init__.py"
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == PACKAGE:
                    yield alias.name, [], node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                target = _resolve(module, is_package, node.level, node.module)
            else:
                target = node.module or ""
            if target.split(".")[0] != PACKAGE:
                continue
            names = [alias.name for alias in node.names]
            yield target, names, node.lineno


def _graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for module, path in MODULES.items():
        for target, names, _ in _imports(module, path):
            for name in names or [None]:
                sub = f"{target}.{name}" if name else None
                if sub in MODULES:  # "from package import submodule"
                    graph[module].add(sub)
                elif target in MODULES:
                    graph[module].add(target)
    for module in graph:
        graph[module].discard(module)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_package_has_modules_to_check():
    assert len(MODULES) > 40 and f"{PACKAGE}.fit.lm" in MODULES


def test_no_import_cycles():
    cycles = _cycles(_graph())
    assert cycles == [], f"import cycles: {cycles}"


def test_cycle_detection_finds_a_cycle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == [["a", "b", "c"]]


def test_no_private_names_imported_across_modules():
    offenders = []
    for module, path in MODULES.items():
        for target, names, line in _imports(module, path):
            for name in names:
                if name.startswith("_") and not (name.startswith("__") and name.endswith("__")):
                    offenders.append(f"{path.relative_to(ROOT.parent)}:{line} imports "
                                     f"{name} from {target}")
    assert offenders == []


@pytest.mark.parametrize("module", sorted(MODULES))
def test_modules_are_small(module):
    lines = MODULES[module].read_text().count("\n")
    assert lines <= MAX_LINES, f"{module} has {lines} lines (limit {MAX_LINES})"


def test_calibrator_does_not_know_the_input_kinds():
    """The calibrator fits anything that offers its samples: it never imports sequential."""
    graph = _graph()
    for module in ("calibrate.calibrator", "calibrate.prepare"):
        assert not any(t.startswith(f"{PACKAGE}.sequential") for t in graph[f"{PACKAGE}.{module}"])


def test_the_zero_point_algebra_and_the_papers_equations_are_leaves():
    allowed = {f"{PACKAGE}._utils.validation", f"{PACKAGE}.exceptions"}
    assert _graph()[f"{PACKAGE}.fit.zero_point"] <= allowed
    assert _graph()[f"{PACKAGE}.paper.precision"] <= allowed | {f"{PACKAGE}.fit.zero_point"}


#: Modules allowed at the top level of the package besides subpackages.
MAX_TOP_LEVEL = 8


def test_the_top_level_holds_few_modules():
    top = sorted(p.name for p in ROOT.glob("*.py"))
    assert len(top) <= MAX_TOP_LEVEL, f"{len(top)} top-level modules: {top}"
    assert {"__init__.py", "exceptions.py", "detector.py"} <= set(top)


ARCHITECTURE = ROOT.parent / "docs" / "architecture.rst"


def _documented_modules(text: str) -> set[str]:
    """The modules named in the first column of the tables of the "Modules" section
    (relative to the package; the package itself by its name)."""
    section = re.search(r"^Modules\n-+\n(.*?)^\S[^\n]*\n-+\n", text, re.S | re.M)
    assert section, "docs/architecture.rst has no 'Modules' section"
    names = set()
    for line in section.group(1).splitlines():
        found = re.match(r"``([A-Za-z_][\w.]*)``(\s|$)", line)
        if found:
            name = found.group(1)
            names.add(name if name == PACKAGE else f"{PACKAGE}.{name}")
    return names


@pytest.mark.skipif(not ARCHITECTURE.is_file(), reason="documentation sources not present")
def test_every_module_is_in_the_architecture_page():
    documented = _documented_modules(ARCHITECTURE.read_text())
    short = len(PACKAGE) + 1
    missing = sorted(m if m == PACKAGE else m[short:] for m in set(MODULES) - documented)
    assert missing == [], ("modules without a row in docs/architecture.rst (section "
                           f"'Modules'; {len(missing)}): {', '.join(missing)}")
    stale = sorted(m[short:] for m in documented - set(MODULES))
    assert stale == [], f"docs/architecture.rst lists modules that do not exist: {stale}"


def test_the_module_check_finds_a_missing_and_a_stale_row():
    text = ("Modules\n-------\n\n=====  ===\n``fit.lm``  the driver\n``fit.nope``  gone\n"
            "=====  ===\n\nNext\n----\n``fit.forward`` in prose\n")
    assert _documented_modules(text) == {f"{PACKAGE}.fit.lm", f"{PACKAGE}.fit.nope"}
