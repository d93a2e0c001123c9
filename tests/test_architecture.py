"""The house's import rules: reading and analysing results never needs Warp, and only the
scheduler (warpgran.ensemble) imports MPI. Each check runs in a fresh interpreter, so modules
imported by other tests cannot hide an import."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "warpgran"


def _imported_after(stmt: str) -> set[str]:
    code = f"import sys; {stmt}; print(' '.join(sorted(sys.modules)))"
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    return set(p.stdout.split())


@pytest.mark.parametrize("module", ["schema", "statistics", "io", "checkpoint", "output_files", "provenance", "units",
                                    "analysis", "long_range", "config", "limits", "sweep"])
def test_result_side_never_imports_warp(module):
    mods = _imported_after(f"import warpgran.{module}")
    assert "warp" not in mods, f"warpgran.{module} imports warp"
    assert "mpi4py" not in mods


def test_only_the_scheduler_imports_mpi4py():
    # the import statements of every module (the scheduler imports mpi4py lazily, in get_comm)
    import re

    stmt = re.compile(r"^\s*(import mpi4py|from mpi4py)", re.M)
    offenders = [p.name for p in PACKAGE.glob("*.py") if p.name != "scheduler.py" and stmt.search(p.read_text())]
    assert not offenders, f"modules other than the scheduler import mpi4py: {offenders}"
    assert stmt.search((PACKAGE / "scheduler.py").read_text())


def test_the_simulation_never_imports_mpi_or_plotting():
    mods = _imported_after("import warpgran.simulation, warpgran.observables")
    assert "mpi4py" not in mods and "matplotlib" not in mods


def test_analysis_never_imports_plotting():
    # analysis.paper_numbers computes what plot.render draws: the numbers need no matplotlib
    mods = _imported_after("import warpgran.analysis")
    assert "matplotlib" not in mods and "warp" not in mods


def test_no_module_is_over_600_lines_and_each_says_what_it_is():
    # issue 18's bound: a module longer than this has usually taken on a second job; and each
    # module opens with a docstring whose first line says what it is
    import ast

    for path in sorted((ROOT / "warpgran").rglob("*.py")):
        text = path.read_text()
        assert text.count("\n") <= 600, f"{path.relative_to(ROOT)}: {text.count(chr(10))} lines"
        doc = ast.get_docstring(ast.parse(text))
        assert doc and doc.splitlines()[0].strip(), f"{path.relative_to(ROOT)}: no module docstring"
