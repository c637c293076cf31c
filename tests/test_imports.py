"""The layers' imports, read with `ast` (every import statement: at module level, inside a
function, under `if TYPE_CHECKING`): service/ never imports web/, and no cycle of imports,
within sim/, service/ or web/ or across them. And their size: no module of sim/, service/
or web/ over MAX_LINES lines, no function or method there over MAX_FUNCTION_LINES lines, no
class there with more than MAX_METHODS methods. And their types: fewer than
MAX_ANY uses of `Any` in service/ (imports not counted)."""

from __future__ import annotations

import ast
from collections.abc import Iterable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("sim", "service", "web")
SIZED = ("sim", "service", "web")  # the packages held to the size rules below
MAX_LINES = 500  # lines of one module
MAX_METHODS = 25  # methods of one class (properties and dunders count: every def in its body)
MAX_FUNCTION_LINES = 80  # lines of one function or method, from its `def` to its last line
MAX_ANY = 40  # uses of `Any` in all of service/ (issue 23): the count stays below it


def modules(root: Path, packages: Iterable[str] = PACKAGES) -> dict[str, Path]:
    """Every module of `packages` under `root`, by dotted name (a package by its own)."""
    found: dict[str, Path] = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


def import_graph(found: dict[str, Path]) -> dict[str, set[str]]:
    """module -> the modules of `found` it imports anywhere in its text."""

    def known(name: str) -> str | None:
        while name and name not in found:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for name, path in found.items():
        package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        targets: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets.update(t for a in node.names if (t := known(a.name)))
            elif isinstance(node, ast.ImportFrom):
                base = package[: len(package) - node.level + 1] if node.level else []
                module = ".".join([*base, *([node.module] if node.module else [])])
                # `from a import b`: b may be the module a.b, else a name of a
                targets.update(t for a in node.names if (t := known(f"{module}.{a.name}")))
        targets.discard(name)
        graph[name] = targets
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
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


def test_every_kind_of_import_statement_is_read(tmp_path: Path) -> None:
    (tmp_path / "service" / "api").mkdir(parents=True)
    (tmp_path / "web").mkdir()
    for init in ("service", "service/api", "web"):
        (tmp_path / init / "__init__.py").write_text("")
    (tmp_path / "web" / "a.py").write_text("from . import b\n")
    (tmp_path / "web" / "b.py").write_text("def f():\n    import web.a\n")
    (tmp_path / "service" / "api" / "x.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from web.a import f\n"
    )
    (tmp_path / "service" / "y.py").write_text("def g():\n    from ..web import b\n")
    (tmp_path / "service" / "z.py").write_text("from .api import x\nimport web\n")
    graph = import_graph(modules(tmp_path, ("service", "web")))
    assert graph["service.api.x"] == {"web.a"}
    assert graph["service.z"] == {"service.api.x", "web"}
    assert graph["web.a"] == {"web.b"} and graph["web.b"] == {"web.a"}
    assert cycles(graph) == [["web.a", "web.b"]]


def test_service_never_imports_web() -> None:
    graph = import_graph(modules(ROOT))
    into_web = sorted(
        f"{src} imports {dst}"
        for src, dsts in graph.items()
        if src.split(".")[0] == "service"
        for dst in dsts
        if dst.split(".")[0] == "web"
    )
    assert into_web == [], "service/ must not import web/ (the CLI passes the dashboard in)"


def test_the_dashboards_modules_import_one_another_without_a_cycle() -> None:
    graph = import_graph(modules(ROOT, ("web",)))
    assert len(graph) > 10  # every module of web/ was read
    assert cycles(graph) == []


def test_the_services_modules_import_one_another_without_a_cycle() -> None:
    graph = import_graph(modules(ROOT, ("service",)))
    assert len(graph) > 100  # every module of service/ was read
    assert cycles(graph) == []


