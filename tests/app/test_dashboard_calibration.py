"""The live dashboard without a browser: the calibration panel (capture through the station, Apply saves and
reconfigures) and the planner line."""

import dataclasses

import numpy as np

from app.dashboard import Dashboard
from smartpack.recording import SessionRecorder
from smartpack.session import PLANNED, Station
from smartpack.sources.sim import SimSource
from smartpack.station import StationConfig, load_config
from tests.helpers import free_port, wait_for


def test_apply_saves_station_toml_and_reconfigures_the_station(tmp_path):
    cfg = StationConfig()
    config_path = tmp_path / "station.toml"
    cfg.save(config_path)
    recorder = SessionRecorder(tmp_path / "recordings", "calibration", cfg)
    station = Station(cfg, SimSource(cfg, rng=2), recorder)
    dash = Dashboard(station, port=free_port(), config_path=config_path)
    try:
        dash.start()
        wait_for(lambda: dash._shown is not None and dash._shown.phase == PLANNED, what="a planned step")
        result = dash.calibration.calibrate()
        assert result, result.reason
        # The simulated camera sits where the configuration says: the fit finds it there.
        assert np.abs(result.T_container_camera[:3, 3] - cfg.container_camera.T[:3, 3]).max() < 0.002
        new = dash.calibration.apply()
        wait_for(lambda: station.config == new and dash._shown.message.startswith("configuration updated"),
                 what="the station to adopt the calibration")
        assert load_config(config_path) == new
        assert [p.name for p in tmp_path.glob("station.toml.bak-*")]  # the previous file is kept
        journal = (recorder.path / "journal.jsonl").read_text().splitlines()
        assert sum('"event":"reconfigure"' in line for line in journal) == 1
    finally:
        dash.stop()


def test_apply_without_a_config_file_says_the_calibration_is_not_saved(tmp_path):
    """Started without --config (``make run``), Apply kept the calibration in memory only, without a word:
    it was lost at the next start. It now says so."""
    cfg = StationConfig()
    station = Station(cfg, SimSource(cfg, rng=2), SessionRecorder(tmp_path / "recordings", "nofile", cfg))
    dash = Dashboard(station, port=free_port())
    try:
        dash.start()
        wait_for(lambda: dash._shown is not None and dash._shown.phase == PLANNED, what="a planned step")
        assert dash.calibration.calibrate()
        new = dash.calibration.apply()
        wait_for(lambda: station.config == new, what="the station to adopt the calibration")
        title, body, color = dash.last_notice
        assert (title, color) == ("Calibration applied, not saved", "orange")
        assert "--config station.toml" in body
        assert not list(tmp_path.glob("*.toml"))
    finally:
        dash.stop()


def test_apply_that_cannot_save_says_why_and_changes_nothing(tmp_path):
    """Started with a recorded session's station.toml (which stays as recorded), Apply failed in a worker
    thread: a traceback in the log, nothing in the panel, and the operator thought it applied."""
    cfg = StationConfig()
    recorded = SessionRecorder(tmp_path / "recordings", "recorded", cfg)
    recorded.close()
    config_path = recorded.path / "station.toml"
    before = config_path.read_bytes()
    station = Station(cfg, SimSource(cfg, rng=2), SessionRecorder(tmp_path / "recordings", "now", cfg))
    dash = Dashboard(station, port=free_port(), config_path=config_path)
    try:
        dash.start()
        wait_for(lambda: dash._shown is not None and dash._shown.phase == PLANNED, what="a planned step")
        assert dash.calibration.calibrate()
        assert dash.calibration.apply() is None
        title, body, color = dash.last_notice
        assert (title, color) == ("Calibration not applied", "red") and "recorded session" in body
        assert dash.calibration.markdown.content.startswith("**Not applied:**") and "recorded session" in body
        assert not dash.calibration.apply_button.disabled  # nothing was applied
        assert config_path.read_bytes() == before and station.config == cfg
    finally:
        dash.stop()


def test_the_plan_panel_says_whether_smart_knows_the_assortment(tmp_path):
    cfg = StationConfig()
    told = dataclasses.replace(cfg, planning=dataclasses.replace(cfg.planning, goods_m=((0.2, 0.1, 0.1),)))
    for config, expected in ((cfg, "no assortment known"), (told, "assortment of 1 known good · looks ahead")):
        source = SimSource(config, rng=2)
        source.goods = ()  # as live cameras: they do not know the assortment, station.toml may
        dash = Dashboard(Station(config, source), port=free_port())
        try:
            assert expected in dash.view.planner_md.content
        finally:
            dash.stop()
