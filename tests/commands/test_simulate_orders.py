"""``smartpack simulate --orders``: the JSON contract, the shelf option and bad input."""

from __future__ import annotations

import json

import pytest

from smartpack.cli import main

HEADER = "order,name,w_mm,h_mm,d_mm\n"
ROWS = ("A,milk,95,70,250\nA,tray,250,180,50\nA,eggs,160,110,70\n"
        + "".join(f"B,box,300,200,{200 + 10 * k}\n" for k in range(6)))


def write(tmp_path, text: str, name: str = "orders.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def run(capsys, *args):
    rc = main(["simulate", "--sensing", "ideal", "--planner", "dbl", *args])
    out, err = capsys.readouterr()
    return rc, out, err


def test_orders_json_contract(tmp_path, capsys):
    rc, out, err = run(capsys, "--orders", str(write(tmp_path, HEADER + ROWS)), "--shelf-slots", "2", "--json")
    assert rc == 0 and "order 2/2" in err
    data = json.loads(out)
    assert set(data) == {"planner", "shelf_slots", "orders", "summary"}
    assert data["planner"] == "dbl" and data["shelf_slots"] == 2
    assert [set(o) for o in data["orders"]] == [{"order", "items", "items_placed", "crates", "lower_bound_crates",
                                                 "crate_occupancy"}] * 2
    assert set(data["summary"]) == {"orders", "items", "items_placed", "crates_mean", "lower_bound_mean",
                                    "occupancy_closed_mean", "decision_ms_median"}
    a, b = data["orders"]
    assert (a["order"], a["items"], a["items_placed"], a["crates"]) == ("A", 3, 3, 1)
    assert b["items_placed"] == b["items"] == 6 and b["lower_bound_crates"] == 2  # 0.081 m^3 of boxes, crates of 0.072
    assert b["crates"] == len(b["crate_occupancy"]) >= 2
    s = data["summary"]
    assert s["items"] == s["items_placed"] == 9 and s["crates_mean"] == pytest.approx((1 + b["crates"]) / 2)
    assert s["occupancy_closed_mean"] == pytest.approx(sum(b["crate_occupancy"][:-1]) / (b["crates"] - 1))


def test_shelf_slots_default_from_the_config(tmp_path, capsys):
    from smartpack.station import StationConfig

    cfg = write(tmp_path, StationConfig().to_toml().replace("slots = 0", "slots = 4"), "station.toml")
    rc, out, _ = run(capsys, "--orders", str(write(tmp_path, HEADER + ROWS)), "--config", str(cfg), "--json",
                     "--quiet")
    assert rc == 0 and json.loads(out)["shelf_slots"] == 4
    rc, out, _ = run(capsys, "--orders", str(write(tmp_path, HEADER + ROWS)), "--json", "--quiet")
    assert rc == 0 and json.loads(out)["shelf_slots"] == 0


def test_no_closed_crate_reports_null(tmp_path, capsys):
    rc, out, _ = run(capsys, "--orders", str(write(tmp_path, HEADER + "A,milk,95,70,250\n")), "--json", "--quiet")
    data = json.loads(out)  # strict JSON: null, not NaN
    assert rc == 0 and data["summary"]["occupancy_closed_mean"] is None and data["orders"][0]["crates"] == 1


@pytest.mark.parametrize(
    "text, args, match",
    [
        (None, ["--orders", "/nonexistent/orders.csv"], "no such orders file"),
        ("seq,name,w_mm,h_mm,d_mm\n1,a,10,10,10\n", [], "missing column order"),
        (HEADER + "A,a,100,-5,10\n", [], "row 2: h_mm must be positive"),
        (HEADER + "A,a,100,50,10\nA,huge,700,50,10\n", [], "row 3: item 'huge' .* larger than the container"),
        (HEADER + "A,wide,598,50,10\n", [], "order A: item 1 .* does not fit an empty .* 5 mm margin"),
        (HEADER + ROWS, ["--shelf-slots", "-1"], "--shelf-slots expects an integer >= 0"),
        (HEADER + ROWS, ["--shelf-slots", "99"], "--shelf-slots expects at most 20"),
        (HEADER + ROWS, ["--knowledge", "assortment"], "--knowledge with --orders expects order or none"),
        (HEADER + ROWS, ["--containers", "2"], "--containers does not apply to --orders"),
        (HEADER + "A,slab,589.9,389.9,100\n", ["--resolution-mm", "3"], "needs more cells than the height map's 3 mm"),
        (HEADER + ROWS, ["--shelf-slots", "2", "--shelf-keep", "2"], "--shelf-keep 2 needs more shelf slots .* got 2"),
        (HEADER + ROWS, ["--shelf-keep", "1"], "--shelf-keep 1 needs more shelf slots .* got 0"),
        (HEADER + ROWS, ["--shelf-slots", "3", "--shelf-keep", "two"], "--shelf-keep expects an integer"),
    ],
    ids=["missing-file", "bad-header", "negative", "too-large", "too-large-with-margin", "slots-negative",
         "slots-many", "knowledge", "containers", "grid", "keep-all-slots", "keep-no-shelf", "keep-text"],
)
def test_orders_bad_input_is_one_line_exit_2(tmp_path, capsys, text, args, match):
    import re

    files = [] if text is None else ["--orders", str(write(tmp_path, text))]
    rc, out, err = run(capsys, *files, *args)
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and re.search(match, err) and "Traceback" not in err


def test_shelf_slots_needs_orders(capsys):
    rc, _, err = run(capsys, "--shelf-slots", "2")
    assert rc == 2 and "--shelf-slots needs --orders" in err
    rc, _, err = run(capsys, "--shelf-keep", "1")
    assert rc == 2 and "--shelf-keep needs --orders" in err


def test_orders_with_goods_kept_to_choose_from(tmp_path, capsys):
    orders = str(write(tmp_path, HEADER + ROWS))
    rc, out, err = run(capsys, "--orders", orders, "--shelf-slots", "3", "--shelf-keep", "2")
    assert rc == 0 and "3 shelf slots (2 kept to choose from)" in out
    rc, out, _ = run(capsys, "--orders", orders, "--shelf-slots", "3", "--shelf-keep", "2", "--json")
    data = json.loads(out)
    assert rc == 0 and set(data) == {"planner", "shelf_slots", "orders", "summary"}  # the contract, unchanged
    assert all(o["items_placed"] == o["items"] for o in data["orders"])


def test_no_shelf_slots_overrides_a_configured_keep(tmp_path, capsys):
    from smartpack.station import StationConfig

    text = StationConfig().to_toml().replace("slots = 0", "slots = 3").replace("keep = 0", "keep = 2")
    config = write(tmp_path, text, "station.toml")
    orders = str(write(tmp_path, HEADER + ROWS))
    rc, out, err = run(capsys, "--orders", orders, "--config", str(config), "--shelf-slots", "0", "--json")
    assert rc == 0 and json.loads(out)["shelf_slots"] == 0
    rc, out, err = run(capsys, "--orders", orders, "--config", str(config), "--shelf-slots", "2")
    assert rc == 2 and "the config's shelf.keep 2 needs more shelf slots" in err and err.count("\n") == 1


@pytest.mark.rendering  # simulate renders the empty crate inside the library
def test_orders_a_good_the_rendered_floor_leaves_no_room_for_is_refused_before_packing(tmp_path, capsys):
    orders = write(tmp_path, HEADER + ROWS.replace("B,box,300,200,200\n", "B,juice,100,100,298\n"))
    rc = main(["simulate", "--orders", str(orders), "--sensing", "rendered", "--json"])
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and err.count("\n") == 1  # no order packed first, then lost
    assert "order B: item 1 (juice, 100 x 100 x 298 mm) fits nowhere in an empty" in err
