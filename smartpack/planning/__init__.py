"""Placement planners on the container's height map (paper section 4), selectable by name.

Every planner is ``plan(hm, item, config, rng=None, goods=()) -> Placement`` with ``config`` a
``PlanningConfig`` and ``goods`` what is known of the goods to come (a ``knowledge.Knowledge``: the
assortment or the rest of the order; a plain sequence of ``Item``s is an assortment). Only
``smart`` uses it, to look ahead (``lookahead.py``); a falsy ``Placement`` (with a reason) means
no feasible placement.
"""

from __future__ import annotations

from collections.abc import Callable

from smartpack.domain import Item, Placement
from smartpack.planning.baselines import plan_dbl, plan_dbl_nosupport, plan_hm, plan_hm_nosupport
from smartpack.planning.de import plan_de
from smartpack.planning.exact import plan_exact
from smartpack.planning.smart import plan_smart

PLANNERS: dict[str, Callable[..., Placement]] = {
    "smart": plan_smart,  # the project's default (docs/planning.md)
    "exact": plan_exact,  # global minimum of eq. (1)
    "de": plan_de,  # the paper: differential evolution on eq. (1)
    "dbl": plan_dbl,  # deepest-bottom-left baseline, stable positions only
    "hm": plan_hm,  # height-map minimisation baseline (Wang & Hauser 2019), stable positions only
    "dbl-nosupport": plan_dbl_nosupport,  # the baselines without the support check: items may tip
    "hm-nosupport": plan_hm_nosupport,
}


def get_planner(name: str) -> Callable[..., Placement]:
    try:
        return PLANNERS[name]
    except KeyError:
        raise ValueError(f"unknown planner {name!r} (expected one of: {', '.join(PLANNERS)})") from None


__all__ = ["PLANNERS", "get_planner", "Item", "Placement"]
