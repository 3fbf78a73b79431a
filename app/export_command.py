"""``smartpack export SESSION``: a self-contained HTML review page and a CSV/JSON summary of a session.

Registered by ``app.commands.register``; the page is ``app.export``'s.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="write a session's review page (HTML, opens with no server) and summary")
    p.add_argument("session", help="a session name in --recordings, or a session directory")
    p.add_argument("--recordings", type=Path, default=Path("recordings"), help="where sessions are")
    p.add_argument("--out", type=Path, default=Path("static/review"),
                   help="output directory (default static/review): SESSION.html, SESSION.json, SESSION.csv")
    p.add_argument("--no-html", action="store_true", help="only the CSV and JSON summary")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from smartpack.recording import read_journal, resolve_session
    from smartpack.replay import check_recordings, load_session_config
    from smartpack.summary import session_summary, summary_csv

    session = resolve_session(args.session, args.recordings)
    config = load_session_config(session)
    journal = read_journal(session / "journal.jsonl")
    if not journal[0]:  # its first line is damaged: a summary of nothing would pass for an empty session
        raise ValueError(f"{session}: nothing to export: {journal[1][0]}")
    summary = session_summary(session, journal)
    # The summary comes from the journal alone; a recording that lacks the frames it names is damage to say.
    # The same read of container.db3 gives the page its last point cloud.
    warnings, last_frames = check_recordings(session, journal[0], config)
    summary["warnings"] += warnings
    out = args.out
    if session.resolve() in (out.resolve(), *out.resolve().parents):
        raise ValueError(f"--out {out}: write the review outside the session directory (recordings stay as recorded)")
    out.mkdir(parents=True, exist_ok=True)
    name = session.name
    (out / f"{name}.json").write_text(json.dumps(summary, indent=1) + "\n")
    (out / f"{name}.csv").write_text(summary_csv(summary))
    written = [out / f"{name}.json", out / f"{name}.csv"]
    if not args.no_html:
        from app.export import review_html

        (out / f"{name}.html").write_text(review_html(summary, config, last_frames["container"]))
        written.insert(0, out / f"{name}.html")
    for w in summary["warnings"]:
        print(f"smartpack export: warning: {w}", file=sys.stderr)
    for path in written:
        print(path)
    return 0
