"""Auto-confirm on the simulated station: the station confirms by itself once the item is seen in
place, nothing else is over the crate and the scene has been still for ``still_s``; never when off,
when nothing was put in, or while a hand is over the crate."""

from __future__ import annotations

import dataclasses
import time

from smartpack.recording import SessionRecorder, read_journal
from smartpack.replay import replay_session
from smartpack.session import PLANNED, Station
from smartpack.sim.world import PlacedBox
from smartpack.sources.sim import SimSource
from smartpack.station import StationConfig


def station_with(auto: bool, tmp_path, name: str = "auto"):
    cfg = StationConfig()
    cfg = dataclasses.replace(cfg, placement_check=dataclasses.replace(cfg.placement_check, auto_confirm=auto,
                                                                       still_s=1.0))
    source = SimSource(cfg, rng=4)
    station = Station(cfg, source, SessionRecorder(tmp_path, name, cfg))
    state = station.start()
    assert state.phase == PLANNED
    return station, source, state


def watch(station, source, t0: float, t1: float, dt: float = 0.25):
    """Streamed container frames from ``t0`` to ``t1`` seconds; the state the first auto-confirm made, or None."""
    t = t0
    while t <= t1 + 1e-9:
        confirmed = station.watch_placement(source.preview_frame("container"), t)
        if confirmed is not None:
            return t, confirmed
        t += dt
    return None


def test_it_confirms_once_the_item_is_in_place_and_still(tmp_path):
    station, source, state = station_with(True, tmp_path)
    assert watch(station, source, 0.0, 1.5) is None  # nothing put in yet
    source.put_down(state.placement)  # the operator puts it in, and presses nothing
    hand = PlacedBox(0.08, 0.08, 0.25, 0.52, 0.33, 0.0)  # a hand (a tall block) reaching into a corner
    source.world.add(hand)
    assert watch(station, source, 2.0, 4.0) is None
    source.world.boxes.remove(hand)
    t, confirmed = watch(station, source, 5.0, 8.0)
    assert 6.0 - 1e-9 <= t <= 6.75 and confirmed.step == state.step + 1 and len(confirmed.placed) == 1
    assert len(source.world.boxes) == 1  # the Confirm placed nothing more
    station.close()
    records = read_journal(tmp_path / "auto" / "journal.jsonl")[0]
    confirms = [r for r in records if r["event"] == "confirm"]
    assert [r.get("auto") for r in confirms] == [True]
    checked = [r for r in records if r["event"] == "placement_checked"]
    assert [r["ok"] for r in checked] == [True]  # and the Confirm's own capture checked it as usual


def test_it_never_confirms_when_off(tmp_path):
    station, source, state = station_with(False, tmp_path, "off")
    source.put_down(state.placement)
    assert watch(station, source, 0.0, 3.0, dt=0.5) is None
    assert station.state().phase == PLANNED and station.confirm(state.step).step == state.step + 1
    station.close()


def test_the_dashboard_hands_streamed_frames_to_it(tmp_path):
    """The live view's container frames reach the station's auto-confirm (at most every 0.25 s)."""
    from app.dashboard import AUTO_CONFIRM_PERIOD_S, Dashboard
    from tests.helpers import free_port, wait_for

    station, source, state = station_with(True, tmp_path, "dash")
    dash = Dashboard(station, port=free_port(), live_view_hz=0)  # frames handed in by hand, as the stream does
    try:
        dash._on_state(station.state())
        source.put_down(state.placement)
        t_end = time.monotonic() + 120
        while dash.station.state().phase == PLANNED and dash.station.state().step == state.step:
            assert time.monotonic() < t_end, "no auto-confirm"
            dash._auto_confirm(dash._shown, source.preview_frame("container"))
            time.sleep(AUTO_CONFIRM_PERIOD_S)
        wait_for(lambda: dash._shown.step == state.step + 1, what="the auto-confirmed state drawn")
        assert "confirmed by the station (auto-confirm)" in dash.view.status_md.content
    finally:
        dash.stop()


def test_order_complete_before_the_scene_was_still_packs_the_item(tmp_path):
    """The operator puts the item in and presses Order complete within ``still_s``: the item is confirmed
    (journalled as auto) and packed, not returned to wait for the next order."""
    station, source, state = station_with(True, tmp_path, "complete")
    source.put_down(state.placement)
    assert watch(station, source, 0.0, 0.5) is None  # seen in place, not yet still for 1 s
    done = station.order_complete()
    (first,) = done.order.done
    assert first.is_closed and first.items_placed == 1 and first.crate_items == (1,)
    assert len(done.placed) == 0  # the next order starts in an empty crate
    station.close()
    records = read_journal(tmp_path / "complete" / "journal.jsonl")[0]
    events = [r["event"] for r in records]
    assert events.index("confirm") < events.index("order_ending")
    assert [r.get("auto") for r in records if r["event"] == "confirm"] == [True]
    (ending,) = [r for r in records if r["event"] == "order_ending"]
    assert ending["returned"] != state.item_name  # the next item, held by then, waits for the next order
    report = replay_session(tmp_path / "complete")
    assert report.intact and report.ended_cleanly and not report.differences, report.to_dict()


def test_order_complete_with_nothing_put_in_returns_the_held_item(tmp_path):
    station, source, state = station_with(True, tmp_path, "returned")
    assert watch(station, source, 0.0, 0.5) is None  # the crate is as planned: the item is still held
    station.order_complete()
    station.close()
    records = read_journal(tmp_path / "returned" / "journal.jsonl")[0]
    assert not [r for r in records if r["event"] == "confirm"]
    assert [r["returned"] for r in records if r["event"] == "order_ending"] == [state.item_name]
