"""The planners' names, for code that checks a name without loading the planners.

``smartpack.planning`` imports every planner, and with ``de`` SciPy's optimiser; the configuration,
the sources and the recorder only need to know which names exist. ``smartpack.planning.PLANNERS``
holds the same names in the same order (a test checks it).
"""

from __future__ import annotations

PLANNER_NAMES: tuple[str, ...] = ("smart", "exact", "de", "dbl", "hm", "dbl-nosupport", "hm-nosupport")


def check_planner_name(name: str) -> str:
    """``name`` if it is a planner's name; else ValueError saying which names there are."""
    if name not in PLANNER_NAMES:
        raise ValueError(f"unknown planner {name!r} (expected one of: {', '.join(PLANNER_NAMES)})")
    return name
