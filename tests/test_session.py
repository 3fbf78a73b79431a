"""The Station state machine on the simulated station."""

import dataclasses
import threading

import pytest

from smartpack.session import AWAIT_ITEM, CAMERA_LOST, NO_PLACEMENT, PLANNED, Station
from smartpack.sources.base import SourceError
from smartpack.sources.sim import CatalogItem, SimSource
from smartpack.station import StationConfig


class FlakySource(SimSource):
    """The simulated station whose container camera can be unplugged."""

    unplugged = False

    def container_frame(self):
        if self.unplugged:
            raise SourceError("no frame for 5 s (unplugged?)")
        return super().container_frame()


@pytest.fixture()
def station():
    cfg = StationConfig()
    return Station(cfg, FlakySource(cfg, rng=5))


def test_cycle_confirm_skip_undo_new_container(station):
    st = station.start()
    assert st.phase == PLANNED and st.step == 0 and st.placement and st.heightmap is not None
    first = st.placement
    st = station.confirm(0)
    assert st.step == 1 and len(st.placed) == 1 and st.occupancy > 0
    assert len(station.source.world.boxes) == 1  # the simulated operator placed it
    assert st.placed[0].x_m == pytest.approx(first.x_m)
    item_before = st.item_name
    st = station.skip()
    assert st.step == 1 and st.phase == PLANNED and "skipped" in st.message and item_before in st.message
    st = station.undo()
    assert st.placed == () and station.source.world.boxes == [] and st.history == ()
    assert station.undo().message == "nothing to undo in this container"
    station.confirm(station.state().step)
    st = station.new_container()
    assert st.container == 2 and st.placed == () and station.source.world.boxes == [] and st.phase == PLANNED


def test_a_step_is_confirmed_once(station):
    st = station.start()
    results = []
    threads = [threading.Thread(target=lambda: results.append(station.confirm(st.step))) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert station.state().step == 1
    assert len(station.state().placed) == 1
    assert sum("not awaiting confirmation" in r.message for r in results) == 3


def test_lost_camera_then_retry(station):
    station.start()
    station.source.unplugged = True
    st = station.confirm(0)
    assert st.phase == CAMERA_LOST and "container camera" in st.message
    assert station.confirm(st.step).message.startswith("step 1 is not awaiting")
    station.source.unplugged = False
    st = station.retry()
    assert st.phase == PLANNED


def test_item_that_fits_nowhere(station):
    cfg = station.config
    big = CatalogItem("pallet-sized tray", 0.55, 0.35, 0.29)
    st = Station(cfg, SimSource(cfg, rng=1, items=[big])).start()
    assert st.phase == PLANNED
    station2 = Station(cfg, SimSource(cfg, rng=1, items=[big]))
    station2.start()
    st = station2.confirm(0)  # a second one does not fit next to or on the first
    assert st.phase == NO_PLACEMENT and "no feasible placement" in st.message
    assert station2.new_container().phase == PLANNED


def test_no_item_held(station):
    station.start()
    station.source.held = None  # the picker lets go
    st = station.retry()
    assert st.phase == AWAIT_ITEM and st.measurement.code == -2 and st.placement is None


def test_confirm_refused_without_a_plan():
    cfg = dataclasses.replace(StationConfig())
    st = Station(cfg, SimSource(cfg, rng=2))
    assert "not awaiting confirmation" in st.confirm(0).message
