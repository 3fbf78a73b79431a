"""``smartpack record``: run the station headless for N steps and record the session.

An automatic operator stands in for the person at the dashboard: it confirms every proposal
(with the simulator, the simulated operator places the item, with its placement error), accepts
an item the placement check did not see as proposed where it was seen, starts a new container
when nothing fits, puts an item on the shelf slot proposed (with a staging shelf), and skips an
item that cannot be measured. This is how the sample session in recordings/ was made, and how a
session is recorded from playback files.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from smartpack.sources import SOURCES, open_source_from_args

MAX_RETRIES = 3  # measurement errors in a row before the automatic operator skips the item
MAX_SKIPS = 10  # items skipped in a row: nothing can be measured (a wrong configuration), the run stops


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("record", help="run the station headless with an automatic operator and record the session")
    p.add_argument("--source", choices=SOURCES, default="sim")
    p.add_argument("--steps", type=int, default=5,
                   help="steps to record, one per item presented, placed or skipped (default 5)")
    p.add_argument("--config", type=Path, default=None, help="station.toml (default: the built-in station)")
    p.add_argument("--planner", default=None, help="planner name (default: the configuration's)")
    p.add_argument("--seed", type=int, default=0, help="--source sim: seed of the simulated station")
    p.add_argument("--recordings", type=Path, default=Path("recordings"), help="where sessions are recorded")
    p.add_argument("--session", default=None, help="session name (default: the start time, UTC)")
    p.add_argument("--picker-recording", type=Path, help="--source playback: the picker camera's recording")
    p.add_argument("--container-recording", type=Path, help="--source playback: the container camera's recording")
    p.add_argument("--quiet", action="store_true", help="print only the session directory")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from smartpack.planning import get_planner
    from smartpack.recording import SessionRecorder
    from smartpack.session import CAMERA_LOST, MISPLACED, NO_PLACEMENT, PLANNED, PLAYBACK_ENDED, SHELVE, Station
    from smartpack.station import load_config

    if args.steps < 1:
        raise ValueError(f"--steps must be at least 1, got {args.steps}")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    config = load_config(args.config)
    if args.planner is not None:
        get_planner(args.planner)  # before the session folder is made
    source = open_source_from_args(args, config)
    try:
        recorder = SessionRecorder(args.recordings, args.session, config)
    except BaseException:
        source.close()
        raise
    print(recorder.path, flush=True)
    code, error = 0, None  # error: what stopped the session, when something did (session_end says it)
    try:
        station = Station(config, source, recorder, planner=args.planner, rng=args.seed)
        state = station.start()
        failures = skips = 0
        # Step N is done when the item of step N + 1 is presented (docs/architecture.md, "Steps").
        while state.step <= args.steps:
            if not args.quiet:
                print(f"step {state.step}: {state.phase}: {state.message}", flush=True)
            if state.phase == PLANNED:
                state, failures, skips = station.confirm(state.step), 0, 0
            elif state.phase == MISPLACED:  # the check saw it off its proposal: leave it as seen
                state = station.accept_placement(state.step)
            elif state.phase == NO_PLACEMENT:
                state, skips = station.new_container(), 0
            elif state.phase == SHELVE:  # with a staging shelf: it goes on the slot proposed
                state, skips = station.shelve(), 0
            elif state.phase == PLAYBACK_ENDED:
                # The end of a playback ends the session; one that recorded nothing is an error (swapped files?).
                if not state.history:
                    print(f"smartpack record: stopped: {state.message}", file=sys.stderr)
                    code, error = 1, state.message
                break
            elif state.phase == CAMERA_LOST:
                print(f"smartpack record: stopped: {state.message}", file=sys.stderr)
                code, error = 1, state.message
                break
            elif skips >= MAX_SKIPS:
                error = f"{skips} items in a row could not be measured ({state.message})"
                print(f"smartpack record: stopped: {error}", file=sys.stderr)
                code = 1
                break
            else:
                failures += 1
                if failures >= MAX_RETRIES:
                    state, failures, skips = station.skip(), 0, skips + 1
                else:
                    state = station.retry()
        if not args.quiet:
            done = min(state.step, args.steps)
            print(f"recorded {done} steps ({len(state.history)} placed) in {recorder.path}", flush=True)
    except Exception as exc:  # a full disk, a driver bug: the journal says the session ended on it
        error = exc
        raise
    finally:
        try:
            recorder.close(error=error)
        finally:
            source.close()
    return code
