"""The placement check: the item that appeared between two height maps, against the proposal."""

import dataclasses
import math
import re

import numpy as np
import pytest

from smartpack.domain import Item, Placement
from smartpack.heightmap import build_heightmap
from smartpack.placement_check import PlacementCheck, check_placement, imager_positions, wrap_angle
from smartpack.sim.d435 import SimulatedD435
from smartpack.sim.world import GROSS_ERRORS, PlacedBox, SimulatedOperator, World
from smartpack.station import StationConfig, loads_config

RES = 0.002
SIZE = (0.6, 0.4, 0.3)


def neighbours() -> World:
    """A crate with three items in it (a tall one beside where the next goes)."""
    world = World(SIZE)
    for box in (PlacedBox(0.2, 0.13, 0.025, 0.105, 0.070, 0.0), PlacedBox(0.095, 0.095, 0.26, 0.055, 0.2, 0.0),
                PlacedBox(0.15, 0.08, 0.045, 0.4, 0.3, 0.0, math.pi / 2)):
        world.add(box)
    return world


def plan(x_m, y_m, yaw_rad, item: Item) -> Placement:
    return Placement(x_m, y_m, yaw_rad, w_m=item.w_m, h_m=item.h_m, d_m=item.d_m)


def ideal_check(world: World, box: PlacedBox | None, item: Item, planned: Placement, **kw):
    before = world.heightmap(RES)
    after_world = World(SIZE, list(world.boxes) + ([box] if box else []))
    return check_placement(before, after_world.heightmap(RES), item, planned, **kw)


ITEM = Item(0.19, 0.11, 0.06, name="tray")


def test_an_item_where_proposed_is_placed_as_proposed():
    world = neighbours()
    p = plan(0.25, 0.2, 0.0, ITEM)
    box = PlacedBox(0.19, 0.11, 0.06, 0.252, 0.199, 0.0, math.radians(2.0))
    obs = check_placement(world.heightmap(RES), World(SIZE, [*world.boxes, box]).heightmap(RES), ITEM, p)
    assert obs and obs.found and obs.reason == "placed as proposed"
    assert math.hypot(obs.x_m - box.x_m, obs.y_m - box.y_m) < 0.002
    assert abs(math.degrees(obs.yaw_rad) - 2.0) < 1.0
    assert abs(obs.top_m - 0.06) < 0.002 and abs(obs.offset_m - math.hypot(0.002, 0.001)) < 0.002


@pytest.mark.parametrize(("dx", "dy", "words"), [
    (-0.034, 0.0, "placed 34 mm to the left"), (0.05, 0.0, "placed 50 mm to the right"),
    (0.0, -0.03, "placed 30 mm toward the front"), (0.0, 0.04, "placed 40 mm toward the back"),
    (0.03, 0.03, "placed 30 mm to the right and 30 mm toward the back"),
])
def test_an_offset_is_said_in_the_operators_terms(dx, dy, words):
    """The operator stands at the front (y = 0) looking toward +y, x to their right (docs/conventions.md)."""
    p = plan(0.3, 0.2, 0.0, ITEM)
    obs = ideal_check(World(SIZE), PlacedBox(0.19, 0.11, 0.06, 0.3 + dx, 0.2 + dy, 0.0), ITEM, p)
    assert obs.found and not obs.ok
    assert obs.reason == words


def test_turned_90_degrees_and_lying_on_another_face():
    p = plan(0.3, 0.2, 0.0, ITEM)
    obs = ideal_check(World(SIZE), PlacedBox(0.19, 0.11, 0.06, 0.3, 0.2, 0.0, math.pi / 2), ITEM, p)
    assert not obs.ok and obs.reason == "turned 90 degrees"
    assert abs(abs(math.degrees(obs.yaw_error_rad)) - 90) < 1 and abs(math.degrees(obs.yaw_rad) - 90) < 1
    tipped = ideal_check(World(SIZE), PlacedBox(0.19, 0.11, 0.11, 0.3, 0.2, 0.0), ITEM, p)
    assert not tipped.ok and tipped.reason == "its top 50 mm higher than planned"


