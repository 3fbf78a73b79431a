"""Reading recordings over and over: how often does a process crash (pyrealsense2 playback teardown)?

Starts ``--processes`` fresh Python processes one after the other; each reads both recordings of
``recordings/sample`` ``--reads`` times and checks that every read got every recorded frame (exit 3
when one lost any). Prints how many processes crashed (a signal, e.g. SIGSEGV) or failed.

``--reader frames`` reads with ``smartpack.sources.playback.read_depth_frames`` (replay, measure,
export); ``--reader station`` plays both recordings as the station's cameras (``PlaybackSource``,
the dashboard's ``--source playback``) to the end of each, or closes them after
``--close-after`` frames of each, as a user who stops a playback does.

    .venv/bin/python benchmarks/playback_stress.py --processes 30 --reads 10
    .venv/bin/python benchmarks/playback_stress.py --processes 30 --reads 10 --reader station [--close-after 1]
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
from pathlib import Path

from smartpack.cli import run_script

SAMPLE = Path(__file__).resolve().parents[1] / "recordings" / "sample"
CHILD = """
import sys
from smartpack.sources.playback import read_depth_frames
from smartpack.sources.player import recorded_frame_count
expected = tuple(recorded_frame_count(p) for p in sys.argv[2:])
counts = set()
for _ in range(int(sys.argv[1])):
    counts.add(tuple(sum(1 for _ in read_depth_frames(p)) for p in sys.argv[2:]))
sys.exit(0 if counts == {expected} else 3)
"""
STATION_CHILD = """
import sys
from smartpack.sources.base import SourceError
from smartpack.sources.playback import PlaybackSource
from smartpack.sources.player import recorded_frame_count
from smartpack.station import load_config
reads, picker, container, toml, close_after = int(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5])
config = load_config(toml)
expected = tuple(min(recorded_frame_count(p), close_after or 10**9) for p in (picker, container))
counts = set()
for _ in range(reads):
    source = PlaybackSource(config, picker, container)
    try:
        n = [0, 0]
        for i, read in enumerate((source.picker_frame, source.container_frame)):
            while not close_after or n[i] < close_after:
                try:
                    read()
                except SourceError:
                    break
                n[i] += 1
        counts.add(tuple(n))
    finally:
        source.close()
sys.exit(0 if counts == {expected} else 3)
"""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--processes", type=int, default=30)
    parser.add_argument("--reads", type=int, default=10, help="reads of each recording per process")
    parser.add_argument("--reader", choices=("frames", "station"), default="frames",
                        help="read_depth_frames, or PlaybackSource (the station's cameras)")
    parser.add_argument("--close-after", type=int, default=0,
                        help="--reader station: close after this many frames of each recording (0: read to the end)")
    parser.add_argument("--verbose", action="store_true", help="print the last lines of a failed process's stderr")
    args = parser.parse_args(argv)
    files = [str(SAMPLE / "picker.db3"), str(SAMPLE / "container.db3")]
    child = CHILD
    if args.reader == "station":
        child, files = STATION_CHILD, [*files, str(SAMPLE / "station.toml"), str(args.close_after)]
    outcomes: dict[str, int] = {}
    for _ in range(args.processes):
        run = subprocess.run([sys.executable, "-c", child, str(args.reads), *files], capture_output=True, text=True)
        rc = run.returncode
        what = "ok" if rc == 0 else signal.Signals(-rc).name if rc < 0 else f"exit {rc}"
        outcomes[what] = outcomes.get(what, 0) + 1
        if rc != 0 and args.verbose:
            print(f"{what}: {' | '.join(run.stderr.strip().splitlines()[-3:])}", flush=True)
    reads = args.processes * args.reads * 2
    print(f"{args.processes} processes, {reads} reads: " + ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items())))
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
