"""Assortments and workloads for evaluating planners on goods they were not tuned on.

An *assortment* is what a station packs: a few dozen goods, each with a size, an arrival
frequency and a rule for how it may rest (upright only, or on any face). ``generate_assortment``
draws one from a seed, from one of the ``FAMILIES``:

- ``grocery``: tall bottles, cartons, flat trays, cans and jars (upright only), cereal-like boxes
  and pouches (any face), sizes of real retail goods.
- ``parcel``: parcel-like boxes with sides log-uniform in 60-330 mm, a fifth of them "this side up".
- ``few-large``: two to four large goods (a third to three quarters of the crate's sides), rarely
  arriving, and many small ones (40-120 mm sides) arriving often.
- ``near-cube``: near-cubes (each side within 10% of one size, 60-220 mm), any face.

Popularity is Zipf-like: the good of rank ``k`` (1-based, ranks shuffled) arrives with frequency
proportional to ``k ** -a``, ``a`` drawn in [0.6, 1.4] per assortment. Every good fits the crate in
every orientation its rule allows, with ``clearance_m`` (10 mm) to spare along each side, so the
planner's margin and the operator's error never make a good unplaceable by itself.

A *workload* is an assortment with the station's setting (container, margin, placement error) and
a way to draw one container's arrival sequence. ``TUNING`` and ``TEST`` are generated workloads from
disjoint seed ranges; ``fixed_workloads()`` are the catalog, RS-like, cut sequences and BED-BPP
cases (docs/benchmarks.md, "Planning on unseen goods"). Everything is in metres; the sizes are
drawn in whole millimetres.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from smartpack.domain import Item
from smartpack.items import CUBE_SIDES_M, catalog_goods, fits_container
from smartpack.planning.knowledge import Knowledge

CRATE_M = (0.6, 0.4, 0.3)  # the station's crate, inner size
CLEARANCE_M = 0.010  # every generated good fits the crate with this much to spare along each side
FAMILIES = ("grocery", "parcel", "few-large", "near-cube")
TUNING_SEEDS = range(1000, 1008)  # TUNING: choose weights, thresholds and rules on these only
TEST_SEEDS = range(2000, 2008)  # TEST: run once, at the end, and report
FRESH_SEEDS = range(3000, 3008)  # FRESH: a second test set, drawn after the first had been reported
BED_BPP_SCALE = 0.5  # BED-BPP cases scaled by the euro pallet's footprint (1200 x 800 mm) to the crate's


@dataclass(frozen=True)
class Good:
    """One good of an assortment, as it is held upright (``w_m >= h_m`` footprint, ``d_m`` vertical)."""

    name: str
    w_m: float
    h_m: float
    d_m: float
    frequency: float
    """Share of the arrivals (the assortment's frequencies sum to 1)."""
    upright: bool = True
    """True: arrives and is placed this side up. False: may arrive, and rest, on any face."""

    def faces(self) -> list[tuple[float, float, float]]:
        """(w, h, d) of every distinct way it may rest: the upright one first."""
        if self.upright:
            return [(self.w_m, self.h_m, self.d_m)]
        sides = (self.w_m, self.h_m, self.d_m)
        out: list[tuple[float, float, float]] = []
        for k in (2, 0, 1):
            w, h = sorted((sides[j] for j in range(3) if j != k), reverse=True)
            if (w, h, sides[k]) not in out:
                out.append((w, h, sides[k]))
        return out

    def fits(self, container_size_m: Sequence[float], clearance_m: float = 0.0) -> bool:
        """True when it fits ``container_size_m`` less ``clearance_m`` in every way it may rest."""
        room = tuple(v - clearance_m for v in container_size_m)
        return all(fits_container(w, h, d, room) for w, h, d in self.faces())


@dataclass(frozen=True)
class Assortment:
    """Goods with their arrival frequencies; ``family`` and ``seed`` say where they came from."""

    name: str
    goods: tuple[Good, ...]
    family: str = ""
    seed: int | None = None

    def __post_init__(self) -> None:
        if not self.goods:
            raise ValueError(f"assortment {self.name!r}: expected at least one good, got none")
        if not math.isclose(sum(g.frequency for g in self.goods), 1.0, abs_tol=1e-6):
            raise ValueError(f"assortment {self.name!r}: frequencies must sum to 1, got "
                             f"{sum(g.frequency for g in self.goods):.6f}")

    def items(self) -> list[Item]:
        """The goods as items, upright (``Workload.knowledge`` tells every face)."""
        return [Item(g.w_m, g.h_m, g.d_m, 0.0, g.name) for g in self.goods]

    def is_upright(self, name: str) -> bool:
        """The rule of the good called ``name`` (an arriving item carries its good's name)."""
        for g in self.goods:
            if g.name == name:
                return g.upright
        raise ValueError(f"assortment {self.name!r}: no good named {name!r}")

    def lays_down(self, item: Item) -> bool:
        """May ``item`` (an arrival of one of these goods) rest on any face? ``Analysis.lays_down``."""
        return not self.is_upright(item.name)

    def stream(self, rng: np.random.Generator | int | None, chunk: int = 64) -> Iterator[Item]:
        """An endless arrival stream: goods drawn by frequency, each with a random measured phi.

        A good that may rest on any face arrives on one of its faces drawn uniformly (as the picker
        happened to grab it); an upright one arrives upright. Drawn in fixed chunks, so the sequence
        does not depend on how much of it a planner uses.
        """
        rng = np.random.default_rng(rng)
        p = np.array([g.frequency for g in self.goods], dtype=np.float64)
        p /= p.sum()
        faces = [g.faces() for g in self.goods]
        while True:
            picks = rng.choice(len(self.goods), size=chunk, p=p)
            face_u = rng.random(chunk)
            phis = rng.uniform(-math.pi / 2, math.pi / 2, chunk)
            for k, u, phi in zip(picks, face_u, phis):
                w, h, d = faces[k][int(u * len(faces[k]))]
                yield Item(w, h, d, float(phi), self.goods[k].name)

    def to_json(self) -> dict:
        """The assortment in millimetres (``w_mm, h_mm, d_mm``), for reports."""
        return {"name": self.name, "family": self.family, "seed": self.seed, "goods": [
            {"name": g.name, "w_mm": round(g.w_m * 1e3, 1), "h_mm": round(g.h_m * 1e3, 1),
             "d_mm": round(g.d_m * 1e3, 1), "frequency": g.frequency, "upright": g.upright} for g in self.goods]}


def zipf_frequencies(n: int, exponent: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` frequencies summing to 1, the good of rank ``k`` (shuffled) at ``k ** -exponent``."""
    ranks = rng.permutation(n) + 1
    f = ranks.astype(np.float64) ** -exponent
    return f / f.sum()


def _fitted(w: float, h: float, d: float, upright: bool, room: Sequence[float]) -> tuple[float, float, float]:
    """(w, h, d) in mm scaled down uniformly (and floored to whole mm) until it fits ``room`` (mm)."""
    L, W, H = room
    a, b = max(L, W), min(L, W)
    sides = (w, h, d)
    # The uniform factor each way it may rest allows: upright only the held one, else all three.
    ways = [(w, h, d)] if upright else [(*sorted((sides[j] for j in range(3) if j != k), reverse=True), sides[k])
                                        for k in range(3)]
    f = min([1.0] + [min(a / max(x, y), b / min(x, y), H / z) for x, y, z in ways])
    w, h, d = (max(1.0, math.floor(v * f)) for v in (w, h, d))
    return max(w, h), min(w, h), d


def _grocery(rng: np.random.Generator) -> tuple[str, float, float, float, bool]:
    """One retail good: (kind, w, h, d in mm, upright)."""
    kind = rng.choice(["bottle", "carton", "tray", "can", "box", "pouch"], p=[0.2, 0.2, 0.2, 0.15, 0.15, 0.1])
    u = rng.uniform
    if kind == "bottle":  # the bounding box of a bottle: near-square footprint, tall
        w = u(60, 110)
        return kind, w, w * u(0.85, 1.0), u(220, 330), True
    if kind == "carton":
        w = u(60, 100)
        return kind, w, w * u(0.6, 1.0), u(120, 260), True
    if kind == "tray":  # meat, cheese, ready meals: flat, this side up
        return kind, u(150, 280), u(100, 200), u(25, 70), True
    if kind == "can":
        w = u(55, 100)
        return kind, w, w, u(60, 140), True
    if kind == "box":  # cereal-like
        return kind, u(150, 300), u(50, 100), u(180, 300), False
    return kind, u(120, 250), u(80, 180), u(40, 100), False  # pouch


def _raw_goods(family: str, rng: np.random.Generator, container_mm: Sequence[float]) -> list[tuple]:
    """(kind, w, h, d in mm, upright, rank_last) of a ``family``'s goods, before fitting."""
    L, W, H = container_mm
    if family == "grocery":
        return [(*_grocery(rng), False) for _ in range(int(rng.integers(10, 31)))]
    if family == "parcel":
        out = []
        for _ in range(int(rng.integers(8, 25))):
            s = np.exp(rng.uniform(math.log(60), math.log(330), 3))
            out.append(("parcel", float(s[0]), float(s[1]), float(s[2]), bool(rng.random() < 0.2), False))
        return out
    if family == "few-large":
        large = [("large", rng.uniform(0.35, 0.75) * max(L, W), rng.uniform(0.35, 0.8) * min(L, W),
                  rng.uniform(0.3, 0.7) * H, bool(rng.random() < 0.5), True) for _ in range(int(rng.integers(2, 5)))]
        small = [("small", *(float(v) for v in rng.uniform(40, 120, 3)), bool(rng.random() < 0.5), False)
                 for _ in range(int(rng.integers(10, 26)))]
        return large + small
    if family == "near-cube":
        out = []
        for _ in range(int(rng.integers(6, 17))):
            s = math.exp(rng.uniform(math.log(60), math.log(220)))
            w, h, d = (s * v for v in rng.uniform(0.9, 1.1, 3))
            out.append(("cube", w, h, d, bool(rng.random() < 0.1), False))
        return out
    raise ValueError(f"family must be one of {', '.join(FAMILIES)}, got {family!r}")


def generate_assortment(
    rng: np.random.Generator | int,
    family: str | None = None,
    container_size_m: Sequence[float] = CRATE_M,
    clearance_m: float = CLEARANCE_M,
    name: str | None = None,
) -> Assortment:
    """An assortment drawn from ``rng``: the same seed, family and container give the same goods.

    Args:
        rng: a seed or a generator.
        family: one of ``FAMILIES``; None draws one.
        container_size_m: (L, W, H) the goods must fit, metres.
        clearance_m: room to spare along each side of the container, metres.
        name: default ``"<family>-<seed>"`` (or ``"<family>"`` from a generator).
    """
    seed = rng if isinstance(rng, int | np.integer) else None
    rng = np.random.default_rng(rng)
    if family is None:
        family = str(rng.choice(FAMILIES))
    room_mm = [1e3 * (v - clearance_m) for v in container_size_m]
    if min(room_mm) < 20:
        raise ValueError(f"container_size_m: expected sides above {clearance_m * 1e3 + 20:g} mm, got "
                         f"{[round(v * 1e3) for v in container_size_m]} mm")
    raw = _raw_goods(family, rng, [v * 1e3 for v in container_size_m])
    exponent = rng.uniform(0.6, 1.4)
    n_last = sum(r[5] for r in raw)
    # few-large: the large goods take the rarest ranks, the small ones the others (each group shuffled).
    head = zipf_frequencies(len(raw), exponent, rng)
    order = np.sort(head)[::-1]
    freqs = np.empty(len(raw))
    common = [i for i, r in enumerate(raw) if not r[5]]
    rare = [i for i, r in enumerate(raw) if r[5]]
    freqs[common] = rng.permutation(order[: len(raw) - n_last])
    freqs[rare] = rng.permutation(order[len(raw) - n_last:])
    goods = []
    for k, ((kind, w, h, d, upright, _), f) in enumerate(zip(raw, freqs)):
        w, h, d = _fitted(w, h, d, upright, room_mm)
        g = Good(f"{kind}-{k + 1:02d} {w:.0f}x{h:.0f}x{d:.0f}", w / 1e3, h / 1e3, d / 1e3, float(f), upright)
        assert g.fits(container_size_m, clearance_m), g  # _fitted guarantees it
        goods.append(g)
    label = name or (f"{family}-{seed}" if seed is not None else family)
    return Assortment(label, tuple(goods), family, None if seed is None else int(seed))


def uniform_assortment(name: str, items: Sequence[Item], upright: bool = True) -> Assortment:
    """Items as an assortment, each distinct size a good with its share of ``items`` as frequency."""
    counts: dict[tuple, int] = {}
    for it in items:
        key = (round(it.w_m, 6), round(it.h_m, 6), round(it.d_m, 6), it.name)
        counts[key] = counts.get(key, 0) + 1
    n = sum(counts.values())
    return Assortment(name, tuple(Good(nm, w, h, d, c / n, upright) for (w, h, d, nm), c in counts.items()))


# --- Cut sequences ---------------------------------------------------------------------------------

def cut_items(container_size_m: Sequence[float], rng: np.random.Generator | int, pieces: tuple[int, int] = (10, 30),
              grid_m: float = 0.010, min_side_m: float = 0.050) -> list[Item]:
    """The container guillotine-cut into boxes, shuffled: a perfect packing (of 100%) exists.

    The largest piece is cut, along one of its sides that can be (chosen in proportion to length),
    at a point on ``grid_m`` leaving both halves at least ``min_side_m``, until the number of pieces
    drawn from ``pieces`` (inclusive) is reached or no piece can be cut. Each piece keeps its cut
    orientation (``d_m`` vertical), so the perfect packing needs no item turned over.
    """
    rng = np.random.default_rng(rng)
    units = [round(v / grid_m) for v in container_size_m]
    m = round(min_side_m / grid_m)
    boxes = [tuple(units)]
    target = int(rng.integers(pieces[0], pieces[1] + 1))
    while len(boxes) < target:
        boxes.sort(key=lambda b: (-(b[0] * b[1] * b[2]), b))
        cuttable = [(i, b) for i, b in enumerate(boxes) if max(b) >= 2 * m]
        if not cuttable:
            break
        i, b = cuttable[0]
        axes = [a for a in range(3) if b[a] >= 2 * m]
        lengths = np.array([b[a] for a in axes], dtype=np.float64)
        axis = axes[int(rng.choice(len(axes), p=lengths / lengths.sum()))]
        at = int(rng.integers(m, b[axis] - m + 1))
        lo, hi = list(b), list(b)
        lo[axis], hi[axis] = at, b[axis] - at
        boxes[i:i + 1] = [tuple(lo), tuple(hi)]
    order = rng.permutation(len(boxes))
    out = []
    for k in order:
        x, y, z = (v * grid_m for v in boxes[k])
        out.append(Item(max(x, y), min(x, y), z, 0.0, "cut"))
    return out


# --- BED-BPP ---------------------------------------------------------------------------------------

def bed_bpp_assortment(path: str | Path, scale: float = BED_BPP_SCALE,
                       container_size_m: Sequence[float] = CRATE_M) -> Assortment:
    """The BED-BPP orders' cases scaled by ``scale``: each distinct case size a good, upright, with its share
    of all cases as frequency. Cases that do not fit ``container_size_m`` less ``CLEARANCE_M`` are left out."""
    try:
        orders = json.loads(Path(path).read_text())
        cases = [c for o in orders.values() for c in o["item_sequence"].values()]
        sizes = [(c["length/mm"], c["width/mm"], c["height/mm"]) for c in cases]
    except (OSError, ValueError, KeyError, AttributeError, TypeError) as exc:
        raise ValueError(f"{path}: not a BED-BPP orders file ({exc})") from None
    items = []
    for l_mm, w_mm, h_mm in sizes:
        w, h, d = (scale * v / 1e3 for v in (max(l_mm, w_mm), min(l_mm, w_mm), h_mm))
        if Good("", w, h, d, 1.0).fits(container_size_m, CLEARANCE_M):
            items.append(Item(w, h, d, 0.0, f"case {w * 1e3:.0f}x{h * 1e3:.0f}x{d * 1e3:.0f}"))
    if not items:
        raise ValueError(f"{path}: no case fits the container at scale {scale:g}")
    a = uniform_assortment("bed-bpp", items)
    return dataclasses.replace(a, family="bed-bpp")


# --- Workloads -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Workload:
    """An assortment in the station's setting, and how one container's arrivals are drawn.

    ``kind``: ``"stream"`` (goods drawn by frequency), ``"rs"`` (every side drawn from
    ``CUBE_SIDES_M``, as ``smartpack.items.random_cube_items``) or ``"cut"`` (``cut_items``).
    """

    name: str
    assortment: Assortment | None
    """None for cut sequences: every container is its own set of pieces, there are no goods to tell."""
    container_size_m: tuple[float, float, float] = CRATE_M
    margin_m: float = 0.005
    error_m: float = 0.003
    error_rad: float = math.radians(3.0)
    kind: str = "stream"

    @property
    def exact(self) -> bool:
        """No placement error: the bin-packing literature's setting (RS-like, cut), always packed on the
        exact height map, whatever sensing a sweep asks for."""
        return self.error_m == 0 and self.error_rad == 0

    def sensing(self, wanted: str) -> str:
        """The sensing this workload is packed with when a sweep asks for ``wanted``."""
        return "ideal" if self.exact else wanted

    def goods(self) -> list[Item]:
        """The goods, upright (nothing for cut sequences)."""
        return self.assortment.items() if self.assortment is not None else []

    def knowledge(self) -> Knowledge:
        """The assortment as the planner is told it (``pack_container(knowledge=...)``): every face a
        good may arrive on, with its share of the good's frequency (nothing for cut sequences)."""
        if self.assortment is None:
            return Knowledge()
        faces = [(Item(w, h, d, 0.0, g.name), g.frequency / len(g.faces())) for g in self.assortment.goods
                 for w, h, d in g.faces()]
        return Knowledge.assortment([it for it, _ in faces], [f for _, f in faces])

    def container_items(self, rng: np.random.Generator | int) -> list[Item]:
        """One container's arrival sequence: finite, and more than the container holds (unless ``cut``)."""
        rng = np.random.default_rng(rng)
        if self.kind == "cut":
            return cut_items(self.container_size_m, rng)
        if self.kind == "rs":
            s = rng.choice(np.asarray(CUBE_SIDES_M), size=(400, 3))
            source = (Item(float(max(a, b)), float(min(a, b)), float(c), 0.0, "box") for a, b, c in s)
        elif self.kind == "stream" and self.assortment is not None:
            source = self.assortment.stream(rng)
        else:
            raise ValueError(f"workload {self.name!r}: kind must be stream (with an assortment), rs or cut, "
                             f"got {self.kind!r}")
        L, W, H = self.container_size_m
        room, out, volume = L * W * H, [], 0.0
        for it in source:  # stop once the items exceed the container: the last one can never be packed
            out.append(it)
            volume += it.w_m * it.h_m * it.d_m
            if volume > room:
                return out
        return out  # pragma: no cover (rs draws 400 boxes, over 400 L)


def generated_set(label: str, seeds: Sequence[int], container_size_m: Sequence[float] = CRATE_M) -> list[Workload]:
    """One workload per seed, the families in turn (``FAMILIES[i % 4]``), named ``<label>-<seed>-<family>``."""
    out = []
    for i, seed in enumerate(seeds):
        family = FAMILIES[i % len(FAMILIES)]
        a = generate_assortment(int(seed), family, container_size_m, name=f"{label}-{seed}-{family}")
        out.append(Workload(a.name, a, tuple(container_size_m)))
    return out


def tuning_set() -> list[Workload]:
    """The assortments any weight, threshold or rule is chosen on (seeds ``TUNING_SEEDS``)."""
    return generated_set("tune", TUNING_SEEDS)


def held_out_set() -> list[Workload]:
    """The assortments reported on and never tuned on (seeds ``TEST_SEEDS``)."""
    return generated_set("test", TEST_SEEDS)


def fresh_set() -> list[Workload]:
    """A second held-out set (seeds ``FRESH_SEEDS``): never tuned on, first run for the final report."""
    return generated_set("fresh", FRESH_SEEDS)


def fixed_workloads(bed_bpp: str | Path | None = None) -> list[Workload]:
    """The catalog, RS-like, cut sequences and, given the orders file ``bed_bpp``, the BED-BPP cases.

    - catalog: ``smartpack/sim/catalog.csv``, every good equally often, upright; the crate, margin
      5 mm, error +-3 mm / +-3 deg (the paper's Table 2 setting).
    - rs: a 400 mm cube, sides from {80, 120, 160, 200} mm, margin 0, no error (as bench_plan.py).
    - cut: the crate cut into 10-30 boxes, margin 0, no error, so that 100% is reachable.
    - bed-bpp: the BED-BPP cases scaled by ``BED_BPP_SCALE``, the crate, margin 5 mm, +-3 mm / +-3 deg.
    """
    cube = (0.4, 0.4, 0.4)
    catalog = uniform_assortment("catalog", catalog_goods(CRATE_M))
    rs_items = [Item(float(max(a, b)), float(min(a, b)), float(c), 0.0, "box")
                for a in CUBE_SIDES_M for b in CUBE_SIDES_M for c in CUBE_SIDES_M]
    out = [
        Workload("catalog", dataclasses.replace(catalog, family="catalog")),
        Workload("rs", dataclasses.replace(uniform_assortment("rs", rs_items), family="rs"), cube, 0.0, 0.0, 0.0,
                 "rs"),
        Workload("cut", None, CRATE_M, 0.0, 0.0, 0.0, "cut"),  # each container its own pieces: no assortment
    ]
    if bed_bpp is not None:
        out.append(Workload("bed-bpp", bed_bpp_assortment(bed_bpp)))
    return out


def check_set() -> list[Workload]:
    """Workloads that only check: no weight, threshold or rule was chosen with them in view.

    - check-chilled: 40 chilled goods with the sizes of real products (``check_chilled.csv``, made up
      after the planners' rules were chosen), popularity Zipf-like (exponent 0.8, a random rank), all
      upright; the crate, margin 5 mm, error +-3 mm / +-3 deg (the setting of the issue's chilled-goods
      report).
    """
    text = resources.files("smartpack.sim").joinpath("check_chilled.csv").read_text()
    rows = list(csv.DictReader(text.splitlines()))
    total = sum(float(r["frequency"]) for r in rows)  # written to 4 decimals: normalised here
    goods = []
    for r in rows:
        w, h, d = (float(r[k]) / 1000.0 for k in ("w_mm", "h_mm", "d_mm"))
        goods.append(Good(r["name"], max(w, h), min(w, h), d, float(r["frequency"]) / total))
    return [Workload("check-chilled", Assortment("check-chilled", tuple(goods), family="chilled"))]


SETS = ("tuning", "test", "fresh", "fixed", "check", "all")


def workload_set(name: str, bed_bpp: str | Path | None = None) -> list[Workload]:
    """``tuning``, ``test``, ``fresh``, ``fixed``, ``check`` or ``all`` (fixed, then tuning, test and fresh)."""
    if name == "tuning":
        return tuning_set()
    if name == "test":
        return held_out_set()
    if name == "fresh":
        return fresh_set()
    if name == "fixed":
        return fixed_workloads(bed_bpp)
    if name == "check":
        return check_set()
    if name == "all":
        return fixed_workloads(bed_bpp) + tuning_set() + held_out_set() + fresh_set()
    raise ValueError(f"set must be one of {', '.join(SETS)}, got {name!r}")
