"""``smartpack replay SESSION [--check]``: re-run measurement and planning on a recorded session's frames."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="re-run measurement and planning on a recorded session")
    p.add_argument("session", help="a session name in --recordings, or a session directory")
    p.add_argument("--recordings", type=Path, default=Path("recordings"), help="where sessions are")
    p.add_argument("--check", action="store_true",
                   help="exit 1 when any decision differs from the recorded one, or could not be replayed (damage)")
    p.add_argument("--planner", default=None, help="plan with another planner (what-if; plans will differ)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from smartpack.planning import get_planner
    from smartpack.recording import resolve_session, session_end_text
    from smartpack.replay import replay_session

    if args.planner is not None:
        get_planner(args.planner)  # "" too: it would silently replay with the recorded planner
    session = resolve_session(args.session, args.recordings)
    report = replay_session(session, planner=args.planner)
    if args.json:
        json.dump(report.to_dict(), sys.stdout)
        sys.stdout.write("\n")
    else:
        for d in report.differences:
            print(f"difference: {d}")
        for d in report.notes:
            print(f"note: {d} (the placement is as recorded)")
        for c in report.checks:
            if not c["ok"]:
                print(f"check: seq {c['seq']} (step {c['step']}): {c['reason']}; {_poses(c)}")
        state = session_end_text(report.ended_cleanly, report.end_error)
        verdict = f"{len(report.differences)} difference(s)" if report.differences else "no difference"
        if not report.complete:
            verdict += f" in what was replayed; stopped at seq {report.stopped_at_seq}, the rest is not checked"
        print(
            f"{session}: {report.events} events ({state}); replayed {_count(report.measurements, 'measurement')} and "
            f"{_count(report.plans, 'plan')} in {report.replay_s:.2f} s: {verdict}"
        )
    for w in report.warnings:
        print(f"smartpack replay: warning: {w}", file=sys.stderr)
    if args.check and not report.complete:
        # Nothing differing in the part that could be replayed says nothing about the rest.
        print(f"smartpack replay: check failed: the replay stopped at seq {report.stopped_at_seq} (damage, see the "
              "warning), so not every decision was checked", file=sys.stderr)
        return 1
    return 1 if (args.check and report.differences) else 0


def _poses(check: dict) -> str:
    """"proposed x 120 y 80 mm yaw 0 deg, seen x 154 y 80 mm yaw 90 deg" (seen: "not seen" when not found)."""
    def pose(p: dict) -> str:
        if p["x_m"] is None:
            return "not seen"
        return f"x {1e3 * p['x_m']:.0f} y {1e3 * p['y_m']:.0f} mm yaw {math.degrees(p['yaw_rad']):.0f} deg"

    return f"proposed {pose(check['planned'])}, seen {pose(check['observed'])}"


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'s' * (n != 1)}"
