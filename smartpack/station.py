"""Station configuration: cameras, extrinsics, picker geometry, container and planning defaults.

Loaded from ``station.toml`` into frozen dataclasses. Every quantity is SI (metres, radians) and
its key carries the unit (``z_picker_m``). Unknown keys, missing keys, wrong types, values that
are not finite, non-positive sizes and values past a sanity bound (``MAX_*``) fail at load with a
message naming the key; only keys added after the first release (``_ADDED_KEYS``) may be missing,
and then take their default.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import math
import os
import shutil
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w
import tomlkit
import tomlkit.exceptions

from smartpack.depth_noise import D435_BASELINE_M, D435_SUBPIXEL_RMS_PX
from smartpack.domain import Item
from smartpack.geometry import Intrinsics, check_transform, make_T
from smartpack.items import fits_container
from smartpack.orders import ShelfConfig
from smartpack.placement_check import PlacementCheck
from smartpack.planner_names import check_planner_name

# A D435 depth stream at 1280x720 reports a focal length near 640 px and a principal point a few
# pixels off the image centre (values of this order are read from real units' factory calibration).
D435_INTRINSICS_1280 = Intrinsics(width=1280, height=720, fx=642.6, fy=642.6, ppx=637.4, ppy=361.8)
# The simulated station's cameras when station.toml names no serial (smartpack/sources/sim.py); its
# recordings carry these serials, so a recording's camera is known by them (smartpack/replay.py).
SIM_SERIALS = {"picker": "SIMPICKER", "container": "SIMCONTAINER"}


def _default_T_container_camera() -> tuple[tuple[float, ...], ...]:
    # Camera 1.0 m above the floor centre of the default crate, looking straight down:
    # camera x = container x, camera y = -container y, camera z = -container z.
    R = np.diag([1.0, -1.0, -1.0])
    return tuple(tuple(row) for row in make_T(R, np.array([0.30, 0.20, 1.00])).tolist())


@dataclass(frozen=True)
class IntrinsicsConfig:
    width: int = D435_INTRINSICS_1280.width  # D435 depth stream at 1280x720 (paper section 5.1)
    height: int = D435_INTRINSICS_1280.height
    fx: float = D435_INTRINSICS_1280.fx  # typical D435 factory calibration at 1280x720
    fy: float = D435_INTRINSICS_1280.fy
    ppx: float = D435_INTRINSICS_1280.ppx
    ppy: float = D435_INTRINSICS_1280.ppy

    def to_intrinsics(self) -> Intrinsics:
        return Intrinsics(self.width, self.height, self.fx, self.fy, self.ppx, self.ppy)


@dataclass(frozen=True)
class CameraConfig:
    serial: str = ""  # empty: any camera (simulator / single recording)
    depth_scale_m: float = 0.001  # D435 default depth unit, 1 mm per z16 count
    baseline_m: float = D435_BASELINE_M  # the noise model's (smartpack.depth_noise)
    subpixel_rms_px: float = D435_SUBPIXEL_RMS_PX
    intrinsics: IntrinsicsConfig = field(default_factory=IntrinsicsConfig)


@dataclass(frozen=True)
class ContainerCameraConfig(CameraConfig):
    T_container_camera: tuple[tuple[float, ...], ...] = field(default_factory=_default_T_container_camera)
    """4x4 rigid transform, camera frame -> container frame, metres (docs/conventions.md)."""

    @property
    def T(self) -> np.ndarray:
        return np.array(self.T_container_camera, dtype=np.float64)


@dataclass(frozen=True)
class PickerConfig:
    z_picker_m: float = 1.0  # Z_picker: lowest point of the picker from the lens (docs/architecture.md)
    d_obj_m: float = 0.3  # D_obj: the deepest object the station handles (docs/architecture.md)
    a_min_m2: float = 0.0004  # A_min: 20 x 20 mm, the smallest cross-section worth a contour
    # Stereo matching grows a foreground edge by 0-1 px (mean 0.5 px) into the background; the
    # measurement removes this much from every side. `smartpack calibrate picker` refines it.
    edge_bias_px: float = 0.5


@dataclass(frozen=True)
class ContainerConfig:
    inner_size_m: tuple[float, float, float] = (0.600, 0.400, 0.300)  # crate L x W x H (docs/architecture.md)


@dataclass(frozen=True)
class PlanningConfig:
    planner: str = "smart"  # the project's own planner (docs/planning.md)
    margin_m: float = 0.005  # object boundary margin, 5 mm (issue 3, paper section 5.2 used 1-5 mm)
    resolution_m: float = 0.002  # height-map cell size (the paper used 1 mm)
    h_quantum_m: float = 0.010  # h_thres quantisation, 10 mm (paper section 5.2)
    k1: float = 1000.0  # K1 of eq. (1), per mm of h_thres (paper section 4.1)
    k2: float = 1.0  # K2 of eq. (1), per mm of distance (paper section 4.1)
    eq1_walls: str = "corner"  # "corner": walls x=0, y=0 count as segments; "none": literal (docs/planning.md)
    yaws: str = "axis"  # "axis": 0/90 deg in the container; "zero": w along x only (docs/planning.md)
    de_runs: int = 3  # DE runs, best kept (paper section 4.2.4)
    # "lampinen": A_f as a constraint handled as in the paper's DE reference [27] (SciPy's constraints);
    # "penalty": 1,000,000 for every infeasible candidate and nothing else (docs/planning.md). Added
    # after the first release.
    de_constraint: str = "lampinen"
    # The station's assortment: [w, h, d] of each good as held (metres), optionally with its arrival
    # frequency as a fourth number, [w, h, d, frequency] (any positive scale; missing: 1). smart looks
    # ahead by sampling goods from it (docs/planning.md, "Lookahead"). Empty: not known. Added after
    # the first release; frequencies later still (older files list three numbers per good).
    goods_m: tuple[tuple[float, ...], ...] = ()
    # The order being packed, where one is given: [w, h, d] of each of its items (metres, as held).
    # When set it is what smart looks ahead with (the items not yet placed), instead of goods_m.
    # Added after the first release.
    order_m: tuple[tuple[float, ...], ...] = ()
    # Sampled futures per candidate position when smart looks ahead (docs/planning.md, "Lookahead");
    # 0: greedy even when goods are known. Added after the first release.
    rollouts: int = 8

    def goods(self) -> tuple[Item, ...]:
        """``goods_m`` as planner items (``w_m`` the longer footprint side, as measured items have it)."""
        return tuple(Item(max(g[0], g[1]), min(g[0], g[1]), g[2]) for g in self.goods_m)

    def knowledge(self):
        """What the station knows of the goods to come (a ``smartpack.planning.knowledge.Knowledge``):
        the order (``order_m``) where given, else the assortment with its frequencies (``goods_m``),
        else nothing."""
        from smartpack.planning.knowledge import Knowledge  # the configuration does not import the planners

        if self.order_m:
            return Knowledge.order([Item(max(w, h), min(w, h), d) for w, h, d in self.order_m])
        return Knowledge.assortment(self.goods(), [g[3] if len(g) > 3 else 1.0 for g in self.goods_m])


@dataclass(frozen=True)
class StationConfig:
    picker_camera: CameraConfig = field(default_factory=CameraConfig)
    container_camera: ContainerCameraConfig = field(default_factory=ContainerCameraConfig)
    picker: PickerConfig = field(default_factory=PickerConfig)
    container: ContainerConfig = field(default_factory=ContainerConfig)
    planning: PlanningConfig = field(default_factory=PlanningConfig)
    # The placement check's tolerances and auto-confirm (smartpack/placement_check.py). Added after
    # the first release.
    placement_check: PlacementCheck = field(default_factory=PlacementCheck)
    # The staging shelf beside the crate (smartpack/orders.py, ShelfConfig): its slots (0: none, an item
    # that does not fit opens the next crate) and a slot's footprint. Added after the first release.
    shelf: ShelfConfig = field(default_factory=ShelfConfig)

    def __post_init__(self) -> None:
        _validate(self)

    def camera_serial(self, role: str) -> str:
        """The serial the ``role`` camera ("picker", "container") records with: station.toml's, or the
        simulator's (``SIM_SERIALS``) where it names none."""
        return getattr(self, f"{role}_camera").serial or SIM_SERIALS[role]

    def to_toml(self) -> str:
        return tomli_w.dumps(dataclasses.asdict(self))

    def save(self, path: str | Path) -> None:
        Path(path).write_text(self.to_toml())


