"""Simulated packing, the items CSV and the ``smartpack simulate`` contract."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from smartpack.cli import main
from smartpack.domain import Item
from smartpack.items import catalog_goods, catalog_stream, load_catalog, random_cube_items, read_items_csv
from smartpack.planning import PLANNERS
from smartpack.planning.knowledge import Knowledge
from smartpack.planning.support import SupportRule
from smartpack.sim.assortments import Assortment, Good
from smartpack.sim.d435 import D435Model
from smartpack.sim.packing import SET_ASIDE_IN_A_ROW, Analysis, on_each_face, pack_container, station_for
from smartpack.sim.world import PlacedBox, SimulatedOperator, World, footprints_overlap

CRATE = (0.6, 0.4, 0.3)


def assert_physical(boxes, size) -> None:
    """Inside the container, under H_max, and no two boxes share volume."""
    L, W, H = size
    for b in boxes:
        hx, hy = b.half_extents_xy()
        assert hx - 1e-9 <= b.x_m <= L - hx + 1e-9 and hy - 1e-9 <= b.y_m <= W - hy + 1e-9
        assert b.z_bottom_m >= 0 and b.z_top_m <= H + 1e-6
    for a, b in itertools.combinations(boxes, 2):
        if footprints_overlap(a, b):
            assert a.z_top_m <= b.z_bottom_m + 1e-9 or b.z_top_m <= a.z_bottom_m + 1e-9


def test_world_rest_height_and_exact_height_map():
    w = World(CRATE)
    w.add(PlacedBox(0.2, 0.1, 0.05, 0.1, 0.05, 0.0))
    on_top = PlacedBox(0.1, 0.1, 0.05, 0.15, 0.05, 0.0)
    assert w.rest_height(on_top) == pytest.approx(0.05)
    beside = PlacedBox(0.1, 0.1, 0.05, 0.25, 0.05, 0.0)  # touches the first box's side: no overlap
    assert w.rest_height(beside) == 0.0
    hm = w.heightmap(0.002)
    assert hm.heights_m[:50, :100].min() == pytest.approx(0.05) and hm.heights_m[:, 100:].max() == 0
    assert hm.heights_m[50:, :].max() == 0


def test_world_stability_is_centre_over_support():
    w = World(CRATE, [PlacedBox(0.1, 0.1, 0.1, 0.05, 0.05, 0.0), PlacedBox(0.1, 0.1, 0.1, 0.25, 0.25, 0.0)])
    assert w.is_stable(PlacedBox(0.2, 0.2, 0.05, 0.05, 0.05, 0.0))  # on the floor
    assert not w.is_stable(PlacedBox(0.2, 0.1, 0.05, 0.14, 0.05, 0.1))  # overhangs the first box's edge
    assert w.is_stable(PlacedBox(0.3, 0.3, 0.05, 0.15, 0.15, 0.1))  # bridges the two diagonally
    assert not w.is_stable(PlacedBox(0.1, 0.1, 0.05, 0.15, 0.05, 0.3))  # nothing at that height


def test_what_stands_leaves_out_a_box_that_would_tip_and_what_rests_on_it():
    base = PlacedBox(0.1, 0.1, 0.1, 0.05, 0.05, 0.0)
    tips = PlacedBox(0.2, 0.1, 0.05, 0.14, 0.05, 0.1)  # overhangs the base's edge: its centre is past it
    on_it = PlacedBox(0.05, 0.05, 0.05, 0.16, 0.05, 0.15)  # stable on the box that tips
    on_base = PlacedBox(0.08, 0.08, 0.05, 0.05, 0.05, 0.1)  # placed after: stable on the base
    w = World(CRATE, [base, tips, on_it, on_base])
    assert [w.is_stable(b) for b in w.boxes] == [True, False, True, True]  # each on what was put under it
    assert w.standing().boxes == [base, on_base]
    assert w.standing().occupancy() == pytest.approx((base.volume_m3 + on_base.volume_m3) / math.prod(CRATE))
    assert World(CRATE, [base, on_base]).standing().boxes == [base, on_base]


def test_operator_error_is_bounded_and_walls_push_back():
    op = SimulatedOperator(0.003, math.radians(3))
    rng = np.random.default_rng(0)
    w = World(CRATE)
    for _ in range(200):
        b = op.place(w, 0.2, 0.1, 0.05, 0.30, 0.20, 0.0, rng)
        assert abs(b.x_m - 0.30) <= 0.003 and abs(b.y_m - 0.20) <= 0.003 and abs(b.yaw_rad) <= math.radians(3)
        c = op.place(w, 0.2, 0.1, 0.05, 0.10, 0.05, 0.0, rng)  # against the corner: pushed inside
        hx, hy = c.half_extents_xy()
        assert c.x_m >= hx - 1e-12 and c.y_m >= hy - 1e-12


# DE takes 15-20 s a container here: the whole suite runs it, the fast lane (make check) does not.
@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n == "de" else n for n in PLANNERS])
@pytest.mark.parametrize("error", [False, True], ids=["exact-placement", "3mm-3deg"])
def test_packing_is_physical_for_every_planner(name, error):
    config = station_for(station_for_default(), margin_m=0.005 if error else 0.0)
    op = SimulatedOperator(0.003, math.radians(3)) if error else SimulatedOperator(0.0, 0.0)
    items = catalog_stream(np.random.default_rng(3), CRATE)
    r = pack_container(items, config, name, operator=op, sensing="ideal", rng=1, max_items=60,
                       knowledge=Knowledge.assortment(catalog_goods(CRATE)))
    assert r.items_placed >= 5
    assert_physical(r.boxes, CRATE)
    L, W, H = CRATE
    assert r.occupancy == pytest.approx(sum(b.volume_m3 for b in r.boxes) / (L * W * H))
    assert len(r.decision_s) == min(r.items_placed + 1, 60)
    if name in ("smart", "dbl", "hm") and not error:
        # The planners with a support check: every box rests with its centre over what is within the
        # check's tolerance (5 mm) under it, by the world's exact polygons.
        world = World(CRATE)
        for b in r.boxes:
            assert world.is_stable(b, tol_m=SupportRule().tol_m + 1e-6), b
            world.add(b)


def station_for_default():
    from smartpack.station import StationConfig

    return StationConfig()


def test_rs_like_cubes_pack_perfectly_without_error():
    # 200 mm cubes in a 400 mm cube: eight fit exactly, with no margin and no error.
    config = station_for(station_for_default(), (0.4, 0.4, 0.4), margin_m=0.0)
    r = pack_container([Item(0.2, 0.2, 0.2)] * 9, config, "smart", sensing="ideal")
    assert r.items_placed == 8 and r.occupancy == pytest.approx(1.0)
    assert "item 9" in r.closed_reason


def test_set_aside_goes_on_past_an_item_that_does_not_fit_for_analysis_only():
    # Four 200 mm cubes cover the 400 mm cube's floor, so the 400 mm tall fifth item cannot fit. By
    # default it closes the container (the contract); set aside, it is skipped and not counted, four
    # more cubes fill the top layer, and then ten cubes in a row that do not fit close it.
    config = station_for(station_for_default(), (0.4, 0.4, 0.4), margin_m=0.0)
    items = [Item(0.2, 0.2, 0.2)] * 4 + [Item(0.2, 0.2, 0.4)] + [Item(0.2, 0.2, 0.2)] * 20
    closed = pack_container(items, config, "smart", sensing="ideal")
    assert closed.items_placed == 4 and closed.set_aside == 0 and "item 5" in closed.closed_reason
    tall = pack_container(items, config, "smart", sensing="ideal",
                          analysis=Analysis(set_aside=lambda item: item.d_m > 0.3))
    assert tall.items_placed == 8 and tall.set_aside == 1 and "item 10" in tall.closed_reason
    every = pack_container(items, config, "smart", sensing="ideal", analysis=Analysis(set_aside=lambda item: True))
    assert every.items_placed == 8 and every.set_aside == 1 + (SET_ASIDE_IN_A_ROW - 1)  # the tall one, then 9
    assert f"item {5 + 4 + SET_ASIDE_IN_A_ROW}" in every.closed_reason
    assert every.occupancy == pytest.approx(1.0)


def test_an_order_tells_the_planner_the_items_still_to_come(monkeypatch):
    """``knowledge="order"`` (``simulate --items``): each item is planned knowing the rest of the order,
    not the items already packed, nor nothing. A planner that notes what it is told, then plans as smart."""
    from smartpack.planning import PLANNERS
    from smartpack.planning.smart import plan_smart

    told = []

    def noting(hm, item, config, rng=None, goods=()):
        told.append((goods.kind, [g.name for g in goods.goods]))
        return plan_smart(hm, item, config, rng=rng, goods=goods)

    monkeypatch.setitem(PLANNERS, "noting", noting)
    crate = (0.3, 0.2, 0.3)
    cfg = station_for(station_for_default(), crate)
    by_name = {g.name: g for g in catalog_goods(crate)}
    names = ["eggs carton 6", "yoghurt cup 150 g", "pudding cup 2-pack", "milk carton 1 L", "triangle kimbap"]
    r = pack_container([by_name[n] for n in names], cfg, "noting", sensing="ideal", knowledge="order")
    assert r.items_placed == len(told) == 5
    assert told == [("order", names[k + 1 :]) if k < 4 else ("none", []) for k in range(5)]
    told.clear()
    tofu = Knowledge.assortment([by_name["tofu 300 g"]])
    pack_container([by_name[n] for n in names], cfg, "noting", sensing="ideal", knowledge=tofu)
    assert told == [("assortment", ["tofu 300 g"])] * 5  # an assortment, not an order: the same every time
    with pytest.raises(ValueError, match="knowledge must be"):
        pack_container([by_name[n] for n in names], cfg, "noting", sensing="ideal", knowledge="orders")


@pytest.mark.parametrize("name", ["smart", "de", "dbl"])
def test_the_papers_top_rule_lets_items_stick_out_until_one_rests_at_h_max(name):
    """Analysis only: the paper packs "until h_thres >= H_max"; the issue keeps the item's top under H_max."""
    cfg = station_for(station_for_default(), (0.2, 0.2, 0.1), margin_m=0.0)
    items = [Item(0.2, 0.2, 0.12, name="sticks out"), Item(0.1, 0.1, 0.05, name="on top")]
    as_specified = pack_container(items, cfg, name, sensing="ideal", rng=0)
    assert as_specified.items_placed == 0 and "sticks out" in as_specified.closed_reason
    paper = pack_container(items, cfg, name, sensing="ideal", rng=0, analysis=Analysis(top_rule="paper"))
    assert paper.items_placed == 1 and "on top" in paper.closed_reason  # it would rest at 120 mm >= H_max
    assert paper.occupancy == pytest.approx(1.2)  # the whole volume counts
    with pytest.raises(ValueError, match="top_rule"):
        Analysis(top_rule="lid")


