"""What the operator's panels show, drawn from real station states (viser's GUI state, no browser)."""

from __future__ import annotations

import numpy as np

from app.dashboard import start_guarded_server
from app.view import StationView
from smartpack.session import CAMERA_LOST, PLANNED, Station
from smartpack.station import StationConfig
from tests.test_session import FlakySource


def test_no_proposal_is_shown_while_the_container_camera_is_lost():
    """The last proposal and the height map from before the loss stayed on screen: the operator
    could take them for the current plan."""
    cfg = StationConfig()
    station = Station(cfg, FlakySource(cfg, rng=5))
    server = start_guarded_server("127.0.0.1", 0, "", ())
    try:
        view = StationView(server, cfg)
        planned = station.start()
        assert planned.phase == PLANNED
        view.draw(planned, None)
        assert {"proposal", "heightmap"} <= set(view.nodes) and view.plan_md.content.startswith("x ")
        assert view.hm_img.image.any()
        station.source.unplugged = True
        lost = station.confirm(planned.step)
        assert lost.phase == CAMERA_LOST
        view.draw(lost, planned)
        assert "proposal" not in view.nodes and "heightmap" not in view.nodes
        assert view.plan_md.content == "–" and not np.asarray(view.hm_img.image).any()
        assert "camera lost" in view.status_md.content.lower()
    finally:
        server.stop()
