"""The house's rules (docs/architecture.md): five layers, each a folder, importing downwards only
(tools -> ensemble -> measure -> engine -> config); no circle in the import graph, lazy imports
included; reading and analysing results never needs Warp; only the scheduler imports MPI; no
module over 500 lines and no function over 80; no re-export kept for an old home.

The import graph is read from the source (every ``import`` statement, at the top of a module or
inside a function); the Warp and MPI rules also run each import in a fresh interpreter, so that
modules imported by other tests cannot hide one."""

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "warpgran"
#: the layers, from the ground floor up; a module may import its own layer and those below
LAYERS = ("config", "engine", "measure", "ensemble", "tools")
#: issue 31's bounds: a longer module has usually taken on a second job, a longer function a
#: second step
MAX_MODULE_LINES, MAX_FUNCTION_LINES = 500, 80


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _imports(name: str) -> set[str]:
    """The warpgran modules that module ``name`` imports anywhere in its text ("from pkg import
    sub" counts as importing the submodule)."""
    path = MODULES[name]
    base = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                up = base[:len(base) - node.level + 1]
                src = ".".join(up + ([node.module] if node.module else []))
            else:
                src = node.module or ""
            if not src.startswith("warpgran"):
                continue
            for alias in node.names:
                if (src, alias.name) == ("warpgran", "__version__"):
                    continue  # the release's version string, the package face's one constant
                sub = f"{src}.{alias.name}"
                found.add(sub if sub in MODULES else src)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith("warpgran"))
    found.discard(name)
    return {m for m in found if m in MODULES}


GRAPH = {name: _imports(name) for name in MODULES}


def _layer(name: str) -> int | None:
    """The layer of a module; None for the package's face and the entry points (``__main__``:
    ``python -m warpgran``, ``python -m warpgran.ensemble``), which stand above every layer."""
    parts = name.split(".")
    if parts[-1] == "__main__":
        return None
    return LAYERS.index(parts[1]) if len(parts) > 1 and parts[1] in LAYERS else None


def test_every_module_lives_in_a_layer():
    # the package's own face (__init__: the public names, loaded lazily) and `python -m warpgran`
    # are the only modules outside the five folders
    outside = sorted(n for n in MODULES if len(n.split(".")) < 2 or n.split(".")[1] not in LAYERS)
    assert outside == ["warpgran", "warpgran.__main__"], outside


def test_only_entry_points_import_them():
    # nothing inside a layer imports an entry point or the package's face (its version string,
    # ``from .. import __version__``, is not counted as an import of the face)
    bad = [f"{a} -> {b}" for a, targets in GRAPH.items() for b in targets
           if _layer(a) is not None and (b.endswith(".__main__") or b == "warpgran")]
    assert not bad, bad


def test_no_import_runs_up_a_layer():
    up = [f"{a} -> {b}" for a, targets in GRAPH.items() for b in targets
          if _layer(a) is not None and _layer(b) is not None and _layer(b) > _layer(a)]
    assert not up, "imports that run up a layer: " + "; ".join(sorted(up))


def test_no_circle_in_the_import_graph():
    # depth-first search for a back edge, lazy imports included
    state, circles = {}, []

    def visit(node, path):
        state[node] = "open"
        for nxt in sorted(GRAPH[node]):
            if state.get(nxt) == "open":
                circles.append(" -> ".join(path[path.index(nxt):] + [nxt]))
            elif nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = "done"

    for name in sorted(GRAPH):
        if name not in state:
            visit(name, [name])
    assert not circles, "import circles: " + "; ".join(circles)


def test_analysis_reads_only_the_result_side():
    # measure.analysis works from result arrays: it may import its own modules, the schema and
    # the statistics, and the config, never the accumulators (Warp) or anything above
    allowed = ("warpgran.measure.analysis", "warpgran.measure.schema", "warpgran.measure.statistics",
               "warpgran.config")
    bad = [f"{a} -> {b}" for a, targets in GRAPH.items() if a.startswith("warpgran.measure.analysis")
           for b in targets if not b.startswith(allowed)]
    assert not bad, bad


def test_the_layer_folders_say_what_they_hold_and_import_nothing_themselves():
    # a layer's __init__ is a paragraph (what it holds, what it may import); importing one never
    # loads Warp, so `import warpgran.ensemble.io` stays light. warpgran.config's face hands on
    # the config's public names, which are Warp-free
    for layer in LAYERS:
        path = PACKAGE / layer / "__init__.py"
        tree = ast.parse(path.read_text())
        doc = ast.get_docstring(tree)
        assert doc and len(doc.split()) > 30, f"{path.relative_to(ROOT)}: no paragraph"
        if layer != "config":
            assert all(isinstance(n, ast.Expr) for n in tree.body), f"{layer}/__init__.py imports"


def _imported_after(stmt: str) -> set[str]:
    code = f"import sys; {stmt}; print(' '.join(sorted(sys.modules)))"
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    return set(p.stdout.split())


@pytest.mark.parametrize("module", ["config", "measure.schema", "measure.statistics", "measure.units",
                                    "measure.analysis", "ensemble.io", "ensemble.checkpoint",
                                    "ensemble.output_files", "ensemble.provenance", "ensemble.sweep"])
def test_result_side_never_imports_warp(module):
    mods = _imported_after(f"import warpgran.{module}")
    assert "warp" not in mods, f"warpgran.{module} imports warp"
    assert "mpi4py" not in mods


def test_only_the_scheduler_imports_mpi4py():
    # the import statements of every module (the scheduler imports mpi4py lazily, in get_comm)
    stmt = re.compile(r"^\s*(import mpi4py|from mpi4py)", re.M)
    offenders = [n for n, p in MODULES.items() if n != "warpgran.ensemble.scheduler" and stmt.search(p.read_text())]
    assert not offenders, f"modules other than the scheduler import mpi4py: {offenders}"
    assert stmt.search(MODULES["warpgran.ensemble.scheduler"].read_text())


def test_the_engine_and_measurement_never_import_mpi_or_plotting():
    mods = _imported_after("import warpgran.engine.simulation, warpgran.measure.observables")
    assert "mpi4py" not in mods and "matplotlib" not in mods
    mods = _imported_after("import warpgran.measure.analysis")
    assert "matplotlib" not in mods and "warp" not in mods


def test_modules_and_functions_are_short_and_say_what_they_are():
    long_modules, long_functions = [], []
    for name, path in MODULES.items():
        text = path.read_text()
        tree = ast.parse(text)
        doc = ast.get_docstring(tree)
        assert doc and doc.splitlines()[0].strip(), f"{name}: no module docstring"
        if text.count("\n") > MAX_MODULE_LINES:
            long_modules.append(f"{name} ({text.count(chr(10))})")
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long_functions.append(f"{name}.{node.name} ({n})")
    assert not long_modules, f"modules over {MAX_MODULE_LINES} lines: {long_modules}"
    assert not long_functions, f"functions over {MAX_FUNCTION_LINES} lines: {long_functions}"


def test_no_re_export_for_an_old_home():
    # a name is imported where it is defined; only a package's face (__init__) hands names on
    shims = [n for n, p in MODULES.items() if p.name != "__init__.py" and "noqa: F401" in p.read_text()]
    assert not shims, shims