def test_each_face_is_listed_once_held_first():
    faces = on_each_face(Item(0.2, 0.1, 0.05, name="brick"))
    assert [(f.w_m, f.h_m, f.d_m) for f in faces] == [(0.2, 0.1, 0.05), (0.1, 0.05, 0.2), (0.2, 0.05, 0.1)]
    assert all(f.name == "brick" for f in faces)
    assert len(on_each_face(Item(0.1, 0.1, 0.2))) == 2 and len(on_each_face(Item(0.1, 0.1, 0.1))) == 1


@pytest.mark.parametrize("name", ["smart", "exact", "dbl"])
def test_on_any_face_a_bottle_too_tall_to_stand_is_laid_down_for_analysis_only(name):
    # A 250 mm bottle does not stand in a 100 mm deep tray; laid on its side it fits.
    cfg = station_for(station_for_default(), (0.3, 0.2, 0.1), margin_m=0.0)
    items = [Item(0.08, 0.08, 0.25, name="bottle")]
    held = pack_container(items, cfg, name, sensing="ideal", rng=0)
    assert held.items_placed == 0 and "bottle" in held.closed_reason
    laid = pack_container(items, cfg, name, sensing="ideal", rng=0, analysis=Analysis(faces="any"))
    assert laid.items_placed == 1
    box = laid.boxes[0]
    assert box.sz_m == pytest.approx(0.08) and sorted((box.sx_m, box.sy_m)) == pytest.approx([0.08, 0.25])
    # A good that must stay this side up is not laid down, though the analysis lays others on any face.
    upright = Assortment("one", (Good("bottle", 0.08, 0.08, 0.25, 1.0, upright=True),))
    kept = pack_container(items, cfg, name, sensing="ideal", rng=0,
                          analysis=Analysis(faces="any", lays_down=upright.lays_down))
    assert kept.items_placed == 0 and "bottle" in kept.closed_reason
    loose = Assortment("one", (Good("bottle", 0.08, 0.08, 0.25, 1.0, upright=False),))
    assert pack_container(items, cfg, name, sensing="ideal", rng=0,
                          analysis=Analysis(faces="any", lays_down=loose.lays_down)).items_placed == 1
    with pytest.raises(ValueError, match="faces"):
        Analysis(faces="upside down")
    with pytest.raises(ValueError, match="cannot be combined"):
        Analysis(faces="any", top_rule="paper")


