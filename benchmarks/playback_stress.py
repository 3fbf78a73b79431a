"""Reading recordings over and over: how often does a process crash (pyrealsense2 playback teardown)?

Starts ``--processes`` fresh Python processes one after the other; each reads both recordings of
``recordings/sample`` ``--reads`` times with ``smartpack.sources.playback.read_depth_frames`` and
checks the frame count. Prints how many processes crashed (a signal, e.g. SIGSEGV) or failed.

    .venv/bin/python benchmarks/playback_stress.py --processes 30 --reads 10
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
from pathlib import Path

SAMPLE = Path(__file__).resolve().parents[1] / "recordings" / "sample"
CHILD = """
import sys
from smartpack.sources.playback import read_depth_frames
counts = set()
for _ in range(int(sys.argv[1])):
    counts.add(tuple(sum(1 for _ in read_depth_frames(p)) for p in sys.argv[2:]))
sys.exit(0 if len(counts) == 1 else 3)
"""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--processes", type=int, default=30)
    parser.add_argument("--reads", type=int, default=10, help="reads of each recording per process")
    args = parser.parse_args(argv)
    files = [str(SAMPLE / "picker.db3"), str(SAMPLE / "container.db3")]
    outcomes: dict[str, int] = {}
    for _ in range(args.processes):
        rc = subprocess.run([sys.executable, "-c", CHILD, str(args.reads), *files], capture_output=True).returncode
        what = "ok" if rc == 0 else signal.Signals(-rc).name if rc < 0 else f"exit {rc}"
        outcomes[what] = outcomes.get(what, 0) + 1
    reads = args.processes * args.reads * len(files)
    print(f"{args.processes} processes, {reads} reads: " + ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items())))
    return 0


if __name__ == "__main__":
    sys.exit(main())
