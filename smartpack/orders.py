"""Orders: the orders CSV, the staging shelf's configuration, and the progress of one order.

An order is the goods of one customer, arriving one by one and packed crate after crate until
every good is in. Beside the crate stands a staging shelf of ``ShelfConfig.slots`` slots, each
holding one item whose footprint fits the slot; an item may wait there for a better moment, and
every shelf item is packed before the order's last crate closes.

``OrderProgress`` is where one order stands: a frozen value with pure transitions (``placed``,
``shelved``, ``taken``, ``skipped``, ``ended_short``, ``crate_closed``, ``closed``). The simulation
(``smartpack.sim.orders.pack_order``) and the live station's journal fold both step it, so the
rules of an order exist once; an invalid transition (a good put on an occupied slot, taken from an
empty one, an empty crate closed) raises ValueError. Undo re-folds the journal, so the transitions
have no inverse.

Shelf slots are numbered from 0 here; an operator is shown slot ``N + 1``. Sizes are metres in
``Item``s, millimetres in the file.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from smartpack.domain import Item
from smartpack.items import read_grouped_csv

ORDERS_COLUMNS = ("order", "name", "w_mm", "h_mm", "d_mm")
MAX_SHELF_SLOTS = 20  # beyond any staging shelf an operator can reach from the crate
MAX_SLOT_SIDE_M = 2.0  # a slot larger than a pallet is a typo


@dataclass(frozen=True)
class Order:
    """One order: its name and its goods in arrival order (``Item``s as held, metres)."""

    name: str
    items: tuple[Item, ...]

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("order: expected a name, got an empty one")
        if not isinstance(self.items, tuple):
            raise ValueError(f"order {self.name!r}: items must be a tuple, got {type(self.items).__name__}")

    @property
    def volume_m3(self) -> float:
        return sum(it.w_m * it.h_m * it.d_m for it in self.items)


def read_orders_csv(path: str | Path, container_size_m=None) -> list[Order]:
    """The orders of an orders CSV (header ``order,name,w_mm,h_mm,d_mm``), in order of first appearance.

    One row per good, in arrival order. The items CSV's rules apply (``smartpack.items.read_grouped_csv``):
    ValueError naming the file and the row for a missing or empty file, a missing column, a
    non-numeric or non-positive size, an empty ``order``, or (with ``container_size_m``) a good that
    fits the container in no orientation.
    """
    return [Order(name, tuple(items)) for name, items in read_grouped_csv(path, "order", "orders", container_size_m)]


def write_orders_csv(path: str | Path, orders: Sequence[Order]) -> None:
    """``orders`` as an orders CSV (``read_orders_csv`` reads them back; sizes rounded to 0.1 mm)."""
    lines = [",".join(ORDERS_COLUMNS)]
    for o in orders:
        if "," in o.name or any("," in it.name for it in o.items):
            raise ValueError(f"order {o.name!r}: a name with a comma cannot be written to the orders CSV")
        lines += [f"{o.name},{it.name},{it.w_m * 1e3:.1f},{it.h_m * 1e3:.1f},{it.d_m * 1e3:.1f}" for it in o.items]
    Path(path).write_text("\n".join(lines) + "\n")


def lower_bound_crates(items: Sequence[Item], container_size_m) -> int:
    """The fewest crates that could hold ``items``: their volume over the crate's, rounded up (0 for none)."""
    L, W, H = container_size_m
    volume = sum(it.w_m * it.h_m * it.d_m for it in items)
    return max(math.ceil(volume / (L * W * H) - 1e-9), 1) if items else 0  # goods take a crate, however small