def test_the_simulations_modules_import_one_another_without_a_cycle() -> None:
    graph = import_graph(modules(ROOT, ("sim",)))
    assert len(graph) > 30  # every module of sim/ was read
    assert cycles(graph) == []


def test_no_cycle_runs_across_the_packages() -> None:
    assert cycles(import_graph(modules(ROOT))) == []


def long_modules(found: dict[str, Path], max_lines: int = MAX_LINES) -> dict[str, int]:
    """The modules of `found` with more than `max_lines` lines, and their line counts."""
    counts = {name: len(path.read_text().splitlines()) for name, path in found.items()}
    return {name: n for name, n in counts.items() if n > max_lines}


def big_classes(found: dict[str, Path], max_methods: int = MAX_METHODS) -> dict[str, int]:
    """`module.Class` -> its methods (every def in the class's own body), for the classes of
    `found` (nested ones too) with more than `max_methods`."""
    out: dict[str, int] = {}
    for name, path in found.items():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ClassDef):
                n = sum(isinstance(b, ast.FunctionDef | ast.AsyncFunctionDef) for b in node.body)
                if n > max_methods:
                    out[f"{name}.{node.name}"] = n
    return out


def test_the_size_rules_count_lines_and_methods(tmp_path: Path) -> None:
    (tmp_path / "web").mkdir()
    (tmp_path / "web" / "__init__.py").write_text("")
    (tmp_path / "web" / "long.py").write_text("x = 1\n" * 30)
    (tmp_path / "web" / "short.py").write_text("x = 1\n" * 29)
    methods = "".join(f"    def m{i}(self) -> None: ...\n" for i in range(3))
    (tmp_path / "web" / "big.py").write_text(
        f"class Big:\n{methods}    @property\n    async def p(self) -> int: ...\n"
        f"class Small:\n{methods}    class Inner:\n{methods.replace('    ', '        ')}"
    )
    found = modules(tmp_path, ("web",))
    assert long_modules(found, max_lines=29) == {"web.long": 30}
    assert big_classes(found, max_methods=3) == {"web.big.Big": 4}
    assert big_classes(found, max_methods=2) == {
        "web.big.Big": 4,
        "web.big.Small": 3,
        "web.big.Inner": 3,
    }


def test_no_module_of_sim_service_and_web_is_over_500_lines() -> None:
    found = modules(ROOT, SIZED)
    assert len(found) > 150
    assert long_modules(found) == {}, "split the module by concept"


def test_no_class_of_sim_service_and_web_has_over_25_methods() -> None:
    assert big_classes(modules(ROOT, SIZED)) == {}, "split the class by concept"


def long_functions(found: dict[str, Path], max_lines: int = MAX_FUNCTION_LINES) -> dict[str, int]:
    """`module.qualified.name` -> its lines, from its `def` (its decorators not counted) to
    its last line, for the functions and methods of `found` (nested ones too) with more
    than `max_lines`."""
    out: dict[str, int] = {}

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            name = prefix
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                name = f"{prefix}.{child.name}"
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                assert child.end_lineno is not None
                n = child.end_lineno - child.lineno + 1
                if n > max_lines:
                    out[name] = n
            visit(child, name)

    for module, path in found.items():
        visit(ast.parse(path.read_text(), str(path)), module)
    return out


def test_the_function_rule_counts_from_the_def_to_the_last_line(tmp_path: Path) -> None:
    (tmp_path / "web").mkdir()
    (tmp_path / "web" / "__init__.py").write_text("")
    body = "    x = 1\n" * 3
    (tmp_path / "web" / "f.py").write_text(
        f"@decorator\n@another\ndef four():\n{body}"  # 1 + 3 lines
        f"async def short():\n{body[:-10]}"  # 1 + 2 lines
        "class C:\n"
        f"    def method(self):\n{body.replace('    ', '        ')}"
        "        def inner():\n"
        "            return [\n                1,\n            ]\n"  # 4 lines, nested
        "        return inner\n"  # method: 1 + 3 + 4 + 1 lines
    )
    found = modules(tmp_path, ("web",))
    assert long_functions(found, max_lines=4) == {"web.f.C.method": 9}
    assert long_functions(found, max_lines=3) == {
        "web.f.four": 4,
        "web.f.C.method": 9,
        "web.f.C.method.inner": 4,
    }
    assert long_functions(found, max_lines=9) == {}


