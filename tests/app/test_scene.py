"""What the dashboard draws, computed without a browser."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from app import scene
from smartpack.geometry import depth_to_points
from smartpack.measure import ObjectMeasurement
from smartpack.sim.d435 import SimulatedD435
from smartpack.sim.world import World, crate_shapes
from smartpack.station import StationConfig, load_config


def test_container_cloud_lies_in_the_container_frame():
    cfg = StationConfig()
    cc = cfg.container_camera
    cam = SimulatedD435(cc.intrinsics.to_intrinsics(), cc.T, rng=0)
    frame = cam.render(crate_shapes(cfg.container.inner_size_m))
    pts, rgb = scene.container_cloud(frame, cfg)
    assert 10_000 < len(pts) <= scene.MAX_POINTS and rgb.shape == (len(pts), 3)
    L, W, H = cfg.container.inner_size_m
    inside = (pts[:, 0] > 0.02) & (pts[:, 0] < L - 0.02) & (pts[:, 1] > 0.02) & (pts[:, 1] < W - 0.02)
    assert np.median(np.abs(pts[inside, 2])) < 0.003  # the floor is at z = 0


def test_rectangle_corners_span_w_and_h():
    m = ObjectMeasurement(0, w_m=0.2, h_m=0.1, d_m=0.1, phi_rad=math.radians(30), center_x_m=0.01,
                          center_y_m=-0.02, z_bottom_m=0.9)
    c = scene.rectangle_corners_camera(m)
    assert abs(np.linalg.norm(c[1] - c[0]) - 0.2) < 1e-12
    assert abs(np.linalg.norm(c[2] - c[1]) - 0.1) < 1e-12
    np.testing.assert_allclose(c.mean(axis=0), [0.01, -0.02, 0.9])
    assert scene.closed_polyline_segments(c).shape == (4, 2, 3)


def test_heightmap_surface_follows_the_heights():
    cfg = StationConfig()
    world = World(cfg.container.inner_size_m)
    from smartpack.sim.world import PlacedBox

    world.add(PlacedBox(0.2, 0.1, 0.05, 0.1, 0.05, 0.0))
    hm = world.heightmap(0.002)
    v, f, c = scene.heightmap_surface(hm, cell_m=0.01)
    assert f.max() < len(v) and c.shape == (len(v), 3)
    assert abs(v[:, 2].max() - 0.052) < 1e-6  # 50 mm box, drawn 2 mm above
    assert np.allclose(np.ptp(v[f][:, :, 2], axis=1), 0)  # level cells: no slope joins an item to the floor
    img = scene.heightmap_image(hm)
    assert img.shape[2] == 3 and img.dtype == np.uint8


def test_outline_has_twelve_edges():
    assert scene.container_outline_segments(StationConfig()).shape == (12, 2, 3)


# --- the default view ---------------------------------------------------------------------------

ROOT = Path(__file__).resolve().parents[2]
CONTAINERS_M = [(0.6, 0.4, 0.3), (0.3, 0.2, 0.15), (0.4, 0.3, 0.2), (0.8, 0.6, 0.5), (1.2, 0.8, 0.15),
                (1.2, 0.8, 1.0), (1.2, 1.0, 1.5), (2.0, 0.5, 0.3), (2.0, 2.0, 2.0)]


def with_container(size_m) -> StationConfig:
    cfg = load_config(ROOT / "station.toml")
    return dataclasses.replace(cfg, container=dataclasses.replace(cfg.container, inner_size_m=size_m))


def wall_hides(camera: np.ndarray, point: np.ndarray, size_m) -> bool:
    """Whether a wall of the container (inner L x W, walls from the floor up to H_max) cuts the line
    of sight from ``camera`` to ``point`` (container frame, metres)."""
    L, W, H = size_m
    for axis, plane in ((0, 0.0), (0, L), (1, 0.0), (1, W)):
        a, b = camera[axis] - plane, point[axis] - plane
        if a * b >= 0:
            continue  # both on one side of the wall's plane
        crossing = camera + a / (a - b) * (point - camera)
        other = 1 - axis
        if 0.0 <= crossing[other] <= (L, W)[other] and crossing[2] < H:
            return True
    return False


def floor_points_near_the_walls(size_m, height_m: float = 0.01) -> np.ndarray:
    """(N, 3) points ``height_m`` above the floor, 1 mm to 10 cm from each wall along its length,
    and on a 2 cm grid over the whole floor."""
    L, W, _ = size_m
    pts = []
    for d in (0.001, 0.005, 0.02, 0.05, 0.1):
        for t in np.linspace(0.001, L - 0.001, 60):
            pts += [(t, d, height_m), (t, W - d, height_m)]
        for t in np.linspace(0.001, W - 0.001, 40):
            pts += [(d, t, height_m), (L - d, t, height_m)]
    xs, ys = np.meshgrid(np.arange(0.01, L, 0.02), np.arange(0.01, W, 0.02))
    pts += [(x, y, height_m) for x, y in zip(xs.ravel(), ys.ravel())]
    return np.array(pts)


VISER_FOV_RAD = math.radians(75.0)  # a client's vertical field of view unless told otherwise (viser 1.1)


def pixels(position, look_at, points, width=1400, height=900, fov_rad=VISER_FOV_RAD) -> np.ndarray:
    """(N, 3) pixel u, v and depth of ``points`` in a client's view (viser's default 75 degree vertical
    field of view, +z up), on a ``width`` x ``height`` page."""
    forward = (look_at - position) / np.linalg.norm(look_at - position)
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    rel = np.asarray(points, float) - position
    x, y, z = rel @ right, rel @ up, rel @ forward
    f = height / 2 / math.tan(fov_rad / 2)
    return np.c_[width / 2 + f * x / z, height / 2 - f * y / z, z]


def left_of_panel(position, look_at, points) -> bool:
    """Whether every point is in front of the camera and on the 1400 x 900 page left of the panel (x < 980)."""
    u, v, z = pixels(position, look_at, points).T
    return bool((z > 0).all() and (u > 0).all() and (u < 980).all() and (v > 0).all() and (v < 900).all())


@pytest.mark.parametrize("size_m", CONTAINERS_M)
def test_the_default_view_sees_the_floor_next_to_every_wall(size_m):
    """From the default view a low item (30 mm) within 10 cm of the front wall was hidden behind it: every
    point 10 mm above the floor is now in sight over the walls, and the whole crate in the view left of
    the panel (which covers the page from x = 980 px of 1400)."""
    cfg = with_container(size_m)
    position, look_at = scene.default_camera_pose(cfg)
    hidden = [p for p in floor_points_near_the_walls(size_m) if wall_hides(position, p, size_m)]
    assert not hidden, f"{len(hidden)} floor points hidden, e.g. {hidden[0]}"
    L, W, H = size_m
    corners = np.array([[x, y, z] for x in (0, L) for y in (0, W) for z in (0, H)])
    uvz = pixels(position, look_at, corners)
    assert (uvz[:, 2] > 0).all()
    assert (uvz[:, 0] > 0).all() and (uvz[:, 0] < 980).all() and (uvz[:, 1] > 0).all() and (uvz[:, 1] < 900).all()


def test_the_default_crate_fills_the_view_left_of_the_panel():
    """The first view that cleared the walls held the crate 1.7 m up, framed with the held item: a
    crate 2% of the view. The operator places items in the crate, so it fills the view (the held
    item is in the panel's picker image): its floor covers over a tenth of the page left of the panel."""
    cfg = StationConfig()
    L, W, _ = cfg.container.inner_size_m
    position, look_at = scene.default_camera_pose(cfg)
    u, v, _ = pixels(position, look_at, [(0, 0, 0), (L, 0, 0), (L, W, 0), (0, W, 0)]).T
    floor_px2 = 0.5 * abs(np.dot(u, np.roll(v, 1)) - np.dot(v, np.roll(u, 1)))
    assert floor_px2 > 0.1 * 980 * 900


def test_the_line_of_sight_check_sees_the_old_default_view_hide_low_items_at_the_front_wall():
    """The check above, on the view the dashboard had: a 30 mm item 10 cm from the front wall is hidden."""
    L, W, H = size_m = StationConfig().container.inner_size_m
    old_position = np.array([L / 2 + 0.35, -0.75, 1.2])
    assert wall_hides(old_position, np.array([L / 2, 0.10, 0.03]), size_m)
    assert not wall_hides(old_position, np.array([L / 2, W - 0.05, 0.03]), size_m)  # the back is in sight


def test_the_height_map_image_marks_the_front_at_the_front_wall():
    """The panel's height map had no front/back marks: the operator could not tell which edge is the
    crate's front. An item against the front wall (y = 0, docs/conventions.md) is drawn against the
    strip that says "front (operator)", at the bottom; "back" is the strip at the top."""
    from smartpack.sim.world import PlacedBox

    cfg = StationConfig()
    world = World(cfg.container.inner_size_m)
    world.add(PlacedBox(0.2, 0.1, 0.03, 0.3, 0.05, 0.0))  # 30 mm tall, against the front wall
    hm = world.heightmap(0.002)
    img = scene.heightmap_image(hm, scale=2)
    band, width = scene.SIDE_BAND_PX, img.shape[1]
    assert img.shape == (2 * hm.shape[0] + 2 * band, 2 * hm.shape[1], 3)
    top, bottom, drawn = img[:band], img[-band:], img[band:-band]
    assert np.array_equal(bottom, scene.side_label_band(scene.FRONT_TEXT, width))
    assert np.array_equal(top, scene.side_label_band(scene.BACK_TEXT, width))
    for strip in (top, bottom):  # white text on the strip, not a blank bar
        assert (strip.min(axis=2) > 200).sum() > 30
    # The item's rows: the 10 cm nearest the bottom strip, i.e. the front wall is the bottom edge.
    floor_rgb = drawn[0, 0]
    item_rows = np.flatnonzero((drawn != floor_rgb).any(axis=(1, 2)))
    assert item_rows.max() == len(drawn) - 1 and item_rows.min() == len(drawn) - 2 * round(0.1 / 0.002)


def test_a_tall_cartons_side_is_shaded_darker_than_the_floor_and_its_top():
    """Coloured by height alone, the side of a 95 x 95 x 260 mm carton by the front wall read as a
    ramp of free floor; lit from above, the side is dark between the lit floor and the lit top."""
    from smartpack.sim.world import PlacedBox
    from smartpack.sources.sim import SimSource

    cfg = StationConfig()
    src = SimSource(cfg, rng=3)
    src.world.add(PlacedBox(0.095, 0.095, 0.26, 0.3, 0.06, 0.0))
    pts, rgb = scene.container_cloud(src.container_frame(), cfg)
    unshaded = scene.colors_by_height(pts[:, 2], 0.0, cfg.container.inner_size_m[2]).astype(float).sum(axis=1)
    light = rgb.astype(float).sum(axis=1) / np.maximum(unshaded, 1)
    inside_x = np.abs(pts[:, 0] - 0.3) < 0.03
    side = inside_x & (np.abs(pts[:, 1] - (0.06 + 0.0475)) < 0.004) & (pts[:, 2] > 0.05) & (pts[:, 2] < 0.2)
    top = inside_x & (np.abs(pts[:, 1] - 0.06) < 0.03) & (pts[:, 2] > 0.25)
    floor = (np.abs(pts[:, 0] - 0.45) < 0.05) & (np.abs(pts[:, 1] - 0.25) < 0.05) & (pts[:, 2] < 0.01)
    assert side.sum() > 50 and top.sum() > 50 and floor.sum() > 50
    assert np.median(light[side]) < 0.6 < 0.9 < min(np.median(light[top]), np.median(light[floor]))


def test_the_top_view_draws_the_proposal_its_front_the_origin_and_an_observed_footprint():
    from smartpack.domain import Placement

    cfg = StationConfig()
    hm = World(cfg.container.inner_size_m).heightmap(0.002)
    p = Placement(x_m=0.3, y_m=0.2, yaw_rad=0.0, h_thres_m=0.0, cost=0.0, w_m=0.2, h_m=0.1, d_m=0.1)
    plain, planned = scene.heightmap_image(hm, scale=2), scene.heightmap_image(hm, p, scale=2)
    band = scene.SIDE_BAND_PX
    rows = hm.shape[0] * 2

    def px(x_m, y_m):  # image pixel of a container point (x right, y up)
        return band + rows - round(y_m / 0.002 * 2), round(x_m / 0.002 * 2)

    assert tuple(planned[px(0.3, 0.2)]) != tuple(plain[px(0.3, 0.2)])  # filled
    r, c = px(0.3, 0.15)  # the front edge (y - h/2): white, with a dark halo beside it
    assert planned[r, c].min() > 200 and planned[r + 4, c].max() < 60
    r0, c0 = px(0.0, 0.0)  # the origin's axes at the bottom-left corner
    assert (planned[r0 - 30:r0, c0:c0 + 10].min(axis=2) > 200).sum() > 10
    seen = scene.Footprint(x_m=0.45, y_m=0.25, w_m=0.1, h_m=0.1, yaw_rad=0.0, top_m=0.1)
    observed = scene.heightmap_image(hm, p, scale=2, observed=seen)
    assert tuple(observed[px(0.4, 0.25)]) == scene.OBSERVED_RGB and tuple(planned[px(0.4, 0.25)]) != scene.OBSERVED_RGB
    assert len(scene.footprint_segments(seen)) == 4


def test_the_picker_image_is_cropped_to_the_object():
    """The object was about 25 px wide in a 345 px panel image (7%); now a third of it or more."""
    from smartpack.measure import measure_object
    from smartpack.sources.sim import SimSource

    cfg = StationConfig()
    src = SimSource(cfg, rng=1)
    src.present_item()
    frame = src.picker_frame()
    m = measure_object(frame, cfg)
    img = scene.picker_image(frame, cfg, m)
    lit = np.flatnonzero((img.max(axis=2) > 40).any(axis=0))  # columns the object (or its outline) covers
    assert img.shape[1] == 480 and np.ptp(lit) > 0.3 * img.shape[1]


def test_a_decimated_frame_sees_the_same_points():
    from smartpack.geometry import DepthFrame, Intrinsics

    K = Intrinsics(1280, 720, 640.0, 640.0, 641.3, 359.7)
    raw = np.zeros((720, 1280), np.uint16)
    raw[100, 200] = raw[300, 600] = 1000
    small = scene.decimated(DepthFrame(raw, K, 0.001), 640)
    assert small.depth_raw.shape == (360, 640)
    assert np.allclose(sorted(map(tuple, depth_to_points(small))), sorted(map(tuple, depth_to_points(
        DepthFrame(raw, K, 0.001)))))
    full = DepthFrame(raw, K, 0.001)
    assert scene.decimated(full, 1280) is full


def with_shelf(slots: int, size_m=(0.6, 0.4, 0.3), slot_m=(0.4, 0.3)) -> StationConfig:
    from smartpack.orders import ShelfConfig

    return dataclasses.replace(with_container(size_m), shelf=ShelfConfig(slots=slots, slot_m=slot_m))


def test_the_shelf_lies_behind_the_crate_one_outline_and_label_per_slot():
    assert scene.shelf_nodes(with_shelf(0), ()) == {}
    cfg = with_shelf(3)
    nodes = scene.shelf_nodes(cfg, (None, None, None))
    assert set(nodes) == {f"/shelf/slot_{n}{s}" for n in (1, 2, 3) for s in ("", "_label")}  # no item, none drawn
    # Three slots to a row over the crate with a picker station's width either side (0.45 + 0.6 + 0.45 m),
    # the row centred on the crate (x = 0.3 m).
    centres = [nodes[f"/shelf/slot_{n}"].position for n in (1, 2, 3)]
    assert np.allclose(centres, [(-0.2, 0.65, 0.0), (0.3, 0.65, 0.0), (0.8, 0.65, 0.0)])
    for n in (1, 2, 3):
        slot, label = nodes[f"/shelf/slot_{n}"], nodes[f"/shelf/slot_{n}_label"]
        assert slot.kind == "slot" and slot.size_m == (0.4, 0.3) and slot.rgb == scene.SHELF_SLOT_RGB
        assert label.text == f"slot {n}" and label.position[:2] == pytest.approx((slot.position[0], slot.position[1]
                                                                                 + 0.15 + 0.03))
    # Every slot's footprint behind the back wall and clear of the others.
    boxes = [(x - 0.2, y - 0.15, x + 0.2, y + 0.15) for x, y, _ in centres]
    assert all(y0 >= 0.4 + scene.SHELF_GAP_M - 1e-9 for _, y0, _, _ in boxes)
    assert all(a[2] <= b[0] + 1e-9 or b[2] <= a[0] + 1e-9 or a[3] <= b[1] + 1e-9 or b[3] <= a[1] + 1e-9
               for i, a in enumerate(boxes) for b in boxes[i + 1:])
    # The default view sees every slot of the row and its label, left of the panel (slot 3 was in a second
    # row behind the first, out of it).
    position, look_at = scene.default_camera_pose(cfg)
    labels = [nodes[f"/shelf/slot_{n}_label"].position for n in (1, 2, 3)]
    assert left_of_panel(position, look_at, centres + labels)
    # A short crate and wide slots: one slot to a row (at least one), each row behind the last.
    assert len({y for _, y in scene.shelf_slot_centres(with_shelf(3, (0.2, 0.2, 0.2), (0.8, 0.3)))}) == 3


@pytest.mark.parametrize("slots", [1, 2, 3, 4, 5, 8])
def test_the_default_view_sees_every_shelf_slot_and_the_whole_crate(slots):
    """With 4 or more slots a second row lies behind the first, out of the crate's view: the view rises
    until every slot's outline and label is in it, left of the panel, and the crate's corners with them."""
    cfg = with_shelf(slots)
    nodes = scene.shelf_nodes(cfg, (None,) * slots)
    a, b = cfg.shelf.slot_m
    points = [nodes[f"/shelf/slot_{n}_label"].position for n in range(1, slots + 1)]
    points += [(x + sx * a / 2, y + sy * b / 2, 0.0) for x, y in scene.shelf_slot_centres(cfg) for sx in (-1, 1)
               for sy in (-1, 1)]  # the four corners of each slot's outline
    corners = [(x, y, z) for x in (0, 0.6) for y in (0, 0.4) for z in (0, 0.3)]
    position, look_at = scene.default_camera_pose(cfg)
    assert left_of_panel(position, look_at, points + corners)
    plain = scene.default_camera_pose(with_shelf(0))
    if slots <= 2:  # the crate's own view shows them
        assert left_of_panel(*plain, points)
        assert np.allclose(position, plain[0]) and np.allclose(look_at, plain[1])
    else:  # 3: the third slot's far corners lie past the crate's own view; 4 or more: a second row.
        # Higher, and no higher than needed: one step (0.05 crate lengths) lower, a slot or label leaves the view.
        assert position[2] > plain[0][2]
        assert not left_of_panel(position - (0, 0, 0.05 * 0.6), look_at, points)
    # Over the crate's front strip at any height, no wall hides the floor.
    assert not [p for p in floor_points_near_the_walls((0.6, 0.4, 0.3)) if wall_hides(position, p, (0.6, 0.4, 0.3))]


def test_a_shelf_no_height_shows_keeps_the_crates_own_view():
    """Slots too many or too large to see from over the crate: the crate's view, not the highest one tried."""
    plain = scene.default_camera_pose(with_shelf(0))
    for cfg in (with_shelf(20), with_shelf(3, slot_m=(0.8, 0.6))):
        position, look_at = scene.default_camera_pose(cfg)
        assert np.allclose(position, plain[0]) and np.allclose(look_at, plain[1])
        assert not left_of_panel(position, look_at, [n.position for n in scene.shelf_nodes(cfg, ()).values()])


def test_a_shelf_item_is_a_box_of_its_size_on_its_slot_and_the_instructed_slot_is_magenta():
    from smartpack.domain import Item

    cfg = with_shelf(2)
    tray = Item(0.25, 0.12, 0.05, name="tray")
    cup = Item(0.08, 0.2, 0.1, name="cup")  # its longer side along y: turned onto the slot's longer side (x)
    taking = scene.shelf_nodes(cfg, (tray, cup), target=1)
    first = taking["/shelf/item_1"]
    assert first.rgb == scene.SHELF_ITEM_RGB and first.size_m == (0.25, 0.12, 0.05)
    assert first.position == pytest.approx((0.05, 0.65, 0.025)) and first.yaw_rad == 0
    item = taking["/shelf/item_2"]
    assert item.rgb == scene.SHELF_TARGET_RGB and item.position == pytest.approx((0.55, 0.65, 0.05))
    assert item.yaw_rad == pytest.approx(math.pi / 2)
    assert taking["/shelf/slot_2"].rgb == scene.SHELF_TARGET_RGB and taking["/shelf/slot_1"].rgb == scene.SHELF_SLOT_RGB
    assert taking["/shelf/slot_2_label"].text == "slot 2 · take it" and taking["/shelf/slot_1_label"].text == "slot 1"
    # To be put on slot 1: the held item drawn there, magenta; slot 2's item as it is.
    shelving = scene.shelf_nodes(cfg, (None, cup), target=0, held=tray)
    assert shelving["/shelf/item_1"].rgb == scene.SHELF_TARGET_RGB and shelving["/shelf/item_1"].size_m[0] == 0.25
    assert shelving["/shelf/slot_1_label"].text == "slot 1 · put it here"
    assert shelving["/shelf/item_2"] == scene.shelf_nodes(cfg, (None, cup))["/shelf/item_2"]  # unchanged: not resent
    assert "/shelf/item_1" not in scene.shelf_nodes(cfg, (None, cup), target=None, held=tray)


def test_a_slot_outline_is_its_footprint_around_its_centre():
    seg = scene.shelf_slot_segments((0.4, 0.3))
    assert seg.shape == (4, 2, 3)
    assert np.allclose(seg[:, 0, :2].min(axis=0), (-0.2, -0.15)) and np.allclose(seg[:, 0, :2].max(axis=0), (0.2, 0.15))