# Keys added after the first release: files written before them (older recordings) may lack them,
# and the default applies. For goods_m that is the old behaviour (no goods known), for
# placement_check the default tolerances and no auto-confirm, for shelf no shelf (0 slots), for
# shelf.keep none kept (an item waits only when it fits nowhere); for
# de_constraint it is not (files of its day meant "penalty"): de sessions recorded before it
# replay with differences, as smart's do since the support tolerance changed (docs/recordings.md).
_ADDED_KEYS = {"planning.goods_m", "planning.de_constraint", "planning.order_m", "planning.rollouts", "placement_check",
               "shelf", "shelf.keep"}

# Keys that must be strictly positive (sizes, scales, focal lengths).
_POSITIVE = {
    "depth_scale_m", "baseline_m", "fx", "fy", "width", "height", "z_picker_m", "d_obj_m",
    "a_min_m2", "inner_size_m", "resolution_m", "h_quantum_m", "de_runs",
    "offset_m", "yaw_rad", "top_m", "still_s",
}
_NON_NEGATIVE = {"margin_m", "subpixel_rms_px", "k1", "k2"}
_CHOICES = {"eq1_walls": ("corner", "none"), "yaws": ("axis", "zero"), "de_constraint": ("lampinen", "penalty")}
# Upper bounds: a value past these is a typo, and some would exhaust memory or never finish (a
# 100 m crate's height map at 2 mm is 2.5e9 cells).
MAX_CONTAINER_SIDE_M = 2.0  # beyond any packing-station container (a Euro pallet is 1.2 x 0.8 m)
MAX_IMAGE_SIDE_PX = 4096  # beyond any RealSense depth stream (the D435's largest is 1280 x 720)
EDGE_BIAS_RANGE_PX = (-1.0, 3.0)  # stereo edge fattening is 0-1 px; beyond: something else (calibration's range)
MAX_DE_RUNS = 100  # the paper runs DE 3 times; each run takes about 0.1 s
MAX_ROLLOUTS = 1000  # rollouts per candidate; each takes a few ms (docs/planning.md, "Lookahead")