def test_an_artefact_free_camera_sees_the_empty_crate_flat():
    # The camera model reaches the rendered sensing: without noise the empty crate is flat to the
    # z16 unit; a D435's noise is not.
    items = [Item(0.1, 0.1, 0.1)]
    floors = {}
    for name, model in (("clean", D435Model().ideal), ("d435", None)):
        pack_container(items, station_for_default(), "dbl", sensing="rendered", rng=1, camera_model=model,
                       on_heightmap=lambda hm, p, name=name: floors.setdefault(name, hm.heights_m))
    assert np.abs(floors["clean"]).max() < 0.0015 < np.abs(floors["d435"]).max()


@pytest.mark.slow
def test_rendered_sensing_packs_physically():
    config = station_for(station_for_default(), margin_m=0.005)
    items = list(itertools.islice(catalog_stream(np.random.default_rng(4), CRATE), 6))
    seen = []
    r = pack_container(
        items, config, "smart", operator=SimulatedOperator(0.003, math.radians(3)), sensing="rendered", rng=2,
        on_heightmap=lambda hm, p: seen.append(hm),
    )
    assert r.items_placed == 6 and len(seen) == 6
    assert_physical(r.boxes, CRATE)
    # The planner saw the placed items: the last height map (before the sixth item) shows the top
    # of whatever is highest over the first box, at that top's own centre.
    b = r.boxes[0]
    over = [c for c in r.boxes[:5] if footprints_overlap(b, c) and c.z_bottom_m >= b.z_top_m - 1e-6]
    top = max([b, *over], key=lambda c: c.z_top_m)
    rr = seen[-1].resolution_m
    assert seen[-1].heights_m[int(top.y_m / rr), int(top.x_m / rr)] == pytest.approx(top.z_top_m, abs=0.006)