def test_no_function_of_sim_service_and_web_is_over_80_lines() -> None:
    found = modules(ROOT, SIZED)
    assert len(found) > 150
    assert long_functions(found) == {}, "split the function by concept"


def _is_any(node: ast.AST) -> bool:
    return (isinstance(node, ast.Name) and node.id == "Any") or (
        isinstance(node, ast.Attribute) and node.attr == "Any"
    )


def _type_strings(tree: ast.AST) -> Iterable[str]:
    """The strings of `tree` that stand for types: in an annotation, in a subscript
    (`list["Any"]`), or as the first argument of `cast`."""
    holders: list[ast.AST] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.arg | ast.AnnAssign) and node.annotation is not None:
            holders.append(node.annotation)
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.returns:
            holders.append(node.returns)
        elif isinstance(node, ast.Subscript):
            holders.append(node.slice)
        elif isinstance(node, ast.Call) and node.args:
            func = node.func
            if (isinstance(func, ast.Name) and func.id == "cast") or (
                isinstance(func, ast.Attribute) and func.attr == "cast"
            ):
                holders.append(node.args[0])
    strings = {  # by node: a string in a subscript of an annotation is held twice
        id(inner): inner.value
        for holder in holders
        for inner in ast.walk(holder)
        if isinstance(inner, ast.Constant) and isinstance(inner.value, str)
    }
    return strings.values()


def any_count(tree: ast.AST) -> int:
    """The uses of the name `Any` in `tree` (`Any`, `typing.Any`, `t.Any`), those inside
    string annotations too; an import of it is not a use."""
    n = sum(_is_any(node) for node in ast.walk(tree))
    for text in _type_strings(tree):
        try:
            inner = ast.parse(text.strip(), mode="eval")
        except SyntaxError:
            continue
        n += any_count(inner)
    return n


def any_uses(found: dict[str, Path]) -> dict[str, int]:
    """module -> its uses of `Any`, for the modules of `found` that have any."""
    counts = {name: any_count(ast.parse(p.read_text(), str(p))) for name, p in found.items()}
    return {name: n for name, n in counts.items() if n}


def test_the_any_counter_counts_uses_not_imports(tmp_path: Path) -> None:
    (tmp_path / "service").mkdir()
    (tmp_path / "service" / "__init__.py").write_text("")
    (tmp_path / "service" / "a.py").write_text(
        "from typing import Any\nimport typing\nimport typing as t\n"
        "def f(x: Any, y: typing.Any) -> t.Any: ...\n"
        'z: "dict[str, Any]" = {}\n'
        'w: list["Any"] = []\n'
        'v = cast("Any", 1)\n'
        'doc = "Any robot: Any"\n'
        'msg = "Any"\n'
    )
    (tmp_path / "service" / "b.py").write_text("from typing import Any, cast\nx: object = 1\n")
    (tmp_path / "service" / "c.py").write_text("Anything = 1\nAny_ = Anything\nmax(Any_)\n")
    assert any_uses(modules(tmp_path, ("service",))) == {"service.a": 6}


def test_service_uses_any_fewer_than_40_times() -> None:
    found = modules(ROOT, ("service",))
    assert len(found) > 100  # every module of service/ was read
    uses = any_uses(found)
    assert sum(uses.values()) < MAX_ANY, (
        f"{sum(uses.values())} uses of Any in service/, by module {uses}: give the values their "
        "types (a model, a TypedDict, a protocol, object, service.jsontypes.JSONValue)"
    )
