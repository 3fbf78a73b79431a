"""The dashboard's calibration panel: fit the container camera's pose from a capture, show it, apply it.

``add_calibration_panel`` adds a GUI folder "Calibration" to a viser server. "Calibrate container"
captures a frame of the empty container, runs ``smartpack.calibration.calibrate_container`` and
draws, in the scene's container frame (the current configuration's), the captured cloud and the
fitted container frame (axes and inner outline) where the fit puts it; the residuals, or the
reason for a refusal, appear in the panel. "Apply" hands the new configuration to ``on_apply``
(the dashboard saves it and redraws). The panel holds no calibration logic.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import viser

from app.scene import box_outline_segments, colors_by_height
from smartpack.calibration import ContainerCalibration, calibrate_container
from smartpack.geometry import DepthFrame, depth_to_points, invert_T, transform_points
from smartpack.station import StationConfig

FIT_RGB = (0, 220, 255)  # cyan: the fitted container, distinct from the dashboard's outline and proposal
MAX_POINTS = 100_000
ROOT = "/calibration"


def residuals_markdown(cal: ContainerCalibration, config: StationConfig) -> str:
    """The panel's text for a calibration result (mm and degrees)."""
    if not cal:
        return f"**Refused:** {cal.reason}\n\nThe configuration is unchanged."
    L, W, H = (v * 1000 for v in cal.inner_size_m)
    Ln, Wn, Hn = (v * 1000 for v in config.container.inner_size_m)
    T_old, T_new = config.container_camera.T, cal.T_container_camera
    dR = T_new[:3, :3] @ T_old[:3, :3].T
    turn = math.degrees(math.acos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
    shift = np.linalg.norm(invert_T(T_new)[:3, 3] - invert_T(T_old)[:3, 3]) * 1000
    lines = [
        f"**Inner size:** {L:.1f} × {W:.1f} × {H:.1f} mm (configured {Ln:.0f} × {Wn:.0f} × {Hn:.0f})",
        "",
        f"**Change:** {turn:.2f}° and {shift:.1f} mm from the configured pose",
        "",
        "| fit | residual |",
        "|---|---|",
        f"| floor ({cal.floor_points} pts) | {cal.floor_rms_m * 1000:.2f} mm rms "
        f"(sensor {cal.expected_rms_m * 1000:.2f}) |",
        f"| rim | {cal.rim_rms_m * 1000:.2f} mm rms |",
    ]
    for w in cal.walls:
        lines.append(f"| wall {w.side} ({w.source}, {w.points} pts) | {w.rms_m * 1000:.2f} mm rms, "
                     f"lean {math.degrees(w.tilt_rad):.2f}° |")
    lines += [f"| corners | {math.degrees(cal.corner_error_rad):.3f}° off 90° |", "", cal.corner_note,
              "", "Press **Apply** to use this calibration."]
    return "\n".join(lines)


@dataclass
class CalibrationPanel:
    """Handle of the panel: its GUI elements, the current configuration and the last result."""

    server: viser.ViserServer
    config: StationConfig
    capture_container_frame: Callable[[], DepthFrame]
    on_apply: Callable[[StationConfig], None]
    folder: object = None
    calibrate_button: object = None
    apply_button: object = None
    markdown: object = None
    result: ContainerCalibration | None = None
    frame: DepthFrame | None = None
    nodes: dict = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def calibrate(self) -> ContainerCalibration | None:
        """Capture, fit and show (what the button does); None when a calibration is already running."""
        if not self._lock.acquire(blocking=False):
            return None
        try:
            self.calibrate_button.disabled = True
            self.apply_button.disabled = True
            self.markdown.content = "Capturing the container…"
            try:
                frame = self.capture_container_frame()
            except Exception as exc:  # a camera that fails is shown to the installer, not raised in viser
                self.result = ContainerCalibration.failure(f"no frame from the container camera ({exc})")
                self.markdown.content = residuals_markdown(self.result, self.config)
                return self.result
            self.markdown.content = "Fitting floor, rim and walls…"
            self.frame = frame
            self.result = calibrate_container(frame, self.config)
            self._draw(frame, self.result)
            self.markdown.content = residuals_markdown(self.result, self.config)
            self.apply_button.disabled = not self.result
            return self.result
        finally:
            self.calibrate_button.disabled = False
            self._lock.release()

    def apply(self) -> StationConfig | None:
        """Hand the calibrated configuration to ``on_apply`` (what "Apply" does); None when nothing was applied
        (no calibration, or ``on_apply`` refused it with a ValueError, which the panel shows)."""
        if not self.result:
            return None
        new = self.result.apply(self.config)
        try:
            self.on_apply(new)
        except ValueError as exc:  # not saved, so not used: the configuration is unchanged
            self.markdown.content = f"**Not applied:** {exc}"
            return None
        self.config = new
        self.apply_button.disabled = True
        self.markdown.content = "Applied. " + residuals_markdown(self.result, new).split("\n\n", 1)[0]
        return new

    def _draw(self, frame: DepthFrame, cal: ContainerCalibration) -> None:
        scene = self.server.scene
        T_cur = self.config.container_camera.T  # the scene's frame: the current configuration's container frame
        pts = transform_points(T_cur, depth_to_points(frame, stride=2))
        if len(pts) > MAX_POINTS:
            pts = pts[:: math.ceil(len(pts) / MAX_POINTS)]
        H = self.config.container.inner_size_m[2]
        self.nodes["cloud"] = scene.add_point_cloud(f"{ROOT}/cloud", pts.astype(np.float32),
                                                    colors_by_height(pts[:, 2], 0.0, H), point_size=0.002)
        for key in ("frame", "outline"):
            if key in self.nodes:
                self.nodes.pop(key).remove()
        if not cal:
            return
        T_cur_fit = T_cur @ invert_T(cal.T_container_camera)  # the fitted container frame in the scene
        wxyz, position = viser.transforms.SO3.from_matrix(T_cur_fit[:3, :3]).wxyz, T_cur_fit[:3, 3]
        self.nodes["frame"] = scene.add_frame(f"{ROOT}/fitted", wxyz=wxyz, position=position, axes_length=0.15,
                                              axes_radius=0.004)
        self.nodes["outline"] = scene.add_line_segments(
            f"{ROOT}/fitted/outline", box_outline_segments(cal.inner_size_m), FIT_RGB, thickness=6.0,
            thickness_units="screen")

    def remove(self) -> None:
        for node in self.nodes.values():
            node.remove()
        self.nodes.clear()
        self.folder.remove()


def add_calibration_panel(
    server: viser.ViserServer,
    config: StationConfig,
    capture_container_frame: Callable[[], DepthFrame],
    on_apply: Callable[[StationConfig], None],
) -> CalibrationPanel:
    """Add the "Calibration" folder to ``server`` (module docstring); returns the panel's handle.

    Args:
        server: the dashboard's viser server.
        config: the station configuration in force (its pose is the scene's frame and the prior
            for the fit's corner; its inner size the check).
        capture_container_frame: returns one depth frame of the container camera (blocking).
        on_apply: called with the calibrated ``StationConfig`` when the installer presses Apply.
    """
    panel = CalibrationPanel(server, config, capture_container_frame, on_apply)
    with server.gui.add_folder("Calibration") as folder:
        panel.folder = folder
        panel.calibrate_button = server.gui.add_button(
            "Calibrate container", icon=viser.Icon.SCAN, hint="Capture the EMPTY container and fit its frame")
        panel.apply_button = server.gui.add_button(
            "Apply", color="green", icon=viser.Icon.CHECK, disabled=True,
            hint="Use the fitted pose and inner size (saved to the --config station.toml, keeping a backup)")
        panel.markdown = server.gui.add_markdown("Empty the container, then press **Calibrate container**.")
    panel.calibrate_button.on_click(lambda _: panel.calibrate())
    panel.apply_button.on_click(lambda _: panel.apply())
    return panel
