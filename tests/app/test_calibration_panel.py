"""The calibration panel on a real viser server, driven from headless Chromium."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
import viser

from app.calibration_panel import add_calibration_panel
from app.scene import box_outline_segments
from smartpack.geometry import make_T, rot_x
from smartpack.sim.d435 import SimulatedD435
from smartpack.sim.world import crate_shapes
from smartpack.station import StationConfig
from tests.helpers import free_port, wait_for

SIZE = (0.605, 0.398, 0.302)


def look_down_T(position, tilt_x_rad: float = 0.0) -> np.ndarray:
    return make_T(np.diag([1.0, -1.0, -1.0]) @ rot_x(tilt_x_rad), np.asarray(position, float))


@pytest.fixture()
def panel_server():
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), label="Smart Pack", verbose=False)
    yield server
    server.stop()


def make_panel(server, T_true, applied, frames_taken=None):
    config = StationConfig()
    cc = config.container_camera
    camera = SimulatedD435(cc.intrinsics.to_intrinsics(), T_true, rng=5)

    def capture():
        if frames_taken is not None:
            frames_taken.append(threading.current_thread().name)
        return camera.render(crate_shapes(SIZE))

    return config, add_calibration_panel(server, config, capture, applied.append)


def test_outline_has_the_box_edges():
    seg = box_outline_segments((0.6, 0.4, 0.3))
    assert seg.shape == (12, 2, 3)
    lengths = np.sort(np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1))
    assert np.allclose(lengths, [0.3] * 4 + [0.4] * 4 + [0.6] * 4)


def test_panel_calibrates_shows_the_fit_and_applies(browser, panel_server, artifacts):
    T_true = look_down_T((0.33, 0.17, 1.04), tilt_x_rad=0.08)
    applied = []
    config, panel = make_panel(panel_server, T_true, applied)
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    page.goto(f"http://127.0.0.1:{panel_server.get_port()}/")
    page.wait_for_selector("canvas", timeout=90_000)
    page.get_by_role("button", name="Calibrate container").click(timeout=60_000)
    wait_for(lambda: panel.result is not None, what="the calibration")
    assert panel.result, panel.result.reason
    page.get_by_text("Inner size").first.wait_for(timeout=60_000)
    assert {"cloud", "frame", "outline"} <= set(panel.nodes)
    T_fit = panel.result.T_container_camera
    assert np.abs(T_fit[:3, 3] - T_true[:3, 3]).max() < 0.002
    apply = page.get_by_role("button", name="Apply")
    wait_for(lambda: apply.is_enabled(), what="Apply enabled")
    for client in panel_server.get_clients().values():  # look at the container from above its corner
        client.camera.position = (-0.35, -0.55, 0.95)
        client.camera.look_at = (0.30, 0.20, 0.05)
    close = page.locator("button.mantine-Notification-closeButton")
    if close.count():  # the "software WebGL" notice would cover the scene in the screenshot
        close.first.click()
    time.sleep(3)  # let the software renderer draw the streamed scene
    page.screenshot(path=str(artifacts / "calibration_panel.png"))
    apply.click()
    wait_for(lambda: applied, what="on_apply")
    new = applied[0]
    assert isinstance(new, StationConfig)
    assert np.allclose(new.container_camera.T, T_fit, atol=1e-6)
    assert np.allclose(new.container.inner_size_m, SIZE, atol=0.002)
    assert new.picker == config.picker
    assert panel.config == new
    page.get_by_text("Applied").first.wait_for(timeout=30_000)
    page.close()


def test_refused_calibration_shows_the_reason_and_cannot_be_applied(panel_server):
    T_away = look_down_T((3.0, 3.0, 1.0))  # the camera sees no container (nothing at all)
    applied = []
    _, panel = make_panel(panel_server, T_away, applied)
    result = panel.calibrate()
    assert not result
    assert "Refused" in panel.markdown.content and result.reason in panel.markdown.content
    assert panel.apply_button.disabled
    assert panel.apply() is None and not applied


def test_capture_failure_is_shown_not_raised(panel_server):
    def broken():
        raise RuntimeError("camera unplugged")

    panel = add_calibration_panel(panel_server, StationConfig(), broken, lambda c: None)
    result = panel.calibrate()
    assert not result and "camera unplugged" in panel.markdown.content
    panel.remove()