def _is_size(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v > 0


def _validate(cfg: StationConfig) -> None:
    def walk(obj: Any, path: str) -> None:
        for f in dataclasses.fields(obj):
            value, key = getattr(obj, f.name), f"{path}{f.name}"
            if dataclasses.is_dataclass(value):
                walk(value, key + ".")
                continue
            values = value if isinstance(value, tuple) else (value,)
            if f.name in ("goods_m", "order_m"):
                lengths = (3, 4) if f.name == "goods_m" else (3,)
                what = "[w, h, d] or [w, h, d, frequency]" if f.name == "goods_m" else "[w, h, d]"
                for n, good in enumerate(value):
                    if len(good) not in lengths or not all(_is_size(v) for v in good):
                        raise ValueError(f"station config: {key}[{n}] must be {what}, positive, got {list(good)}")
            if not all(math.isfinite(v) for v in _numbers(values)):
                raise ValueError(f"station config: {key} must be finite, got {value!r}")
            if f.name in _POSITIVE and not all(isinstance(v, int | float) and v > 0 for v in values):
                raise ValueError(f"station config: {key} must be positive, got {value!r}")
            if f.name in _NON_NEGATIVE and not all(v >= 0 for v in values):
                raise ValueError(f"station config: {key} must be >= 0, got {value!r}")
            if f.name in _CHOICES and value not in _CHOICES[f.name]:
                raise ValueError(f"station config: {key} must be one of {', '.join(_CHOICES[f.name])}, got {value!r}")

    walk(cfg, "")
    try:
        check_transform(cfg.container_camera.T, "container_camera.T_container_camera")
    except ValueError as exc:
        raise ValueError(f"station config: {exc}") from None
    p = cfg.picker
    if p.d_obj_m >= p.z_picker_m:
        raise ValueError(
            f"station config: picker.d_obj_m ({p.d_obj_m}) must be below picker.z_picker_m ({p.z_picker_m})"
        )
    if cfg.planning.resolution_m > 0.005 or cfg.planning.resolution_m < 0.001:
        raise ValueError(f"station config: planning.resolution_m must be 0.001-0.005, got {cfg.planning.resolution_m}")
    size = cfg.container.inner_size_m
    if max(size) > MAX_CONTAINER_SIDE_M:
        raise ValueError(
            f"station config: container.inner_size_m must be at most {MAX_CONTAINER_SIDE_M:g} m a side, "
            f"got {list(size)}"
        )
    m = cfg.planning.margin_m
    for n, (w, h, d) in enumerate(cfg.planning.order_m):  # every good of an order must go into some crate
        if not fits_container(w + 2 * m, h + 2 * m, d, size):
            raise ValueError(
                f"station config: planning.order_m[{n}] ({w * 1e3:g} x {h * 1e3:g} x {d * 1e3:g} mm) does not fit "
                f"the container ({' x '.join(f'{v * 1e3:g}' for v in size)} mm) with planning.margin_m on every side"
            )
    # A_min rejects every contour of that area or less. The largest item the station can pack has the
    # container's floor as its footprint, and no contour is larger than the picker camera's whole image
    # at Z_picker (an object's bottom face is nearer): at either bound every frame is "no object".
    K = cfg.picker_camera.intrinsics
    view_m2 = K.width * K.height * p.z_picker_m**2 / (K.fx * K.fy)
    floor_m2 = size[0] * size[1]
    if p.a_min_m2 >= min(view_m2, floor_m2):
        what = (f"the container floor, {size[0]:g} x {size[1]:g} m = {floor_m2:.4g} m^2: no item that fits would "
                "be measured" if floor_m2 <= view_m2 else
                f"the picker camera's view at picker.z_picker_m, {view_m2:.4g} m^2: no object could be measured")
        raise ValueError(f"station config: picker.a_min_m2 must be below {what}; got {p.a_min_m2}")
    for role in ("picker_camera", "container_camera"):
        i = getattr(cfg, role).intrinsics
        if max(i.width, i.height) > MAX_IMAGE_SIDE_PX:
            raise ValueError(
                f"station config: {role}.intrinsics is {i.width} x {i.height} px, at most {MAX_IMAGE_SIDE_PX} a side"
            )
        if not (0 <= i.ppx <= i.width and 0 <= i.ppy <= i.height):
            raise ValueError(
                f"station config: {role}.intrinsics principal point ({i.ppx}, {i.ppy}) is outside the "
                f"{i.width} x {i.height} image"
            )
    lo, hi = EDGE_BIAS_RANGE_PX
    if not lo <= p.edge_bias_px <= hi:
        raise ValueError(f"station config: picker.edge_bias_px must be {lo:g} to {hi:g}, got {p.edge_bias_px}")
    if not 0 <= cfg.planning.rollouts <= MAX_ROLLOUTS:
        raise ValueError(f"station config: planning.rollouts must be 0-{MAX_ROLLOUTS}, got {cfg.planning.rollouts}")
    if cfg.planning.de_runs > MAX_DE_RUNS:
        raise ValueError(f"station config: planning.de_runs must be at most {MAX_DE_RUNS}, got {cfg.planning.de_runs}")
    try:
        check_planner_name(cfg.planning.planner)
    except ValueError as exc:
        raise ValueError(f"station config: planning.planner: {exc}") from None


def _numbers(values: tuple) -> list[float]:
    """The numbers in ``values``, nested tuples flattened (a matrix, a list of sizes)."""
    out: list[float] = []
    for v in values:
        if isinstance(v, tuple):
            out += _numbers(v)
        elif isinstance(v, int | float) and not isinstance(v, bool):
            out.append(v)
    return out


def _convert(tp: Any, value: Any, key: str) -> Any:
    """Check ``value`` against the annotation ``tp`` and convert lists to tuples."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ValueError(f"station config: {key} must be a table, got {type(value).__name__}")
        return _build(tp, value, key + ".")
    if tp is bool:
        if not isinstance(value, bool):
            raise ValueError(f"station config: {key} must be true or false, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"station config: {key} must be a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"station config: {key} must be an integer, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ValueError(f"station config: {key} must be a string, got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list):
            raise ValueError(f"station config: {key} must be an array, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ValueError(f"station config: {key} must have {len(args)} elements, got {len(value)}")
        return tuple(_convert(a, v, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if origin in (typing.Union, types.UnionType):
        raise TypeError(f"unsupported annotation for {key}")  # pragma: no cover - design guard
    raise TypeError(f"unsupported annotation {tp!r} for {key}")  # pragma: no cover


def _build(cls: type, data: dict[str, Any], prefix: str = "") -> Any:
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    missing = sorted(n for n in names - set(data) if prefix + n not in _ADDED_KEYS)
    if missing:
        raise ValueError(f"station config: missing key {prefix}{missing[0]}")
    if unknown:
        expected = ", ".join(sorted(names))
        raise ValueError(f"station config: unknown key {prefix}{unknown[0]} (expected one of: {expected})")
    kwargs = {name: _convert(hints[name], value, prefix + name) for name, value in data.items()}
    return cls(**kwargs)


def loads_config(text: str, source: str = "station.toml") -> StationConfig:
    """Parse a complete station TOML document (every key present, as ``StationConfig.to_toml``
    writes, except keys added since the file was written: ``_ADDED_KEYS``)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{source}: not valid TOML ({exc})") from None
    try:
        return _build(StationConfig, data)
    except ValueError as exc:
        raise ValueError(f"{source}: {str(exc).removeprefix('station config: ')}") from None


def load_config(path: str | Path | None) -> StationConfig:
    """Load ``station.toml``; ``None`` gives the default station."""
    if path is None:
        return StationConfig()
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")  # a byte-order mark from a Windows editor is not TOML
    except FileNotFoundError:
        raise ValueError(f"{path}: no such configuration file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot read ({exc})") from None
    return loads_config(text, str(path))


def _plain(value: Any) -> Any:
    """``dataclasses.asdict`` output with tuples as lists, as TOML documents hold them."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


def _merge(table: Any, values: dict[str, Any]) -> None:
    """Set ``values`` in a tomlkit table, leaving equal values (and their comments) as they are."""
    for key, value in values.items():
        if isinstance(value, dict) and isinstance(table.get(key), dict):
            _merge(table[key], value)
        elif key not in table or table[key] != value:
            table[key] = value


def _updated_toml(path: Path, config: StationConfig) -> str:
    """``config`` as TOML, written into the existing file's text so that its comments and layout stay
    (tomlkit); the plain ``to_toml`` when there is no readable file to update."""
    try:
        doc = tomlkit.parse(path.read_text(encoding="utf-8-sig"))
    except (OSError, UnicodeDecodeError, tomlkit.exceptions.TOMLKitError):
        return config.to_toml()
    _merge(doc, _plain(dataclasses.asdict(config)))
    text = tomlkit.dumps(doc)
    try:
        same = loads_config(text) == config
    except ValueError:  # e.g. a key of another build's that this one does not know
        same = False
    return text if same else config.to_toml()


def write_config(path: Path, config: StationConfig) -> Path | None:
    """Write ``config`` to ``path`` atomically, keeping the comments of the file it replaces; the previous
    file is kept as ``path.bak-<UTC>``. The backup's path.

    Refuses the station.toml of a recorded session (a folder with a journal.jsonl): replay reads it.
    """
    if (path.parent / "journal.jsonl").exists():
        raise ValueError(f"{path}: the configuration of a recorded session (recordings stay as recorded); "
                         "write a copy of it instead")
    backup = None
    if path.exists():
        stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%d-%H%M%S")
        backup = path.with_name(f"{path.name}.bak-{stamp}")
        n = 1
        while backup.exists():
            n += 1
            backup = path.with_name(f"{path.name}.bak-{stamp}-{n}")
        shutil.copy2(path, backup)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_text(_updated_toml(path, config))
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)  # the file itself is untouched
        raise
    return backup