@dataclass(frozen=True)
class ShelfConfig:
    """The staging shelf beside the crate (``station.toml``'s ``[shelf]``)."""

    slots: int = 0
    """Slots on the shelf; 0: no shelf (an item that does not fit opens the next crate)."""
    slot_m: tuple[float, float] = (0.4, 0.3)
    """A slot's footprint, metres: it holds one item whose footprint fits it in some orientation."""
    keep: int = 0
    """Goods kept on the shelf to choose from, at most ``slots - 1`` (``smartpack.planning.shelf``); 0: an
    item waits only when it fits nowhere."""

    def __post_init__(self) -> None:
        if isinstance(self.slots, bool) or not isinstance(self.slots, int) or not 0 <= self.slots <= MAX_SHELF_SLOTS:
            raise ValueError(f"shelf: slots must be an integer 0-{MAX_SHELF_SLOTS}, got {self.slots!r}")
        if isinstance(self.keep, bool) or not isinstance(self.keep, int) or self.keep < 0:
            raise ValueError(f"shelf: keep must be a whole number of 0 or more, got {self.keep!r}")
        if self.keep and self.keep >= self.slots:
            raise ValueError(f"shelf: keep must be below slots (one slot stays free for the item in the picker), "
                             f"got keep {self.keep} with {self.slots} slots")
        if len(self.slot_m) != 2 or not all(
            isinstance(v, int | float) and math.isfinite(v) and 0 < v <= MAX_SLOT_SIDE_M for v in self.slot_m
        ):
            raise ValueError(f"shelf: slot_m must be two sides in (0, {MAX_SLOT_SIDE_M:g}] m, got {list(self.slot_m)}")


def fits_shelf(item: Item, shelf: ShelfConfig) -> bool:
    """True when the shelf has slots and ``item``'s footprint fits a slot at 0 or 90 degrees."""
    a, b = max(shelf.slot_m), min(shelf.slot_m)
    return shelf.slots > 0 and max(item.w_m, item.h_m) <= a + 1e-9 and min(item.w_m, item.h_m) <= b + 1e-9


