"""A recording process for the kill -9 tests: appends frames and events as fast as it can.

    python tests/record_stress.py ROOT SESSION PICKER.db3 CONTAINER.db3

Prints ``<camera> <index> <seq>`` after each frame and its event are durable.
"""

import sys

from smartpack.recording import SessionRecorder
from smartpack.sources.playback import read_depth_frames
from smartpack.station import StationConfig

root, session, picker, container = sys.argv[1:5]
frames = {"picker": list(read_depth_frames(picker)), "container": list(read_depth_frames(container))}
rec = SessionRecorder(root, session, StationConfig())
print("ready", flush=True)
for n in range(100_000):
    camera = ("picker", "container")[n % 2]
    source = frames[camera]
    index = rec.record_frame(camera, source[(n // 2) % len(source)])
    r = rec.log("frame_recorded", camera=camera, frame=index, source_frame=(n // 2) % len(source), pad="x" * 200)
    print(camera, index, r["seq"], flush=True)
