"""attlog's layers, from its own source: every import statement of the package (read with ast,
those inside functions and under TYPE_CHECKING too) against the rules the modules promise
(docs: ../shared/design/ARCHITECTURE.md, "Imports flow one way").

* bottom: types, errors, conventions, geometry, timebase, atomic import only numpy, the
  standard library and one another;
* io imports nothing from estimation, report, the pipeline or the application modules (cli,
  api, batch, settings...), and of calibration only the sensor models that turn counts into SI
  (device_profile, models), which import only the bottom layer;
* estimation and calibration import nothing from io, report, the pipeline or the application
  modules, and never pandas, matplotlib or mcap;
* report imports nothing from io;
* the modules' top-level imports form no circle.
"""
from __future__ import annotations

import ast
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "attlog"

BOTTOM = ("attlog.types", "attlog.errors", "attlog.conventions", "attlog.geometry", "attlog.timebase",
          "attlog.atomic")
#: Modules above the pipeline, which compose it for people and scripts.
APPLICATION = ("attlog.cli", "attlog.api", "attlog.batch", "attlog.settings", "attlog.info", "attlog.compare",
               "attlog.paper_figures", "attlog.progress", "attlog.interrupt")
#: What turns counts into SI: shared by io (raw logs read with a profile) and calibration.
SENSOR_MODELS = ("attlog.calibration.device_profile", "attlog.calibration.models")
#: Helpers the sensor models may use besides the bottom layer.
SHARED_HELPERS = ("attlog.toml_file",)


@dataclass(frozen=True)
class Import:
    module: str  # the importing module
    target: str  # the imported module (the deepest one that exists), or a third-party name
    line: int
    top: bool  # executed when the module is imported (not in a function, not TYPE_CHECKING only)


def _name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _resolve(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = module.split(".")
    if not is_package:
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _deepest(name: str) -> str:
    """The deepest attlog module a dotted name refers to (a name imported from it is cut off)."""
    while name not in MODULES and "." in name:
        name = name.rsplit(".", 1)[0]
    return name


def _imports_of(module: str) -> Iterator[Import]:
    path = MODULES[module]
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    is_package = path.name == "__init__.py"

    def visit(node: ast.AST, top: bool) -> Iterator[Import]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                yield from visit(child, False)
            elif isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                for c in child.body:
                    yield from visit(ast.Module(body=[c], type_ignores=[]), False)
                for c in child.orelse:
                    yield from visit(ast.Module(body=[c], type_ignores=[]), top)
            elif isinstance(child, ast.Import):
                for a in child.names:
                    yield Import(module, _deepest(a.name) if a.name.startswith("attlog") else a.name,
                                 child.lineno, top)
            elif isinstance(child, ast.ImportFrom):
                base = _resolve(module, is_package, child)
                for a in child.names:
                    full = f"{base}.{a.name}" if base else a.name
                    target = _deepest(full) if base.startswith("attlog") else base
                    yield Import(module, target, child.lineno, top)
            else:
                yield from visit(child, top)

    yield from visit(tree, True)


IMPORTS = [imp for m in MODULES for imp in _imports_of(m)]


def _under(name: str, prefixes: tuple[str, ...] | str) -> bool:
    prefixes = (prefixes,) if isinstance(prefixes, str) else prefixes
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def _violations(importers: tuple[str, ...], forbidden, allowed: tuple[str, ...] = ()) -> list[str]:
    return [f"{i.module}:{i.line} imports {i.target}" for i in IMPORTS
            if _under(i.module, importers) and not _under(i.target, allowed) and forbidden(i.target)]


def test_the_package_is_parsed():
    assert {"attlog.io.readers", "attlog.pipeline.compose", "attlog.geometry.quaternion"} <= set(MODULES)
    assert any(not i.top for i in IMPORTS) and any(i.top for i in IMPORTS)


def test_the_bottom_layer_imports_only_numpy_the_standard_library_and_itself():
    def above(target: str) -> bool:
        if target.startswith("attlog"):
            return not _under(target, BOTTOM) and target != "attlog"
        root = target.split(".")[0]
        return root != "numpy" and root not in sys.stdlib_module_names and root != "__future__"

    assert _violations(BOTTOM, above) == []


def test_io_imports_no_estimation_report_pipeline_or_calibration_fitting():
    def above(target: str) -> bool:
        return _under(target, ("attlog.estimation", "attlog.report", "attlog.pipeline", "attlog.simulation",
                               "attlog.calibration", *APPLICATION))

    assert _violations(("attlog.io",), above, allowed=SENSOR_MODELS) == []


def test_the_sensor_models_io_uses_import_only_the_bottom_layer():
    def above(target: str) -> bool:
        return target.startswith("attlog") and not _under(target, (*BOTTOM, *SENSOR_MODELS, *SHARED_HELPERS))

    assert _violations(SENSOR_MODELS, above) == []


@pytest.mark.parametrize("layer", ["attlog.estimation", "attlog.calibration"])
def test_estimation_and_calibration_import_no_io_report_pipeline_cli_nor_dataframes_plots_or_mcap(layer):
    def above(target: str) -> bool:
        return (_under(target, ("attlog.io", "attlog.report", "attlog.pipeline", *APPLICATION))
                or target.split(".")[0] in ("pandas", "matplotlib", "mcap", "mcap_ros2", "mcap_protobuf"))

    assert _violations((layer,), above) == []


def test_report_imports_no_io():
    assert _violations(("attlog.report",), lambda t: _under(t, "attlog.io")) == []


def _graph() -> dict[str, set[str]]:
    """Module → the attlog modules importing it runs (top-level imports, and the packages a
    submodule import initialises that the importer is not itself inside)."""
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for i in IMPORTS:
        if not i.top or not i.target.startswith("attlog") or i.target not in MODULES:
            continue
        parts = i.target.split(".")
        for k in range(1, len(parts) + 1):
            t = ".".join(parts[:k])
            if t in MODULES and t != i.module and not _under(i.module, t):
                graph[i.module].add(t)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def connect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            part = []
            while True:
                w = stack.pop()
                on.discard(w)
                part.append(w)
                if w == v:
                    break
            if len(part) > 1:
                out.append(sorted(part))

    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(max(limit, 10 * len(graph)))
    try:
        for v in sorted(graph):
            if v not in index:
                connect(v)
    finally:
        sys.setrecursionlimit(limit)
    return out


def test_top_level_imports_form_no_circle():
    assert _cycles(_graph()) == []


def test_the_circle_finder_finds_one():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