def test_catalog_is_realistic_and_streams_are_reproducible():
    cat = load_catalog()
    assert len(cat) >= 30
    assert all(0.02 <= h <= w <= 0.35 and 0.015 <= d <= 0.30 for _, w, h, d in cat)
    a = [i.name for i in itertools.islice(catalog_stream(np.random.default_rng(9), CRATE), 100)]
    b = [i.name for i in itertools.islice(catalog_stream(np.random.default_rng(9), CRATE), 100)]
    assert a == b and len(set(a)) > 10
    cubes = random_cube_items(50, 0)
    assert {round(v, 3) for c in cubes for v in (c.w_m, c.h_m, c.d_m)} <= {0.08, 0.12, 0.16, 0.2}


def write(tmp_path, text: str):
    p = tmp_path / "items.csv"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "text, match",
    [
        ("", "empty items file"),
        ("seq,name,w_mm,h_mm,d_mm\n", "no items"),
        ("seq,name,w_mm,h_mm\n1,a,10,10\n", "missing column d_mm"),
        ("seq,name,w_mm,h_mm,d_mm\n1,a,100,abc,50\n", "row 2: h_mm must be a number in mm, got 'abc'"),
        ("seq,name,w_mm,h_mm,d_mm\n1,a,100,80,50\n1,b,100,80,0\n", "row 3: d_mm must be positive"),
        ("seq,name,w_mm,h_mm,d_mm\n1,a,100,80,-5\n", "row 2: d_mm must be positive"),
        ("seq,name,w_mm,h_mm,d_mm\n1,a,100,,50\n", "row 2: h_mm must be a number"),
        ("seq,name,w_mm,h_mm,d_mm\n1,a,100,nan,50\n", "row 2: h_mm must be positive"),
        ("seq,name,w_mm,h_mm,d_mm\n1,big,700,100,50\n", "row 2: item 'big' .* is larger than the container"),
        ("seq,name,w_mm,h_mm,d_mm\n1,tall,100,100,301\n", "row 2: item 'tall' .* larger than the container"),
        ("seq,name,w_mm,h_mm,d_mm\n,a,100,80,50\n", "row 2: seq is empty"),
        ("seq,name,w_mm,h_mm,d_mm\n1,a,100,80,50,7\n", "row 2: more fields"),
        ("seq,name,w_mm,h_mm,d_mm,w_mm\n1,a,100,80,50,300\n", "column w_mm appears twice"),
    ],
    ids=["empty", "header-only", "missing-column", "non-numeric", "zero", "negative", "blank", "nan",
         "too-wide", "too-tall", "no-seq", "extra-field", "column-twice"],
)
def test_items_csv_errors_name_the_row_and_field(tmp_path, text, match):
    with pytest.raises(ValueError, match=match):
        read_items_csv(write(tmp_path, text), CRATE)


