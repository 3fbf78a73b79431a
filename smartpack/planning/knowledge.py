"""What the planner is told about the goods that may come: nothing, the assortment, or the order.

- ``none``: nothing; the planner plans the item alone (``smart`` is then its greedy self).
- ``assortment``: the goods that may arrive, each with its arrival frequency (a station's
  ``planning.goods_m``, a simulation's catalog, an items file's goods with their counts).
- ``order``: the goods still to come for this container, as a multiset (their arrival order is
  not known).

The lookahead (``lookahead.py``) samples futures from it: goods drawn by frequency, or the rest of
the order shuffled.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from smartpack.domain import Item

KNOWLEDGE = ("none", "assortment", "order")


@dataclass(frozen=True)
class Knowledge:
    """What is known of the goods to come; falsy when nothing is."""

    kind: str = "none"
    """One of ``KNOWLEDGE``."""
    goods: tuple[Item, ...] = ()
    """assortment: each good once; order: every item still to come."""
    weights: tuple[float, ...] = ()
    """assortment: relative arrival frequency of each good (any positive scale); empty: all equal."""

    def __post_init__(self) -> None:
        if self.kind not in KNOWLEDGE:
            raise ValueError(f"knowledge must be one of {', '.join(KNOWLEDGE)}, got {self.kind!r}")
        if self.weights and len(self.weights) != len(self.goods):
            raise ValueError(f"knowledge: {len(self.weights)} weights for {len(self.goods)} goods")
        if not all(math.isfinite(w) and w > 0 for w in self.weights):
            raise ValueError(f"knowledge: weights must be positive and finite, got {list(self.weights)}")
        if self.kind == "order" and self.weights:
            raise ValueError("knowledge: an order lists its items; it has no weights")

    def __bool__(self) -> bool:
        return self.kind != "none" and bool(self.goods)

    @classmethod
    def of(cls, goods: Knowledge | Sequence[Item] | None) -> Knowledge:
        """``goods`` as knowledge: a ``Knowledge`` as it is; a sequence of items an assortment in
        which each entry is one arrival (a shape listed twice comes twice as often); empty: none."""
        if isinstance(goods, Knowledge):
            return goods
        return cls.assortment(goods or ())

    @classmethod
    def assortment(cls, items: Sequence[Item], weights: Sequence[float] | None = None) -> Knowledge:
        """An assortment; without ``weights`` each item of ``items`` counts as one arrival, so a shape
        listed ``n`` times has frequency ``n`` (an items file's goods with their counts)."""
        if not items:
            return cls()
        if weights is not None:
            return cls("assortment", tuple(items), tuple(float(w) for w in weights))
        counts: dict[tuple[float, float, float], list] = {}
        for it in items:
            counts.setdefault((it.w_m, it.h_m, it.d_m), [it, 0])[1] += 1
        return cls("assortment", tuple(g for g, _ in counts.values()), tuple(float(n) for _, n in counts.values()))

    @classmethod
    def order(cls, items: Sequence[Item]) -> Knowledge:
        """The items still to come of an order (none left: nothing known)."""
        return cls("order", tuple(items)) if items else cls()

    def without(self, items: Sequence[Item]) -> Knowledge:
        """An order less ``items`` (placed, or the one being planned): each takes away the order's item
        nearest to it in size. An assortment is returned as it is."""
        if self.kind != "order":
            return self
        rest = list(self.goods)
        for it in items:
            if not rest:
                break
            k = min(range(len(rest)), key=lambda n: abs(rest[n].w_m - it.w_m) + abs(rest[n].h_m - it.h_m)
                    + abs(rest[n].d_m - it.d_m))
            del rest[k]
        return Knowledge.order(rest)

    def sample(self, rng: np.random.Generator, n: int) -> list[Item]:
        """A sampled future of at most ``n`` items: the order's rest shuffled, or ``n`` draws by frequency."""
        if not self:
            return []
        if self.kind == "order":
            k = rng.permutation(len(self.goods))[:n]
            return [self.goods[i] for i in k]
        p = np.asarray(self.weights or [1.0] * len(self.goods), dtype=np.float64)
        k = rng.choice(len(self.goods), size=n, p=p / p.sum())
        return [self.goods[i] for i in k]


def session_knowledge(goods: Sequence[Item], planning) -> Knowledge:
    """What a session's planner is told, from the session's goods (``session_start``'s) and its
    ``PlanningConfig``: the configured order or assortment with its frequencies when the goods are the
    configured ones, else the goods as an assortment (the simulator's catalog, a played-back session's).

    The live Station and replay both call this, so a replayed plan is told what the live one was.
    """
    def shapes(items: Sequence[Item]) -> list[tuple[float, float, float]]:
        return [(g.w_m, g.h_m, g.d_m) for g in items]  # a journal keeps the sizes, not the names

    if shapes(goods) == shapes(planning.goods()):
        return planning.knowledge()
    return Knowledge.assortment(goods)
