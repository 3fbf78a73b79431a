"""The D435's depth noise: one model for calibration, measurement and the simulator.

A stereo camera measures disparity ``f B / z`` (pixels; ``f`` the focal length in pixels, ``B``
the baseline); the D435's subpixel matching adds Gaussian noise of RMS ``s`` pixels to it (0.08 px
in the datasheet). To first order that is a depth RMS of ``z^2 s / (f B)`` (the datasheet's RMS
formula), and an RMS of ``s / (f B)`` in inverse depth, the same at every depth.
"""

from __future__ import annotations

import numpy as np

D435_BASELINE_M = 0.050
"""D435 stereo baseline, 50 mm (datasheet)."""
D435_SUBPIXEL_RMS_PX = 0.08
"""D435 subpixel RMS of the disparity, pixels (datasheet)."""


def disparity_px(z_m: np.ndarray, fx_px: float, baseline_m: float) -> np.ndarray:
    """Disparity ``f B / z`` (pixels) of depth ``z_m`` (metres)."""
    return fx_px * baseline_m / z_m


def depth_rms_m(z_m, fx_px: float, baseline_m: float, subpixel_rms_px: float):
    """RMS depth error at depth ``z_m`` (metres, scalar or array): ``z^2 s / (f B)``, metres."""
    return z_m * z_m * subpixel_rms_px / (fx_px * baseline_m)


def depth_from_disparity_m(disparity: np.ndarray, fx_px: float, baseline_m: float) -> np.ndarray:
    """Depth ``f B / d`` (metres) of disparity ``d`` (pixels, > 0)."""
    return fx_px * baseline_m / disparity


def inverse_depth_rms_per_m(fx_px: float, baseline_m: float, subpixel_rms_px: float) -> float:
    """RMS error of ``1 / z`` (1/m): ``s / (f B)``, the same at every depth."""
    return subpixel_rms_px / (fx_px * baseline_m)
