"""The Station state machine on the simulated station."""

import dataclasses
import threading

import pytest

from smartpack.session import AWAIT_ITEM, CAMERA_LOST, MISPLACED, NO_PLACEMENT, PLANNED, Station
from smartpack.sources.sim import CatalogItem, SimSource
from smartpack.station import StationConfig
from tests.helpers import FlakySource


@pytest.fixture()
def station():
    cfg = StationConfig()
    return Station(cfg, FlakySource(cfg, rng=5))


def test_cycle_confirm_skip_undo_new_container(station):
    st = station.start()
    assert st.phase == PLANNED and st.step == 1 and st.placement and st.heightmap is not None
    first = st.placement
    st = station.confirm(1)
    assert st.step == 2 and len(st.placed) == 1 and st.occupancy > 0
    assert len(station.source.world.boxes) == 1  # the simulated operator placed it
    assert st.placed[0].x_m == pytest.approx(first.x_m)
    item_before = st.item_name
    st = station.skip()
    assert st.step == 3 and st.phase == PLANNED and "skipped" in st.message and item_before in st.message
    st = station.undo()
    assert st.placed == () and station.source.world.boxes == [] and st.history == ()
    st = station.undo()
    assert st.message.startswith("nothing to undo in this container. ") and st.item_name in st.message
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
    assert station.state().step == 2
    assert len(station.state().placed) == 1
    assert sum("not awaiting confirmation" in r.message for r in results) == 3


def test_lost_camera_then_retry(station):
    station.start()
    station.source.unplugged = True
    st = station.confirm(1)
    assert st.phase == CAMERA_LOST and "container camera" in st.message
    assert station.confirm(st.step).message.startswith("step 1 is not awaiting")
    station.source.unplugged = False
    st = station.retry()
    assert st.phase == PLANNED


def test_nothing_is_planned_on_the_view_from_before_the_container_camera_was_lost(station):
    """Skip after a lost container camera once planned the next item on the height map from before
    the last placement: on the very spot of the item just placed, and Confirm accepted it."""
    station.start()
    station.source.unplugged = True
    st = station.confirm(1)
    assert st.phase == CAMERA_LOST and st.heightmap is None and st.placement is None
    for act in (station.skip, station.skip, station.new_container, station.undo, station.retry):
        st = act()
        assert st.phase == CAMERA_LOST and st.placement is None, act.__name__
        assert "is not awaiting confirmation" in station.confirm(st.step).message
    assert len(station.state().placed) == 0  # undo took the first item out; nothing else went in
    station.source.unplugged = False
    st = station.retry()
    assert st.phase == PLANNED and st.heightmap is not None


def test_skip_undo_new_container_pressed_on_an_older_state_change_nothing(station):
    """A double-click on Undo took two items out; two browsers pressing Skip skipped an item nobody saw."""
    station.start()
    station.confirm(1)
    seen = station.confirm(2)
    assert len(seen.placed) == 2
    first = station.undo(seen.version)
    assert len(first.placed) == 1
    for press in (station.undo, station.skip, station.new_container):
        st = press(seen.version)  # the second press of the double-click: the state it was pressed on is gone
        assert st.version == first.version and len(st.placed) == 1 and st.container == 1, press.__name__
    st = station.skip(first.version)
    assert st.version > first.version and "skipped" in st.message
    assert station.undo().placed == ()  # without a version (the CLI's automatic operator): always acts


def test_item_that_fits_nowhere(station):
    cfg = station.config
    big = CatalogItem("pallet-sized tray", 0.55, 0.35, 0.29)
    st = Station(cfg, SimSource(cfg, rng=1, items=[big])).start()
    assert st.phase == PLANNED
    station2 = Station(cfg, SimSource(cfg, rng=1, items=[big]))
    station2.start()
    st = station2.confirm(1)  # a second one does not fit next to or on the first
    if st.phase == MISPLACED:
        # The check sees this crate-filling tray 22 mm off: the floor strip it hides from the camera
        # reaches the back wall, and the fit takes the wall for the strip's end. Accepted as seen.
        st = station2.accept_placement(1)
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


class UntoldSource(SimSource):
    """A simulated station whose source does not know the assortment, like the live cameras."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.goods = ()


def test_the_configured_assortment_is_planned_with_when_the_source_knows_none(tmp_path, monkeypatch):
    from smartpack.planning import PLANNERS
    from smartpack.planning.smart import plan_smart
    from smartpack.recording import SessionRecorder, read_journal

    told_planner = []

    def noting(hm, item, config, rng=None, goods=()):
        told_planner.append([(g.w_m, g.h_m, g.d_m) for g in goods.goods])
        return plan_smart(hm, item, config, rng=rng, goods=goods)

    monkeypatch.setitem(PLANNERS, "noting", noting)
    told = ((0.071, 0.071, 0.235), (0.30, 0.22, 0.06))
    cfg = StationConfig()
    cfg = dataclasses.replace(cfg, planning=dataclasses.replace(cfg.planning, goods_m=told))
    station = Station(cfg, UntoldSource(cfg, rng=5), SessionRecorder(tmp_path, "s", cfg), planner="noting")
    station.start()
    station.confirm(1)
    # Reconfiguring keeps the session's assortment: session_start recorded it, and replay plans with it.
    station.reconfigure(dataclasses.replace(cfg, planning=dataclasses.replace(cfg.planning, goods_m=())))
    station.close()
    start = next(r for r in read_journal(tmp_path / "s" / "journal.jsonl")[0] if r["event"] == "session_start")
    assert start["goods"] == [list(g) for g in told]
    assert len(told_planner) >= 3 and all(goods == list(told) for goods in told_planner)
    # A source that knows its assortment (the simulator's catalog) keeps it.
    sim = SimSource(cfg, rng=5)
    assert Station(cfg, sim).goods == sim.goods