def test_items_csv_groups_containers_in_order(tmp_path):
    p = write(tmp_path, "seq,name,w_mm,h_mm,d_mm\n7,a,80,100,50\n3,b,100,80,40\n7,c,60,60,60\n")
    rows = read_items_csv(p, CRATE)
    assert [s for s, _ in rows] == ["7", "3"]
    assert [i.name for i in rows[0][1]] == ["a", "c"]
    assert rows[0][1][0].w_m == pytest.approx(0.1) and rows[0][1][0].h_m == pytest.approx(0.08)  # w >= h
    # "07" is container 7 (it was a third container, reported as seq 7 too).
    p.write_text(p.read_text() + "07,d,60,60,60\n")
    assert [(s, len(items)) for s, items in read_items_csv(p, CRATE)] == [("7", 3), ("3", 1)]


def test_simulate_json_contract(capsys):
    rc = main(["simulate", "--sensing", "ideal", "--containers", "2", "--seed", "1", "--planner", "dbl", "--json"])
    out, err = capsys.readouterr()
    assert rc == 0
    data = json.loads(out)
    assert set(data) == {"planner", "containers", "summary"} and data["planner"] == "dbl"
    assert [set(c) for c in data["containers"]] == [{"seq", "occupancy", "items_placed", "decision_ms"}] * 2
    assert set(data["summary"]) == {
        "occupancy_mean", "occupancy_std", "occupancy_min", "occupancy_max",
        "decision_ms_mean", "decision_ms_median", "decision_ms_max",
    }
    occ = [c["occupancy"] for c in data["containers"]]
    assert data["summary"]["occupancy_mean"] == pytest.approx(np.mean(occ))
    assert all(len(c["decision_ms"]) == c["items_placed"] + 1 for c in data["containers"])
    assert "container 2/2" in err  # progress goes to stderr


def test_simulate_items_file(tmp_path, capsys):
    p = write(tmp_path, "seq,name,w_mm,h_mm,d_mm\nA,a,200,200,200\nA,b,200,200,200\nB,c,100,100,100\n")
    rc = main(["simulate", "--items", str(p), "--container", "400x400x400", "--margin-mm", "0",
               "--error-mm", "0", "--error-deg", "0", "--sensing", "ideal", "--json", "--quiet"])
    out, err = capsys.readouterr()
    data = json.loads(out)
    assert rc == 0 and err == ""
    assert [(c["seq"], c["items_placed"]) for c in data["containers"]] == [("A", 2), ("B", 1)]
    assert data["containers"][0]["occupancy"] == pytest.approx(0.25)


@pytest.mark.parametrize(
    "args, match",
    [
        (["--planner", "magic"], "unknown planner 'magic'"),
        (["--container", "600x400"], "--container expects LxWxH"),
        (["--container", "600x-1x300"], "--container expects a positive number"),
        (["--margin-mm", "x"], "--margin-mm expects a number"),
        (["--error-deg", "-3"], "--error-deg expects a non-negative number"),
        (["--sensing", "lidar"], "--sensing expects one of rendered, ideal"),
        (["--containers", "0"], "--containers expects an integer >= 1"),
        (["--resolution-mm", "10"], "--resolution-mm expects 1-5"),
        (["--items", "/nonexistent/items.csv"], "no such items file"),
    ],
)
def test_simulate_bad_input_is_one_line(args, match, capsys):
    rc = main(["simulate", "--sensing", "ideal", *args]) if "--sensing" not in args else main(["simulate", *args])
    out, err = capsys.readouterr()
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and match in err and "Traceback" not in err


def test_simulate_bad_items_file_is_one_line(tmp_path, capsys):
    p = write(tmp_path, "seq,name,w_mm,h_mm,d_mm\n1,a,100,80,50\n1,b,100,zero,50\n")
    assert main(["simulate", "--items", str(p), "--sensing", "ideal"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "row 3: h_mm must be a number" in err
