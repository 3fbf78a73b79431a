"""The orders CSV, the shelf's configuration and the order's progress (``smartpack.orders``)."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from smartpack.domain import Item
from smartpack.orders import (
    Order,
    OrderProgress,
    ShelfConfig,
    fits_shelf,
    lower_bound_crates,
    read_orders_csv,
    write_orders_csv,
)

CRATE = (0.6, 0.4, 0.3)
HEADER = "order,name,w_mm,h_mm,d_mm\n"


def write(tmp_path, text: str):
    p = tmp_path / "orders.csv"
    p.write_text(text)
    return p


def test_orders_csv_keeps_orders_and_arrival_order(tmp_path):
    p = write(tmp_path, HEADER + "A-1,milk,80,100,200\nB,eggs,100,80,40\nA-1,tray,200,150,40\n")
    orders = read_orders_csv(p, CRATE)
    assert [o.name for o in orders] == ["A-1", "B"]
    assert [i.name for i in orders[0].items] == ["milk", "tray"]
    assert orders[0].items[0].w_m == pytest.approx(0.1) and orders[0].items[0].h_m == pytest.approx(0.08)
    assert isinstance(orders[0].items, tuple) and orders[0].volume_m3 == pytest.approx(0.0016 + 0.0012)


@pytest.mark.parametrize(
    "text, match",
    [
        ("", "empty orders file"),
        (HEADER, "no items"),
        ("seq,name,w_mm,h_mm,d_mm\n1,a,10,10,10\n", "missing column order"),
        (HEADER + "A,a,100,abc,50\n", "row 2: h_mm must be a number in mm, got 'abc'"),
        (HEADER + "A,a,100,80,-5\n", "row 2: d_mm must be positive"),
        (HEADER + "A,a,0.1,0.08,0.05\n", r"row 2: w_mm must be at least 1 mm \(sizes are in mm\), got '0.1'"),
        (HEADER + "A,big,700,100,50\n", "row 2: item 'big' .* is larger than the container"),
        (HEADER + ",a,100,80,50\n", "row 2: order is empty"),
        (HEADER + "A,a,100,80,50,7\n", "row 2: more fields"),
    ],
    ids=["empty", "header-only", "wrong-header", "non-numeric", "negative", "metres", "too-large", "no-order",
         "extra-field"],
)
def test_orders_csv_errors_name_the_file_and_row(tmp_path, text, match):
    p = write(tmp_path, text)
    with pytest.raises(ValueError, match=match) as exc:
        read_orders_csv(p, CRATE)
    assert str(p) in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize(
    "text, match",
    [
        (HEADER + "A,b,100,100,100\n\n\nA,c,abc,100,100\n", r"row 5: w_mm must be a number"),  # blanks count
        (HEADER + "\nA,c,abc,100,100\n", r"row 3: w_mm must be a number"),
        (HEADER + 'A,"two\nlines",100,100,100\nA,c,abc,100,100\n', r"row 4: w_mm must be a number"),
        (HEADER + 'A,"two\nlines",abc,100,100\n', r"rows 2-3 \(one row: a quoted line break, or a quote left open\)"),
        (HEADER + 'A,"open,100,100,100\nA,x,100,100,100\n', r"rows 2-3 \(one row: .* a quote left open\): w_mm"),
        (HEADER + 'A,"open,100,100,100\n' + "A,x,100,100,100\n" * 10000,
         r"row 2: not a readable CSV row \(field larger than field limit"),
        ('"or\nder",name,w_mm,h_mm,d_mm\nA,a,100,100,100\n', r"missing column order .*got or\\nder,name"),
    ],
    ids=["blank-lines", "blank-after-header", "quoted-line-break", "multi-line-row", "quote-open-short",
         "quote-open-long", "header-line-break"],
)
def test_orders_csv_rows_are_the_files_lines(tmp_path, text, match):
    with pytest.raises(ValueError, match=match) as exc:
        read_orders_csv(write(tmp_path, text), CRATE)
    assert "\n" not in str(exc.value)


def test_orders_csv_names_that_look_numeric_or_hold_a_line_separator(tmp_path):
    long = "9" * 5000  # past int()'s digit limit: a name
    p = write(tmp_path, HEADER + "\u00b2,milk\u2028carton,100,100,100\n01,a,100,100,100\n1,b,100,100,100\n"
              + f"+-1,c,100,100,100\n{long},d,100,100,100\n")
    orders = read_orders_csv(p, CRATE)
    assert [o.name for o in orders] == ["\u00b2", "1", "+-1", long] and orders[0].items[0].name == "milk\u2028carton"
    assert len(orders[1].items) == 2


def test_orders_csv_missing_file():
    with pytest.raises(ValueError, match="no such orders file"):
        read_orders_csv("/nonexistent/orders.csv")


def test_lower_bound_is_volume_over_crate_rounded_up():
    box = Item(0.3, 0.2, 0.3)  # a quarter of the crate
    assert lower_bound_crates([box] * 4, CRATE) == 1
    assert lower_bound_crates([box] * 5, CRATE) == 2
    assert lower_bound_crates([], CRATE) == 0
    assert lower_bound_crates([Item(1e-6, 1e-6, 1e-6)], CRATE) == 1  # a good takes a crate, however small


def test_shelf_config_and_fits_shelf():
    shelf = ShelfConfig(3, (0.4, 0.3))
    assert fits_shelf(Item(0.3, 0.4, 0.1), shelf)  # turned 90 degrees
    assert not fits_shelf(Item(0.45, 0.1, 0.1), shelf)
    assert not fits_shelf(Item(0.1, 0.1, 0.1), ShelfConfig(0))
    for bad in ({"slots": -1}, {"slots": 2.5}, {"slots": 99}, {"slot_m": (0.4, 0.0)}, {"slot_m": (0.4,)}):
        with pytest.raises(ValueError, match="shelf:"):
            ShelfConfig(**bad)


def test_progress_transitions_and_their_rules():
    a, b, c = Item(0.1, 0.1, 0.1, name="a"), Item(0.2, 0.1, 0.1, name="b"), Item(0.3, 0.1, 0.1, name="c")
    p = OrderProgress.start("A", 2, known=[a, b, c])
    assert p.crate == 1 and p.shelf == (None, None) and p.remaining() == (a, b, c)
    p = p.placed(a).shelved(b, 1)
    assert p.remaining() == (c,) and p.shelf == (None, b) and p.free_slots() == (0,) and not p.may_close_order()
    with pytest.raises(ValueError, match="slot 2 already holds b"):
        p.shelved(c, 1)
    with pytest.raises(ValueError, match="slot 1 is empty"):
        p.taken(0)
    with pytest.raises(ValueError, match="expected a shelf slot 0-1"):
        p.shelved(c, 2)
    with pytest.raises(ValueError, match="still hold items"):
        p.closed()
    p = p.crate_closed()
    assert p.crate == 2 and p.crates_closed == (1,)
    with pytest.raises(ValueError, match="crate 2 is empty"):
        p.crate_closed()
    p = p.placed(c).taken(1)
    assert p.crate_items == (1, 2) and p.items_placed == 3 and p.shelf_moves == 2 and p.complete
    p = p.closed()
    with pytest.raises(ValueError, match="closed"):
        p.placed(a)
    assert OrderProgress.start("B").remaining() == ()  # not told the order: nothing known


@settings(max_examples=60, deadline=None)
@given(slots=st.integers(0, 5), ops=st.lists(st.tuples(st.sampled_from(["place", "shelve", "take", "close",
                                                                         "skip"]), st.integers(0, 5)), max_size=60))
def test_progress_never_loses_or_duplicates_a_good(slots, ops):
    """Any sequence of moves, valid or not: every arrived good is in a crate, on the shelf or skipped,
    exactly once; an invalid move raises and leaves the state as it was."""
    p = OrderProgress.start("P", slots)
    n = 0
    for op, k in ops:
        item = Item(0.1, 0.1, 0.01 * (n + 1), name=str(n))
        before = p
        try:
            if op == "place":
                p = p.placed(item)
            elif op == "shelve":
                p = p.shelved(item, k)
            elif op == "take":
                p = p.taken(k)
            elif op == "close":
                p = p.crate_closed()
            else:
                p = p.skipped_item(item)
        except ValueError:
            assert p == before
            continue
        n += op in ("place", "shelve", "skip")
        assert p.items_arrived == n
        assert p.items_placed + len(p.on_shelf()) + p.skipped == p.items_arrived
        assert sum(p.crate_items) == p.items_placed
        assert len({it.name for it in p.on_shelf()}) == len(p.on_shelf())
    assert p.may_close_order() == (not p.on_shelf())


def test_order_needs_a_name():
    with pytest.raises(ValueError, match="name"):
        Order("", ())


def test_written_orders_read_back(tmp_path):
    orders = [Order("7", (Item(0.1, 0.08, 0.2, 0.0, "milk"), Item(0.25, 0.18, 0.05, 0.0, "tray"))),
              Order("B", (Item(0.3, 0.2, 0.15, 0.0, "box"),))]
    write_orders_csv(tmp_path / "o.csv", orders)
    assert read_orders_csv(tmp_path / "o.csv", CRATE) == orders
