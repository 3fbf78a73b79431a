"""Shared fixtures: the default station and a simulated picker camera."""

from __future__ import annotations

import numpy as np
import pytest

from smartpack.sim.d435 import SimulatedD435
from smartpack.station import StationConfig


@pytest.fixture(scope="session")
def config() -> StationConfig:
    return StationConfig()


@pytest.fixture()
def picker_camera(config: StationConfig) -> SimulatedD435:
    """The picker D435 (world frame = its camera frame), with a pinned noise seed."""
    return SimulatedD435(config.picker_camera.intrinsics.to_intrinsics(), np.eye(4), rng=1234, serial="SIMPICKER01")
