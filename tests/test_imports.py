"""The library's layers: what importing a module loads.

``smartpack/`` imports neither viser nor ``app`` (app builds on the library), and no module of it
imports itself through others (grimp's import graph counts the imports inside functions too). The
configuration, the measurement, the sources and the recorder sit below the planners: importing
them must not load ``smartpack.planning`` (every planner) nor SciPy's optimiser (``de``'s).
"""

from __future__ import annotations

import subprocess
import sys

import grimp
import pytest

from smartpack.planner_names import PLANNER_NAMES, check_planner_name
from smartpack.planning import PLANNERS, get_planner

BELOW_THE_PLANNERS = [
    "smartpack.station",
    "smartpack.measure",
    "smartpack.calibration",
    "smartpack.recording",
    "smartpack.sources",
    "smartpack.sources.sim",
    "smartpack.sources.playback",
    "smartpack.sources.realsense",
]


def test_the_planner_names_are_the_planners():
    assert PLANNER_NAMES == tuple(PLANNERS)
    for name in PLANNER_NAMES:
        assert check_planner_name(name) == name and get_planner(name) is PLANNERS[name]


def test_an_unknown_planner_name_says_which_there_are():
    with pytest.raises(ValueError, match="unknown planner 'foo' \\(expected one of: smart, exact, de,"):
        check_planner_name("foo")
    with pytest.raises(ValueError, match="unknown planner ''"):
        check_planner_name("")


@pytest.mark.parametrize("module", BELOW_THE_PLANNERS)
def test_a_module_below_the_planners_loads_neither_them_nor_the_optimiser(module):
    code = (f"import sys, {module}; "
            "print(' '.join(m for m in sys.modules if m.startswith(('smartpack.planning', 'scipy.optimize'))))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert proc.stdout.split() == [], f"import {module} loads {proc.stdout.split()}"


def test_the_library_imports_neither_viser_nor_the_app():
    graph = grimp.build_graph("smartpack", "app", include_external_packages=True)
    for outside in ("viser", "app"):
        chains = graph.find_shortest_chains(importer="smartpack", imported=outside, as_packages=True)
        assert not chains, f"smartpack imports {outside}: {sorted(' -> '.join(c) for c in chains)}"


def test_the_library_has_no_import_cycle():
    graph = grimp.build_graph("smartpack")
    cycles = set()
    for module in graph.modules:
        for imported in graph.find_modules_directly_imported_by(module):
            back = graph.find_shortest_chain(importer=imported, imported=module)
            if back:
                cycles.add(" -> ".join((module, *back)))
    assert not cycles, f"import cycles: {sorted(cycles)}"


def test_no_test_file_imports_another():
    """Shared test code lives in tests/helpers.py, tests/ros1_bag.py and the conftest fixtures."""
    import ast
    from pathlib import Path

    tests = Path(__file__).resolve().parent
    found = []
    for path in sorted(tests.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            for name in names:
                last = name.rsplit(".", 1)[-1]
                if last.startswith("test_") or last == "conftest":
                    found.append(f"{path.relative_to(tests)} imports {'.' * getattr(node, 'level', 0)}{name}")
    assert not found, found
