"""The height map's last filter, against the exact map: how far each variant reads above and below it.

The first catalog order of ``bench_shelf.py`` is packed with no shelf on the exact height map; each
of its first ``--crates`` crates, as it closed, is rendered by the simulated D435 ``--frames``
times. Every frame's points become a grid as ``heightmap_from_points`` makes it (highest point per
cell, holes and the wall band filled) and then go through each variant of the last step: the
paper's 3x3 mean after the 3x3 median (the station's), the median alone, a bilateral filter after
it, a mean only where the 3x3 range is under 5 mm, no filter. Per variant, averaged over crates
and frames: the share of cells more than 10 / 5 mm above the exact map, the phantom volume (litres
above it), the share more than 5 / 10 mm below it, and the mean absolute error.

    nice -n 10 .venv/bin/python benchmarks/heightmap_filters.py --crates 4 --frames 2
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

from smartpack.cli import run_script
from smartpack.geometry import depth_to_points, transform_points
from smartpack.heightmap import filled_grid, heightmap_from_points
from smartpack.sim.packing import container_camera
from smartpack.sim.world import World

sys.path.insert(0, str(Path(__file__).resolve().parent))
from heightmap_phantom import first_catalog_order  # noqa: E402

BAND_M = 0.010  # heightmap_from_points' wall band (its default)


def variants(grid: np.ndarray) -> dict[str, np.ndarray]:
    median = cv2.medianBlur(grid, 3)
    mean = cv2.blur(median, (3, 3), borderType=cv2.BORDER_REPLICATE)
    k = np.ones((3, 3), np.uint8)
    steep = cv2.dilate(median, k) - cv2.erode(median, k) >= 0.005
    out = {"median, then mean (the station's)": mean, "median alone": median, "no filter": grid}
    for s in (0.002, 0.008):
        out[f"median, then bilateral {s * 1e3:.0f} mm"] = cv2.bilateralFilter(median, 3, s, 1.0,
                                                                               borderType=cv2.BORDER_REPLICATE)
    out["median, then mean where flat (3x3 range < 5 mm)"] = np.where(steep, median, mean)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--crates", type=int, default=4)
    parser.add_argument("--frames", type=int, default=2)
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    cfg, res = first_catalog_order()
    r, size = cfg.planning.resolution_m, tuple(cfg.container.inner_size_m)
    cam = container_camera(cfg, "rendered", np.random.default_rng(5))
    rows: dict[str, list] = {}
    for boxes in res.boxes[: args.crates]:
        world = World(size, list(boxes))
        exact = world.heightmap(r).heights_m.astype(np.float64)
        for _ in range(args.frames):
            points = transform_points(cfg.container_camera.T, depth_to_points(cam.render(world.shapes())))
            grid = filled_grid(points, size, r, BAND_M)
            # The variant named the station's must be what heightmap_from_points builds.
            assert np.allclose(variants(grid)["median, then mean (the station's)"].clip(0),
                               heightmap_from_points(points, size, r, BAND_M).heights_m, atol=1e-6)
            for name, hm in variants(grid).items():
                e = np.clip(hm, 0.0, None) - exact
                phantom_l = np.clip(e, 0, None).sum() * r * r * 1e3
                rows.setdefault(name, []).append((np.mean(e > 0.01), np.mean(e > 0.005), phantom_l,
                                                  np.mean(e < -0.005), np.mean(e < -0.01), np.abs(e).mean() * 1e3))
    print("| last filter | > 10 mm above | > 5 mm above | phantom L | > 5 mm below | > 10 mm below | mean abs, mm |")
    print("|---|---|---|---|---|---|---|")
    for name, values in rows.items():
        a = np.mean(values, axis=0)
        print(f"| {name} | {100 * a[0]:.1f}% | {100 * a[1]:.1f}% | {a[2]:.2f} | {100 * a[3]:.1f}% | "
              f"{100 * a[4]:.1f}% | {a[5]:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
