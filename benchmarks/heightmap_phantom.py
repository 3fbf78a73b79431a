"""How much room the rendered height map hides: rendered against exact, on packed crates.

The first catalog order of ``bench_shelf.py`` is packed with no shelf on the exact height map; each
of its first ``--crates`` crates, as it closed, is rendered by the simulated D435 (``--frames``
frames) and by the same camera without noise and edge artefacts (``D435Model().ideal``). Per crate:
the share of cells no depth point falls in (unseen: occlusion and stereo shadows; the 10 mm wall
band aside), the share whose rendered height is more than 10 mm above the exact one, the phantom
volume (rendered above exact, summed) against the crate's empty volume, and how much of the
phantom is within 12 mm of a wall. ``--frames`` > 1 also reports the share above exact by 10 mm in
every frame (what does not change from frame to frame), and a second table: the share of cells
more than 5 mm above / below the noise-free camera's map from one frame, from the per-pixel median
of ``--frames`` frames and from their lowest reading (the farthest depth; dropouts ignored).

    nice -n 10 .venv/bin/python benchmarks/heightmap_phantom.py --crates 3 --frames 3
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import cv2
import numpy as np

from smartpack.cli import run_script
from smartpack.geometry import DepthFrame, depth_to_points, transform_points
from smartpack.heightmap import build_heightmap
from smartpack.orders import ShelfConfig
from smartpack.planning.knowledge import Knowledge
from smartpack.sim.d435 import D435Model, apply_d435_artefacts
from smartpack.sim.orders import pack_order
from smartpack.sim.packing import container_camera, sense
from smartpack.sim.world import World

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_shelf import cases  # noqa: E402


def first_catalog_order():
    """(config, ``pack_order`` result): the first catalog order of ``bench_shelf.py``, packed with no
    shelf on the exact height map; ``result.boxes[c]`` are crate ``c``'s boxes as it closed."""
    case = cases("catalog", 1, 0)[0]
    cfg = case["config"]
    return cfg, pack_order(case["order"], cfg, "smart", shelf=ShelfConfig(0), operator=case["operator"],
                           sensing="ideal", rng=np.random.default_rng([0, 0]), knowledge=Knowledge())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--crates", type=int, default=3)
    parser.add_argument("--frames", type=int, default=3)
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    cfg, res = first_catalog_order()
    r = cfg.planning.resolution_m
    L, W, H = cfg.container.inner_size_m
    cam = container_camera(cfg, "rendered", np.random.default_rng(5))
    clean = container_camera(cfg, "rendered", np.random.default_rng(5), D435Model().ideal)
    print("| crate | occupancy | unseen cells | cells > 10 mm above exact (in every frame) "
          "| phantom L, D435 / noise-free | of it within 12 mm of a wall, L | empty volume L |")
    print("|---|---|---|---|---|---|---|")
    for c, boxes in enumerate(res.boxes[: args.crates]):
        w = World((L, W, H), list(boxes))
        exact = w.heightmap(r).heights_m.astype(np.float64)
        rows, cols = exact.shape
        p = transform_points(cfg.container_camera.T, depth_to_points(cam.render(w.shapes())))
        band = 0.010
        ok = (p[:, 0] >= band) & (p[:, 0] < L - band) & (p[:, 1] >= band) & (p[:, 1] < W - band)
        seen = np.zeros((rows, cols), bool)
        i, j = (p[ok, 1] / r).astype(int), (p[ok, 0] / r).astype(int)
        seen[np.minimum(i, rows - 1), np.minimum(j, cols - 1)] = True
        b = int(round(band / r))
        inner = np.zeros_like(seen)
        inner[b:-b, b:-b] = True
        errs = [sense(w, cam, cfg).heights_m - exact for _ in range(args.frames)]
        e = errs[0]
        e_clean = sense(w, clean, cfg).heights_m - exact
        every = np.logical_and.reduce([x > 0.01 for x in errs])
        ii, jj = np.mgrid[0:rows, 0:cols]
        wall = np.minimum.reduce([ii, jj, rows - 1 - ii, cols - 1 - jj]) * r < 0.012
        phantom = np.clip(e, 0, None) * r * r * 1e3
        print(f"| {c + 1} | {100 * w.occupancy():.1f}% | {100 * np.mean(~seen[inner]):.1f}% | "
              f"{100 * np.mean(e > 0.01):.1f}% ({100 * np.mean(every):.1f}%) | "
              f"{phantom.sum():.2f} / {(np.clip(e_clean, 0, None) * r * r * 1e3).sum():.2f} | "
              f"{phantom[wall].sum():.2f} | "
              f"{((H - exact) * r * r * 1e3).sum():.1f} |")
    print()
    print(f"| crate | > 5 mm above noise-free: 1 frame / median of {args.frames} / lowest of {args.frames} "
          f"| > 5 mm below: 1 frame / lowest of {args.frames} |")
    print("|---|---|---|")
    for c, boxes in enumerate(res.boxes[: args.crates]):
        w = World((L, W, H), list(boxes))
        ref = sense(w, clean, cfg).heights_m.astype(np.float64)
        z, scene = cam._renderer.ideal_depth(w.shapes(), cam.T_world_camera)
        hidden = cam._renderer.right_imager_hidden(scene, z, cam.model.baseline_m)
        raws = np.stack([apply_d435_artefacts(z, hidden, cam.intrinsics.fx, cam.model, cam.rng)
                         for _ in range(args.frames)]).astype(np.float64)
        valid = raws > 0
        with warnings.catch_warnings():  # a pixel no frame returned stays empty
            warnings.simplefilter("ignore", RuntimeWarning)
            median = np.nanmedian(np.where(valid, raws, np.nan), axis=0)
        lowest = np.where(valid, raws, -1.0).max(axis=0)  # the farthest reading is the lowest surface

        def hm(raw, ref=ref):
            raw = np.where(np.isfinite(raw) & (raw > 0), np.round(raw), 0).astype(np.uint16)
            frame = DepthFrame(raw, cam.intrinsics, cam.model.depth_scale_m, 0.0, "sim", 1)
            return build_heightmap(frame, cfg).heights_m - ref

        one, med, low = hm(raws[0]), hm(median), hm(lowest)
        print(f"| {c + 1} | {100 * np.mean(one > 0.005):.1f}% / {100 * np.mean(med > 0.005):.1f}% / "
              f"{100 * np.mean(low > 0.005):.1f}% | {100 * np.mean(one < -0.005):.1f}% / "
              f"{100 * np.mean(low < -0.005):.1f}% |")
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