@dataclass(frozen=True)
class OrderProgress:
    """Where one order stands: its crates, its shelf and what has arrived (see the module docstring)."""

    order: str
    known: tuple[Item, ...] | None = None
    """The order's goods where the station was told them (their arrival order is not known); None: not told."""
    shelf: tuple[Item | None, ...] = ()
    """What each shelf slot holds (None: free), slot 0 first."""
    crate_items: tuple[int, ...] = (0,)
    """Items placed in each crate of the order, the open crate last."""
    arrivals: tuple[Item, ...] = ()
    """Every item that arrived (placed, shelved or skipped), in arrival order."""
    items_placed: int = 0
    """Items put in a crate (straight from the picker or from the shelf)."""
    skipped: int = 0
    """Arrived items the operator skipped (not packed)."""
    shelf_moves: int = 0
    """Items put on the shelf plus items taken from it."""
    short: tuple[Item, ...] = ()
    """Goods of the known order that the order ended without (``ended_short``): never packed."""
    is_closed: bool = False

    @classmethod
    def start(cls, order: str, slots: int = 0, known: Sequence[Item] | None = None) -> OrderProgress:
        """A new order with an empty shelf of ``slots`` slots and crate 1 open."""
        if isinstance(slots, bool) or not isinstance(slots, int) or slots < 0:
            raise ValueError(f"order {order!r}: slots must be a non-negative integer, got {slots!r}")
        return cls(order, None if known is None else tuple(known), (None,) * slots)

    # --- what it says --------------------------------------------------------------------------

    @property
    def crate(self) -> int:
        """The open crate's number within the order, from 1."""
        return len(self.crate_items)

    @property
    def crates_closed(self) -> tuple[int, ...]:
        """Items in each closed crate."""
        return self.crate_items[:-1]

    @property
    def crates_used(self) -> int:
        """Crates holding at least one item (the open one only once something is in it)."""
        return len(self.crate_items) - (self.crate_items[-1] == 0)

    @property
    def items_arrived(self) -> int:
        return len(self.arrivals)

    def on_shelf(self) -> tuple[Item, ...]:
        """The items on the shelf, slot order."""
        return tuple(it for it in self.shelf if it is not None)

    def free_slots(self) -> tuple[int, ...]:
        return tuple(k for k, it in enumerate(self.shelf) if it is None)

    def remaining(self) -> tuple[Item, ...]:
        """The known order's goods that have not arrived yet and are not short (each arrival or short
        good takes away the good nearest to it in size, ``Knowledge.without``); () when the order is not known."""
        if self.known is None:
            return ()
        from smartpack.planning.knowledge import Knowledge  # the configuration imports this module, not the planners

        return Knowledge.order(self.known).without((*self.arrivals, *self.short)).goods

    def may_close_order(self) -> bool:
        """True when the shelf is empty: every shelf item must be packed before the order closes."""
        return not self.on_shelf()

    @property
    def complete(self) -> bool:
        """A known order whose every good has arrived and whose shelf is empty."""
        return self.known is not None and self.items_arrived >= len(self.known) and self.may_close_order()

    # --- transitions ---------------------------------------------------------------------------

    def placed(self, item: Item) -> OrderProgress:
        """The arriving ``item`` put straight into the open crate."""
        self._open()
        return replace(self, arrivals=(*self.arrivals, item), items_placed=self.items_placed + 1,
                       crate_items=(*self.crate_items[:-1], self.crate_items[-1] + 1))

    def shelved(self, item: Item, slot: int) -> OrderProgress:
        """The arriving ``item`` put on the free shelf ``slot``."""
        self._open()
        self._slot(slot)
        if self.shelf[slot] is not None:
            what = self.shelf[slot].name or "an item"
            raise ValueError(f"order {self.order!r}: shelf slot {slot + 1} already holds {what}")
        shelf = (*self.shelf[:slot], item, *self.shelf[slot + 1 :])
        return replace(self, shelf=shelf, arrivals=(*self.arrivals, item), shelf_moves=self.shelf_moves + 1)

    def taken(self, slot: int) -> OrderProgress:
        """The item on shelf ``slot`` taken and put into the open crate."""
        self._open()
        self._slot(slot)
        if self.shelf[slot] is None:
            raise ValueError(f"order {self.order!r}: shelf slot {slot + 1} is empty")
        shelf = (*self.shelf[:slot], None, *self.shelf[slot + 1 :])
        return replace(self, shelf=shelf, items_placed=self.items_placed + 1, shelf_moves=self.shelf_moves + 1,
                       crate_items=(*self.crate_items[:-1], self.crate_items[-1] + 1))

    def skipped_item(self, item: Item) -> OrderProgress:
        """The arriving ``item`` skipped by the operator: it arrived and is not packed."""
        self._open()
        return replace(self, arrivals=(*self.arrivals, item), skipped=self.skipped + 1)

    def ended_short(self, items: Sequence[Item]) -> OrderProgress:
        """The known order ended before ``items`` (its goods still to come) arrived: they are short, not packed."""
        self._open()
        if self.known is None:
            raise ValueError(f"order {self.order!r}: only a known order has goods short")
        if len(self.short) + len(items) > len(self.known):
            raise ValueError(f"order {self.order!r}: {len(self.short) + len(items)} goods short of "
                             f"{len(self.known)} in the order")
        return replace(self, short=(*self.short, *items))

    def crate_closed(self) -> OrderProgress:
        """The open crate closed and the next one opened."""
        self._open()
        if self.crate_items[-1] == 0:
            raise ValueError(f"order {self.order!r}: crate {self.crate} is empty; an empty crate is not closed")
        return replace(self, crate_items=(*self.crate_items, 0))

    def closed(self) -> OrderProgress:
        """The order closed (its last crate with it); the shelf must be empty."""
        self._open()
        if not self.may_close_order():
            slots = ", ".join(str(k + 1) for k, it in enumerate(self.shelf) if it is not None)
            raise ValueError(f"order {self.order!r}: shelf slot(s) {slots} still hold items of the order")
        return replace(self, is_closed=True)

    def _open(self) -> None:
        if self.is_closed:
            raise ValueError(f"order {self.order!r} is closed")

    def _slot(self, slot: int) -> None:
        if isinstance(slot, bool) or not isinstance(slot, int) or not 0 <= slot < len(self.shelf):
            raise ValueError(f"order {self.order!r}: expected a shelf slot 0-{len(self.shelf) - 1}, got {slot!r}"
                             if self.shelf else f"order {self.order!r}: there is no shelf (0 slots), got slot {slot!r}")