def test_a_square_footprint_has_no_turn_of_90_degrees():
    item = Item(0.1, 0.1, 0.08)
    p = plan(0.3, 0.2, 0.0, item)
    obs = ideal_check(World(SIZE), PlacedBox(0.1, 0.1, 0.08, 0.3, 0.2, 0.0, math.radians(91.0)), item, p)
    assert obs.ok and -45 < math.degrees(obs.yaw_rad) <= 45 and abs(math.degrees(obs.yaw_error_rad) - 1.0) < 2.0


def test_nothing_new_is_not_found():
    p = plan(0.3, 0.2, 0.0, ITEM)
    obs = ideal_check(neighbours(), None, ITEM, p)
    assert not obs and not obs.found and obs.reason == "not found: nothing new in the container"
    assert math.isnan(obs.x_m) and math.isnan(obs.offset_m)
    small = ideal_check(World(SIZE), PlacedBox(0.04, 0.03, 0.06, 0.3, 0.2, 0.0), ITEM, p)  # a hand, a label
    assert not small.found and small.reason.startswith("not found: nothing new the size of the item")


def test_tolerances_come_from_the_config():
    p = plan(0.3, 0.2, 0.0, ITEM)
    box = PlacedBox(0.19, 0.11, 0.06, 0.31, 0.2, 0.0)
    assert ideal_check(World(SIZE), box, ITEM, p).ok
    assert not ideal_check(World(SIZE), box, ITEM, p, config=PlacementCheck(offset_m=0.005)).ok


def test_mismatched_maps_and_missing_poses_are_refused():
    world = World(SIZE)
    with pytest.raises(ValueError, match="two height maps of one grid"):
        check_placement(world.heightmap(0.002), world.heightmap(0.004), ITEM, plan(0.3, 0.2, 0.0, ITEM))
    with pytest.raises(ValueError, match="expected a proposed pose"):
        check_placement(world.heightmap(RES), world.heightmap(RES), ITEM, Placement.none("nothing fits"))


def test_wrap_angle():
    assert wrap_angle(math.radians(-90), math.pi) == pytest.approx(math.pi / 2)
    assert wrap_angle(math.radians(135), math.pi) == pytest.approx(math.radians(-45))
    assert wrap_angle(math.radians(60), math.pi / 2) == pytest.approx(math.radians(-30))


def rendered_check(world: World, box: PlacedBox, item: Item, planned: Placement, seed: int = 5):
    config = StationConfig()
    cc = config.container_camera
    camera = SimulatedD435(cc.intrinsics.to_intrinsics(), cc.T, rng=seed, serial="SIMCONTAINER")
    before = build_heightmap(camera.render(world.shapes()), config)
    after = build_heightmap(camera.render(World(SIZE, [*world.boxes, box]).shapes()), config)
    return check_placement(before, after, item, planned, imagers_m=imager_positions(cc.T, cc.baseline_m))


@pytest.mark.parametrize(("x", "y", "d"), [(0.5, 0.08, 0.2), (0.2, 0.3, 0.06), (0.19, 0.2, 0.12)])
def test_rendered_sensing_finds_the_pose_within_a_few_mm(x, y, d):
    """On the simulated D435 (noise, edge artefacts, the floor a tall item hides from the imagers)."""
    item = Item(0.16, 0.1, d)
    box = PlacedBox(0.16, 0.1, d, x + 0.002, y - 0.003, 0.0, math.radians(-2.5))
    obs = rendered_check(neighbours(), box, item, plan(x, y, 0.0, item))
    assert obs.ok, obs.reason
    assert math.hypot(obs.x_m - box.x_m, obs.y_m - box.y_m) < 0.004
    assert abs(math.degrees(obs.yaw_rad) + 2.5) < 1.5 and abs(obs.top_m - d) < 0.005


def test_rendered_sensing_sees_a_gross_error():
    item = Item(0.16, 0.1, 0.06)
    box = PlacedBox(0.16, 0.1, 0.06, 0.25 + 0.025, 0.2, 0.0)
    obs = rendered_check(neighbours(), box, item, plan(0.25, 0.2, 0.0, item))
    assert not obs.ok and re.fullmatch(r"placed 2[3-7] mm to the right", obs.reason), obs.reason


