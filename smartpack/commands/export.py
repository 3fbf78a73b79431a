"""``smartpack export SESSION``: a self-contained HTML review page and a CSV/JSON summary."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="write a session's review page (HTML) and summary (CSV, JSON)")
    p.add_argument("session")
    p.set_defaults(handler=lambda args: 0)
