"""The package's structure: no import cycles, no private names across modules, small parts.

A small script over `ast`: every ``import`` of the package's modules - at module level
*and* inside functions, so that a cycle cannot hide behind a deferred import - is an
edge of the module graph; the graph must have no cycle. A name starting with ``_``
(other than dunders) may not be imported from another module, and no module may grow
past `MAX_LINES`;
the top level holds at most `MAX_TOP_LEVEL` modules besides the subpackages; and every
module (private ones included) has its row in the module tables of
``docs/architecture.rst``, which names no module that does not exist.

Sizes a reader has to hold at once: no function or method (public or private) longer
than `MAX_FUNCTION_LINES` lines of code - its lines from ``def`` to its end, without
its docstring, blank lines and comment-only lines, nested functions counted in it - and
no public callable with more than `MAX_PARAMETERS` parameters. A public callable is a
function or method (``__init__`` included) whose own name, class and module path hold
no leading underscore and that is not nested in a function; every parameter counts
(``*args`` and ``**kwargs`` too), ``self``/``cls`` do not. A dataclass whose fields
all have defaults is a set of options a caller fills in by name (``FitOptions``,
``ExtractionOptions``): its fields count as the parameters of its constructor. A
dataclass with required fields is a result record the package builds (``Samples``,
``ExtractedColors``, ``FitResult``, ``Setup``): it is read by attribute, its field list is
its content, not a parameter list anyone writes, and it is not counted.

Exempt (`EXEMPT_CALLABLES`): the seeded simulators of ``simulate/`` and the
``Imperfections`` they take (one field per effect a real frame adds). Each of their
keywords is one physical property of the synthetic observation they draw - the trace's
centre and width, the lamp's temperature or spectrum, the fill fraction, exposure time,
pedestal, the imperfections, the CFA pattern and dispersion axis, noise on or off, the
seed - read by tests and benchmarks by keyword to vary one property at a time; they are
not the calibration's API, and grouping them into an object would move the list, not
shorten it.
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


# ---------------------------------------------------------------------- sizes of callables
#: Lines of code a function may hold (docstring, blank and comment lines excluded).
MAX_FUNCTION_LINES = 120
#: Parameters a public callable may list (``self``/``cls`` excluded).
MAX_PARAMETERS = 12
#: Public callables allowed more parameters, and why (see the module docstring).
EXEMPT_CALLABLES = {
    f"{PACKAGE}.simulate.frames.simulate_bayer_frame": "seeded simulator",
    f"{PACKAGE}.simulate.frames.simulate_arc_frame": "seeded simulator",
    f"{PACKAGE}.simulate.sequential.simulate_sequential_frames": "seeded simulator",
    f"{PACKAGE}.simulate.effects.Imperfections.__init__ (fields)": "one field per simulated effect",
}


def _code_lines(node, lines) -> int:
    body = node.body
    skip = set()
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
            and isinstance(body[0].value.value, str):
        skip = set(range(body[0].lineno, body[0].end_lineno + 1))
    start = min([node.lineno] + [d.lineno for d in node.decorator_list])
    return sum(1 for i in range(start, node.end_lineno + 1)
               if i not in skip and lines[i - 1].strip()
               and not lines[i - 1].strip().startswith("#"))


def _n_parameters(args: ast.arguments, method: bool) -> int:
    names = [a.arg for a in args.posonlyargs + args.args]
    if method and names and names[0] in ("self", "cls"):
        names = names[1:]
    return len(names) + len(args.kwonlyargs) + (args.vararg is not None) + \
        (args.kwarg is not None)


def _is_dataclass(node: ast.ClassDef) -> bool:
    for d in node.decorator_list:
        target = d.func if isinstance(d, ast.Call) else d
        name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
        if name == "dataclass":
            return True
    return False


def _dataclass_fields(node: ast.ClassDef) -> tuple[int, bool]:
    """(init fields, whether all have defaults) of a dataclass body (``init=False`` and
    ``ClassVar`` fields left out)."""
    count, defaults = 0, True
    for item in node.body:
        if not isinstance(item, ast.AnnAssign) or not isinstance(item.target, ast.Name):
            continue
        if "ClassVar" in ast.unparse(item.annotation):
            continue
        value = item.value
        if isinstance(value, ast.Call) and ast.unparse(value.func).endswith("field") and \
                any(k.arg == "init" and isinstance(k.value, ast.Constant) and
                    k.value.value is False for k in value.keywords):
            continue
        count += 1
        defaults &= value is not None
    return count, defaults


def _callables():
    """(qualified name, path:line, code lines, parameters or None when not public)."""
    for module, path in MODULES.items():
        text = path.read_text()
        lines = text.splitlines()
        private_module = any(part.startswith("_") and not part.startswith("__")
                             for part in module.split(".")[1:])

        def visit(node, scope, public, in_class):
            for child in ast.iter_child_nodes(node):
                if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    name = f"{scope}.{child.name}"
                    is_public = public and (not child.name.startswith("_")
                                            or child.name == "__init__")
                    yield (name, f"{path.relative_to(ROOT.parent)}:{child.lineno}",
                           _code_lines(child, lines),
                           _n_parameters(child.args, in_class) if is_public else None)
                    yield from visit(child, name, False, False)
                elif isinstance(child, ast.ClassDef):
                    name = f"{scope}.{child.name}"
                    is_public = public and not child.name.startswith("_")
                    if is_public and _is_dataclass(child):
                        count, options = _dataclass_fields(child)
                        if options:
                            yield (f"{name}.__init__ (fields)",
                                   f"{path.relative_to(ROOT.parent)}:{child.lineno}", 0, count)
                    yield from visit(child, name, is_public, True)
                else:
                    yield from visit(child, scope, public, in_class)

        yield from visit(ast.parse(text, filename=str(path)), module, not private_module, False)


CALLABLES = list(_callables())


def test_the_callables_are_found():
    names = {name for name, *_ in CALLABLES}
    assert f"{PACKAGE}.extract.colors.extract_colors" in names
    assert f"{PACKAGE}.calibrate.calibrator.ColorFractionCalibrator.__init__" in names
    assert f"{PACKAGE}.fit.options.FitOptions.__init__ (fields)" in names
    assert len(CALLABLES) > 500


def test_no_function_is_longer_than_the_limit():
    long = [f"{where} {name}: {n} lines" for name, where, n, _ in CALLABLES
            if n > MAX_FUNCTION_LINES]
    assert long == [], f"functions over {MAX_FUNCTION_LINES} lines of code: {long}"


def test_no_public_callable_has_more_parameters_than_the_limit():
    wide = [f"{where} {name}: {k} parameters" for name, where, _, k in CALLABLES
            if k is not None and k > MAX_PARAMETERS and name not in EXEMPT_CALLABLES]
    assert wide == [], f"public callables over {MAX_PARAMETERS} parameters: {wide}"


def test_the_exemptions_are_still_needed():
    """An exempt callable that shrank below the limit loses its exemption."""
    width = {name: k for name, _, _, k in CALLABLES}
    for name in EXEMPT_CALLABLES:
        assert width.get(name, 0) > MAX_PARAMETERS, f"{name} no longer needs its exemption"


def test_the_size_checks_would_fail_on_an_oversized_callable(tmp_path):
    source = ("def wide(a, b, c, d, e, f, g, h, i, j, k, l, m):\n"
              '    """Doc\n\n    lines.\n    """\n' + "    x = 1\n" * 121)
    tree = ast.parse(source)
    node = tree.body[0]
    assert _n_parameters(node.args, method=False) == 13
    assert _code_lines(node, source.splitlines()) == 122
    method = ast.parse("class A:\n    def f(self, *args, **kw):\n        pass\n").body[0].body[0]
    assert _n_parameters(method.args, method=True) == 2
    options = ast.parse("@dataclasses.dataclass(frozen=True)\nclass O:\n    a: int = 1\n"
                        "    b: int = dataclasses.field(default=2, init=False)\n").body[0]
    assert _is_dataclass(options) and _dataclass_fields(options) == (1, True)
