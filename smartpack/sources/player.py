"""The SDK's player of a recording, shared by ``read_depth_frames`` and the cameras of a playback.

Non-real-time playback gives no end-of-file event: a reader polls in short waits and calls the
file ended once the player stays stopped.
"""

from __future__ import annotations

import sqlite3
import time
from pathlib import Path

from smartpack.realsense_sdk import rs

POLL_MS = 50
"""One wait for a frame, milliseconds; between two, the player's status is checked."""

# The player also reports "stopped" for a moment right after it starts (2 of 40 starts here): the
# end of a recording is a player that stays stopped, with no frame, for this many polls in a row;
# when the file says more frames are to come, for LATE_STOPPED_POLLS (a starved player).
STOPPED_POLLS = 3
LATE_STOPPED_POLLS = 40


def end_polls(remaining: int | None) -> int:
    """How many stopped polls in a row end the playback, given the frames still expected."""
    return STOPPED_POLLS if remaining is None or remaining <= 0 else LATE_STOPPED_POLLS


def recorded_frame_count(path: str | Path) -> int | None:
    """Depth frames in a .db3 by its message table (None for a .bag or an unreadable file)."""
    path = Path(path)
    if path.suffix != ".db3":
        return None
    try:
        with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as db:
            (n,) = db.execute(
                "select count(*) from messages m join topics t on m.topic_id = t.id "
                "where t.name like '%/Depth_%/image/data%'"
            ).fetchone()
        db.close()
    except sqlite3.Error:
        return None
    return int(n)


def wait_until_stopped(playback, timeout_s: float = 1.0) -> None:
    """Let the player reach the end of the file before the pipeline stops: stopping it while its
    reader thread still runs crashed 3-7 of 30 processes of 20 reads each (benchmarks/playback_stress.py,
    docs/recordings.md); waiting for "stopped" crashed none of 90."""
    lib = rs()
    t_end = time.monotonic() + timeout_s
    while playback.current_status() != lib.playback_status.stopped and time.monotonic() < t_end:
        time.sleep(POLL_MS / 1000)
