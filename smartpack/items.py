"""Item sequences: the Items CSV (``seq,name,w_mm,h_mm,d_mm``) and the simulator's catalog.

Sizes are millimetres in the files and metres in ``Item``. One container per ``seq``, items in
arrival order.
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Iterator
from importlib import resources
from pathlib import Path

import numpy as np

from smartpack.domain import Item

ITEMS_COLUMNS = ("seq", "name", "w_mm", "h_mm", "d_mm")
MIN_SIDE_MM = 1.0  # a good's side in an items or orders CSV, at least
NUMBER_GROUP = re.compile(r"[+-]?\d{1,18}")  # a group name read as a number (longer: a name, under int()'s digit limit)


def _size(row: dict, key: str, where: str) -> float:
    text = (row.get(key) or "").strip()
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{where}: {key} must be a number in mm, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{where}: {key} must be positive, got {text!r}")
    if v < MIN_SIDE_MM:  # no good the picker camera measures is this thin: most likely metres, not mm
        raise ValueError(f"{where}: {key} must be at least {MIN_SIDE_MM:g} mm (sizes are in mm), got {text!r}")
    return v


def fits_container(w_m: float, h_m: float, d_m: float, container_size_m) -> bool:
    """True when a ``w x h`` footprint fits the floor at 0 or 90 deg and ``d`` fits under H_max."""
    L, W, H = container_size_m
    a, b = max(w_m, h_m), min(w_m, h_m)
    return a <= max(L, W) + 1e-9 and b <= min(L, W) + 1e-9 and d_m <= H + 1e-9


def read_items_csv(path: str | Path, container_size_m=None) -> list[tuple[str, list[Item]]]:
    """(seq, items) per container from an Items CSV, in order of first appearance.

    Raises ValueError naming the file, the row and the field for: a missing file, an empty file,
    missing columns, a non-numeric or non-positive size, an empty ``seq``, or (with
    ``container_size_m``) an item that fits the container in no orientation.
    """
    return read_grouped_csv(path, "seq", "items", container_size_m)


def read_grouped_csv(
    path: str | Path, group: str, what: str, container_size_m=None
) -> list[tuple[str, list[Item]]]:
    """(group, items) from a CSV with the header ``GROUP,name,w_mm,h_mm,d_mm``, in order of first appearance.

    The items CSV (``group="seq"``) and the orders CSV (``group="order"``, ``smartpack.orders``)
    share these rules; ``what`` names the file's kind in the messages ("items", "orders"). A group
    that is an integer is normalised ("01" and "1" are one group). Raises ValueError naming the
    file, the row and the field (see ``read_items_csv``).
    """
    columns = (group, *ITEMS_COLUMNS[1:])
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ValueError(f"{path}: no such {what} file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot read ({exc})") from None
    if not text.strip():
        raise ValueError(f"{path}: empty {what} file (expected a header {','.join(columns)})")
    # The csv module splits the lines itself (a StringIO with newline=""): a quoted line break stays in its
    # field, and only \n, \r and \r\n end a line (a name may hold U+2028). ``lines`` are the same lines, so
    # a message can name the line a row starts on.
    lines = io.StringIO(text, newline="").readlines()
    reader = csv.DictReader(io.StringIO(text, newline=""))
    groups: dict[str, list[Item]] = {}
    first_unread = 1  # the line the csv module reads next: where a row it cannot read starts
    try:
        header = [c.strip().replace("\r", "\\r").replace("\n", "\\n") for c in (reader.fieldnames or [])]
        twice = [c for c in columns if header.count(c) > 1]
        if twice:
            raise ValueError(f"{path}: column {twice[0]} appears twice in the header")
        missing = [c for c in columns if c not in header]
        if missing:
            raise ValueError(
                f"{path}: missing column {missing[0]} (expected header {','.join(columns)}, got {','.join(header)})"
            )
        reader.fieldnames = header
        first_unread = reader.line_num + 1
        for row in reader:
            # The file's lines, as an editor numbers them (blank lines too, which the csv module skips).
            last = reader.line_num
            start = next((k for k in range(first_unread, last) if lines[k - 1].strip()), last)
            where = f"{path}: row {last}" if start == last else (
                f"{path}: rows {start}-{last} (one row: a quoted line break, or a quote left open)")
            if None in row:
                raise ValueError(f"{where}: more fields than the header has")
            key = (row[group] or "").strip()
            if not key:
                raise ValueError(f"{where}: {group} is empty")
            if NUMBER_GROUP.fullmatch(key):  # \d: the decimal digits int() takes ("²" is a digit, not decimal)
                key = str(int(key))  # "01" and "1" are one group
            w, h, d = (_size(row, k, where) / 1000.0 for k in ("w_mm", "h_mm", "d_mm"))
            name = (row["name"] or "").strip()
            if container_size_m is not None and not fits_container(w, h, d, container_size_m):
                L, W, H = (v * 1000 for v in container_size_m)
                raise ValueError(
                    f"{where}: item {name!r} ({w * 1e3:g} x {h * 1e3:g} x {d * 1e3:g} mm) is larger than the "
                    f"container ({L:g} x {W:g} x {H:g} mm)"
                )
            groups.setdefault(key, []).append(Item(max(w, h), min(w, h), d, 0.0, name))
            first_unread = reader.line_num + 1
    except csv.Error as exc:  # e.g. a quote never closed: the rest of the file runs into one field
        raise ValueError(f"{path}: row {first_unread}: not a readable CSV row ({exc}; a quote left open?)") from None
    if not groups:
        raise ValueError(f"{path}: no items (only a header)")
    return list(groups.items())


def load_catalog(container_size_m=None) -> list[tuple[str, float, float, float]]:
    """The simulator's catalog of chilled retail goods: (name, w, h, d) in metres.

    With ``container_size_m``, only the goods that fit that container.
    """
    text = resources.files("smartpack.sim").joinpath("catalog.csv").read_text()
    rows = []
    for row in csv.DictReader(text.splitlines()):
        w, h, d = (float(row[k]) / 1000.0 for k in ("w_mm", "h_mm", "d_mm"))
        if container_size_m is None or fits_container(w, h, d, container_size_m):
            rows.append((row["name"], max(w, h), min(w, h), d))
    return rows


def catalog_goods(container_size_m=None) -> list[Item]:
    """The catalog's goods as items (the simulated station's assortment), those that fit ``container_size_m``."""
    return [Item(w, h, d, 0.0, name) for name, w, h, d in load_catalog(container_size_m)]


def catalog_stream(rng: np.random.Generator | int | None, container_size_m=None, chunk: int = 64) -> Iterator[Item]:
    """An endless stream of catalog items, each with a random measured phi (the paper's virtual objects).

    Drawn in fixed chunks, so the sequence does not depend on how much of it a planner uses.
    """
    rng = np.random.default_rng(rng)
    catalog = load_catalog(container_size_m)
    if not catalog:
        raise ValueError("catalog: no item fits the container")
    while True:
        picks = rng.integers(0, len(catalog), chunk)
        phis = rng.uniform(-math.pi / 2, math.pi / 2, chunk)
        for k, phi in zip(picks, phis):
            name, w, h, d = catalog[k]
            yield Item(w, h, d, float(phi), name)


CUBE_SIDES_M = (0.08, 0.12, 0.16, 0.20)  # the RS-like setting's box sides


def cube_assortment(sides_m=CUBE_SIDES_M) -> list[Item]:
    """``random_cube_items``' boxes with their frequencies: each box once per ordered draw of its sides."""
    return [Item(float(max(a, b)), float(min(a, b)), float(c), 0.0, "box") for a in sides_m for b in sides_m
            for c in sides_m]


def random_cube_items(n: int, rng: np.random.Generator | int | None, sides_m=CUBE_SIDES_M) -> list[Item]:
    """``n`` boxes with every side drawn from ``sides_m`` (the RS-like benchmark setting)."""
    rng = np.random.default_rng(rng)
    s = rng.choice(np.asarray(sides_m), size=(n, 3))
    return [Item(float(max(a, b)), float(min(a, b)), float(c), 0.0, "box") for a, b, c in s]