def test_placement_check_in_station_toml_is_optional_and_checked():
    text = StationConfig().to_toml()
    older = text[: text.index("[placement_check]")]
    assert loads_config(older).placement_check == PlacementCheck()
    changed = loads_config(text.replace("offset_m = 0.012", "offset_m = 0.02").replace("auto_confirm = false",
                                                                                        "auto_confirm = true"))
    assert changed.placement_check == dataclasses.replace(PlacementCheck(), offset_m=0.02, auto_confirm=True)
    with pytest.raises(ValueError, match="placement_check.auto_confirm must be true or false"):
        loads_config(text.replace("auto_confirm = false", "auto_confirm = 1"))
    with pytest.raises(ValueError, match="placement_check.top_m must be positive"):
        loads_config(text.replace("top_m = 0.01", "top_m = -0.01"))


def test_the_operator_without_gross_errors_draws_as_before():
    """Share 0 (the default) draws exactly what the operator drew before gross errors existed."""
    world = neighbours()
    a = SimulatedOperator().place(world, 0.1, 0.08, 0.05, 0.3, 0.2, 0.0, np.random.default_rng(3))
    rng = np.random.default_rng(3)
    dx, dy = rng.uniform(-0.003, 0.003, 2)
    dyaw = rng.uniform(-math.radians(3), math.radians(3))
    assert (a.x_m, a.y_m, a.yaw_rad) == (0.3 + dx, 0.2 + dy, dyaw)


def test_the_operator_makes_every_gross_error_on_request():
    op = SimulatedOperator(gross_error_share=1.0)
    world = World(SIZE)
    rng = np.random.default_rng(0)
    seen = {}
    for _ in range(40):
        act = op.act(world, 0.1, 0.08, 0.05, 0.3, 0.2, 0.0, rng)
        seen.setdefault(act.mistake, []).append(act.box)
    assert set(seen) == set(GROSS_ERRORS)
    assert all(b is None for b in seen["not_put"])
    assert all(0.017 <= math.hypot(b.x_m - 0.3, b.y_m - 0.2) <= 0.085 for b in seen["offset"])
    assert all(abs(abs(b.yaw_rad) - math.pi / 2) < math.radians(3.1) for b in seen["turned"])
    assert all(math.hypot(b.x_m - 0.3, b.y_m - 0.2) >= 0.095 for b in seen["elsewhere"])
    again = [SimulatedOperator(gross_error_share=0.5).act(world, 0.1, 0.08, 0.05, 0.3, 0.2, 0.0,
                                                          np.random.default_rng(9)) for _ in range(2)]
    assert again[0] == again[1]  # seeded
    with pytest.raises(ValueError, match="gross error share in"):
        SimulatedOperator(gross_error_share=1.5)


@pytest.mark.parametrize(("share", "ok"), [(0.0, True), (1.0, False)])
def test_the_station_checks_each_confirmed_placement_and_journals_it(share, ok):
    """On the simulated station: every confirm is followed by a placement_checked event, folded beside the plan."""
    from smartpack.journal import schema as ev
    from smartpack.journal.fold import fold
    from smartpack.session import MISPLACED, PLANNED, Station
    from smartpack.sources.sim import SimSource

    config = StationConfig()
    station = Station(config, SimSource(config, rng=4, operator=SimulatedOperator(gross_error_share=share)))
    records = []
    station.journal.observers.append(lambda record, state: records.append(record))
    s = station.start()
    for _ in range(2):
        assert s.phase == PLANNED
        s = station.confirm(s.step)
        if not ok:  # the next item waits for the operator's word on this one
            assert s.phase == MISPLACED and s.observed is not None and not s.observed
            s = station.accept_placement(s.step)
    checked = [r for r in records if r["event"] == ev.PLACEMENT_CHECKED]
    assert [r["step"] for r in checked] == [1, 2]
    placed = [a for a in station.journal.state.attempts if a.outcome == "placed"]
    assert [a.check.ok for a in placed] == [ok, ok]
    if ok:
        assert all(a.check.reason == "placed as proposed" and a.check.offset_m < 0.008 for a in placed)
    # The journal folds to the same from its records alone (replay, review, export).
    again = fold([station.journal.header, *records], config)
    def seen(state):
        return [ev.jsonable(ev.check_fields(a.check)) for a in state.attempts if a.check is not None]

    assert seen(again) == seen(station.journal.state) and len(seen(again)) == 2
    last = records[-1]["seq"]
    damaged = fold([station.journal.header, *records, dict(checked[0], seq=last + 1, found="yes")], config)
    assert damaged.notes[-1].damage and "placement_checked found must be true or false" in str(damaged.notes[-1])
