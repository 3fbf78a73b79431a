"""Where the session's order stands in the journal's fold: the order's progress, its shelf, this crate's moves.

``OrderState`` is the ``SessionState.order`` field. Its ``progress`` is a
``smartpack.orders.OrderProgress``, stepped by the fold's order transitions
(``smartpack.journal.order_folds``) through its own pure transitions; Undo takes the undone move's
transition out of ``ops`` and steps a fresh progress through the rest (the transitions have no inverse).

Pure values, no I/O. Shelf slots are numbered from 0 (the operator is shown slot N + 1).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from smartpack.domain import Item
from smartpack.orders import OrderProgress


@dataclass(frozen=True)
class Move:
    """An operator's move in the open crate, as Undo takes it back (the last first)."""

    kind: str
    """"placed" (straight from the picker), "taken" (from a shelf slot into the crate) or "shelved"."""
    step: int
    item: Item
    slot: int | None
    """The shelf slot it went on or came from; None: "placed"."""
    op: int
    """Its transition's index in ``OrderState.ops``."""
    attempt: object = None
    """"shelved", "taken": the ``fold.Attempt`` that measured the item (its plans are re-run on that measurement)."""


@dataclass(frozen=True)
class OrderState:
    """The session's open order (module docstring)."""

    number: int = 1
    """1-based count of orders in this session."""
    progress: OrderProgress = OrderProgress.start("1")
    slots: int = 0
    """Shelf slots of this order (``[shelf] slots`` when it started)."""
    ops: tuple[tuple, ...] = ()
    """The progress's transitions since the order started: ``(name, *args)`` of ``OrderProgress``'s methods."""
    moves: tuple[Move, ...] = ()
    """The open crate's moves, in order (Undo takes the last)."""
    shelf_attempts: tuple[object, ...] = ()
    """Per slot, the ``fold.Attempt`` of the item on it (None: free)."""
    taking: int | None = None
    """The slot of the take the station proposes (``take_from_shelf``); None: none."""
    ending: bool = False
    """No more goods of this order come (``order_ending``): the shelf is emptied, then the order completes."""
    decision: str = ""
    """The last ``shelf_decision``'s action for the held item ("" after a command)."""
    decision_slot: int | None = None
    decision_seq: int | None = None
    """The seq of the last ``shelf_decision``."""
    first_container: int = 1
    """The session's container number of the order's first crate."""
    done: tuple[OrderProgress, ...] = ()
    """The session's completed orders, in order."""

    @classmethod
    def start(cls, number: int, slots: int, first_container: int, known=None, name: str = "",
              done: tuple[OrderProgress, ...] = ()) -> OrderState:
        """Order ``number`` with an empty shelf of ``slots`` slots; ``known``: its goods where told."""
        progress = OrderProgress.start(name or str(number), slots, known)
        return cls(number, progress, slots, shelf_attempts=(None,) * slots, first_container=first_container,
                   done=done)

    @property
    def known(self) -> bool:
        return self.progress.known is not None

    @property
    def all_arrived(self) -> bool:
        """A known order whose every good has arrived (placed, shelved or skipped)."""
        return self.known and self.progress.items_arrived >= len(self.progress.known)

    @property
    def closing(self) -> bool:
        """No more goods come: the operator said so, or every good of the known order arrived."""
        return self.ending or self.all_arrived

    def to_come(self) -> tuple[Item, ...]:
        """The known order's goods that have not arrived (nor are short), as the order lists them: each
        arrival takes away the first good of its name, else (unnamed, or none of that name left) the good
        nearest to it in size; () when the order is not known. What is short when the order ends now."""
        p = self.progress
        if p.known is None:
            return ()
        from smartpack.planning.knowledge import Knowledge  # as in smartpack.orders: not the planners

        rest, by_size = list(p.known), []
        for it in (*p.arrivals, *p.short):
            k = next((n for n, g in enumerate(rest) if it.name and g.name == it.name), None)
            if k is None:
                by_size.append(it)
            else:
                del rest[k]
        return Knowledge.order(rest).without(by_size).goods

    def stepped(self, op: tuple) -> OrderState:
        """With ``op`` applied to the progress and appended to ``ops``."""
        name, *args = op
        return replace(self, progress=getattr(self.progress, name)(*args), ops=(*self.ops, op))

    def without_op(self, index: int) -> OrderState:
        """With ``ops[index]`` taken out and the progress stepped again through the rest (Undo)."""
        ops = self.ops[:index] + self.ops[index + 1:]
        p = OrderProgress.start(self.progress.order, self.slots, self.progress.known)
        for name, *args in ops:
            p = getattr(p, name)(*args)
        moves = tuple(replace(m, op=m.op - (m.op > index)) for m in self.moves)
        return replace(self, progress=p, ops=ops, moves=moves)
