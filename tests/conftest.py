"""Shared fixtures (the default station, a simulated picker camera) and the fast lane's markers."""

from __future__ import annotations

import inspect
import multiprocessing.process
import subprocess
import sys
import types
from collections.abc import Iterator

import numpy as np
import pytest

from smartpack.sim.d435 import DepthRenderer, SimulatedD435
from smartpack.station import StationConfig


@pytest.fixture(scope="session")
def config() -> StationConfig:
    return StationConfig()


@pytest.fixture()
def picker_camera(config: StationConfig) -> SimulatedD435:
    """The picker D435 (world frame = its camera frame), with a pinned noise seed."""
    return SimulatedD435(config.picker_camera.intrinsics.to_intrinsics(), np.eye(4), rng=1234, serial="SIMPICKER01")


# --- The fast lane (`make check`): markers given by rule, not by hand in each file ---------------
# A test is marked `browser` when it uses the `browser` fixture, `subprocess` when its code, a
# fixture it uses or a helper of tests/ they call refers to subprocess or multiprocessing, and `rendering`
# when they refer to the D435 simulator's renderer (SimulatedD435, the simulated picker, SimSource
# and its subclasses). `make check` deselects these three and `slow`; `make test` runs everything. A test that
# renders or starts a process only inside the library's code is marked by hand; in a run that
# deselects the marker, the tripwire below fails such a test when it is not.
RENDERING_MODULES = ("smartpack.sim.d435", "smartpack.sim.picker", "smartpack.sources.sim")
PROCESS_MODULES = ("subprocess", "multiprocessing", "concurrent.futures.process")


def _referenced(func, seen: set[int]) -> Iterator[object]:
    """The objects ``func``'s code names through its module globals, followed into the helpers and
    classes defined under tests/ (the library's own code is not followed)."""
    codes = [func.__code__]
    while codes:
        code = codes.pop()
        codes += [c for c in code.co_consts if isinstance(c, types.CodeType)]
        for name in code.co_names:  # globals, and the modules a function imports (`import subprocess`)
            value = func.__globals__.get(name, sys.modules.get(name))
            if value is None or id(value) in seen:
                continue
            seen.add(id(value))
            yield value
            if getattr(value, "__module__", "").startswith("tests"):
                if isinstance(value, types.FunctionType):
                    yield from _referenced(value, seen)
                elif isinstance(value, type):
                    for attr in vars(value).values():
                        if isinstance(attr, types.FunctionType):
                            yield from _referenced(attr, seen)


def _from(value: object, modules: tuple[str, ...]) -> bool:
    """``value`` is one of ``modules``, or a function or class (or a subclass) defined in one."""
    if isinstance(value, types.ModuleType):
        return value.__name__ in modules
    classes = value.__mro__ if isinstance(value, type) else (value,)
    return any(isinstance(m := getattr(c, "__module__", None), str) and m in modules for c in classes)


@pytest.fixture(autouse=True)
def _fast_lane_tripwire(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> None:
    """Where ``-m`` deselects ``rendering`` or ``subprocess``, rendering or starting a process fails."""
    markexpr = request.config.getoption("markexpr") or ""

    def tripped(marker: str):
        def trip(*args, **kwargs):
            raise AssertionError(f"{request.node.nodeid} needs the marker `{marker}` (tests/conftest.py)")
        return trip

    if "not rendering" in markexpr:
        monkeypatch.setattr(DepthRenderer, "ideal_depth", tripped("rendering"))
    if "not subprocess" in markexpr:
        monkeypatch.setattr(subprocess.Popen, "__init__", tripped("subprocess"))
        monkeypatch.setattr(multiprocessing.process.BaseProcess, "start", tripped("subprocess"))


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if not isinstance(item, pytest.Function):
            continue
        funcs = [item.function] + [
            d.func for name, defs in item._fixtureinfo.name2fixturedefs.items() for d in defs
            if getattr(d.func, "__module__", "").startswith("tests") and name != "_fast_lane_tripwire"
        ]
        seen: set[int] = set()
        refs = [r for f in funcs for r in _referenced(inspect.unwrap(f), seen)]
        if "browser" in item.fixturenames:
            item.add_marker(pytest.mark.browser)
        if any(_from(r, PROCESS_MODULES) for r in refs):
            item.add_marker(pytest.mark.subprocess)
        if any(_from(r, RENDERING_MODULES) for r in refs):
            item.add_marker(pytest.mark.rendering)
