"""Recording benchmark: what session recording costs per step, and how fast a session replays.

Records a session of the simulated station (the headless Station of ``smartpack record``, with the
automatic operator) and times every ``SessionRecorder`` call: ``record_frame`` per camera (one-frame
``rs.recorder`` segment + SQLite append with fsync) and ``log`` (one journal line + fsync). Then
compares with the SDK's own long-lived ``rs.recorder`` (``DepthRecorder``, not crash-safe) on the
same frames, and replays the session (``replay_session``: decode + measure + height map + plan).

    .venv/bin/python benchmarks/bench_recording.py --steps 10 --out bench_recording.json
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from smartpack.cli import run_script
from smartpack.recording import DepthRecorder, SessionRecorder
from smartpack.replay import replay_session
from smartpack.session import MISPLACED, NO_PLACEMENT, PLANNED, Station
from smartpack.sources.playback import read_depth_frames
from smartpack.sources.sim import SimSource
from smartpack.station import StationConfig


class TimedRecorder(SessionRecorder):
    def __init__(self, *a, **kw):
        self.frame_s: dict[str, list[float]] = {"picker": [], "container": []}
        self.log_s: list[float] = []
        super().__init__(*a, **kw)

    def log(self, event, **fields):
        t0 = time.perf_counter()
        out = super().log(event, **fields)
        self.log_s.append(time.perf_counter() - t0)
        return out

    def record_frame(self, camera, frame):
        t0 = time.perf_counter()
        out = super().record_frame(camera, frame)
        self.frame_s[camera].append(time.perf_counter() - t0)
        return out


def stats_ms(values_s) -> dict:
    a = np.asarray(values_s, dtype=np.float64) * 1e3
    return {"n": int(a.size), "median": round(float(np.median(a)), 2), "mean": round(float(a.mean()), 2),
            "max": round(float(a.max()), 2)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    config = StationConfig()
    tmp = Path(tempfile.mkdtemp(prefix="bench-recording-"))
    try:
        rec = TimedRecorder(tmp, "bench", config)
        station = Station(config, SimSource(config, rng=args.seed), rec, rng=args.seed)
        t0 = time.perf_counter()
        state = station.start()
        while state.step <= args.steps:  # step N done: the item of step N + 1 is presented
            if state.phase == MISPLACED:  # the check saw it off its proposal: leave it as seen
                state = station.accept_placement(state.step)
                continue
            state = station.confirm(state.step) if state.phase == PLANNED else (
                station.new_container() if state.phase == NO_PLACEMENT else station.skip())
        session_s = time.perf_counter() - t0
        rec.close()
        session = tmp / "bench"
        result = {"steps": args.steps, "session_s": round(session_s, 2), "cameras": {}}
        for cam in ("picker", "container"):
            path = session / f"{cam}.db3"
            frames = list(read_depth_frames(path))
            raw_bytes = frames[0].depth_raw.nbytes
            # The SDK's own recorder on the same frames: its cost per frame and its file size.
            plain = tmp / f"plain-{cam}.db3"
            t1 = time.perf_counter()
            with DepthRecorder(plain, frames[0].intrinsics, frames[0].depth_scale_m, frames[0].serial) as dr:
                for f in frames:
                    dr.write(f)
            plain_s = (time.perf_counter() - t1) / len(frames)
            result["cameras"][cam] = {
                "frames": len(frames),
                "record_frame_ms": stats_ms(rec.frame_s[cam]),
                "bytes_per_frame": round(path.stat().st_size / len(frames)),
                "raw_bytes_per_frame": raw_bytes,
                "compression": round(raw_bytes * len(frames) / path.stat().st_size, 2),
                "sdk_recorder_ms_per_frame": round(plain_s * 1e3, 2),
                "sdk_recorder_bytes_per_frame": round(plain.stat().st_size / len(frames)),
            }
        result["log_ms"] = stats_ms(rec.log_s)
        per_step = {c: len(rec.frame_s[c]) / args.steps for c in rec.frame_s}
        frame_ms = {c: float(np.mean(rec.frame_s[c])) * 1e3 for c in rec.frame_s}
        events_per_step = len(rec.log_s) / args.steps
        result["recording_ms_per_step"] = round(
            sum(per_step[c] * frame_ms[c] for c in per_step) + events_per_step * float(np.mean(rec.log_s)) * 1e3, 2
        )
        result["bytes_per_step"] = round(sum((session / f"{c}.db3").stat().st_size for c in per_step) / args.steps
                                         + (session / "journal.jsonl").stat().st_size / args.steps)
        replay_session(session)  # warm the caches once
        rep = replay_session(session)
        assert not rep.differences, rep.differences
        result["replay"] = {
            "plans": rep.plans, "measurements": rep.measurements, "replay_s": round(rep.replay_s, 3),
            "frame_decode_s": round(rep.frame_read_s, 3),
            "steps_per_s": round(rep.plans / rep.replay_s, 2),
            "decoded_frames_per_s": round((rep.measurements + rep.plans) / max(rep.frame_read_s, 1e-9), 1),
        }
        result["machine"] = f"{platform.machine()}, {platform.processor() or 'cpu'}, Python {platform.python_version()}"
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
