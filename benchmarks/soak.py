"""A shift at the station: a long run with faults, browsers and kills, measured.

    nice -n 10 .venv/bin/python benchmarks/soak.py --steps 2000 --kills 20 [--out benchmarks/results/soak]

Two parts, each bounded in steps and time (``--max-minutes``), both stopping by themselves:

1. **The long run.** A server process (this script with ``--child``) runs the simulated station with
   the dashboard attached and an automatic operator that confirms, skips, undoes and starts
   containers in a seeded mix (through the dashboard's command worker, as its buttons do), for
   ``--steps`` confirmed steps. ``--clients`` websocket clients (viser's protocol, same origin, from
   this process) stay connected throughout and read every update. Every camera fault of
   ``smartpack.sources.faults`` hits both cameras on a schedule spread over the run, and the
   recording fails twice (a file size limit just above the recordings' size, and, as root, a
   session folder made immutable), each cleared after a Retry failed on it. Every
   ``--sample-every`` steps the server samples its resident memory, open descriptors and threads,
   the median decision time of the plans since the last sample (the journal's wall-clock
   ``decision_s``), the decision probe (the same plan on a fixed height map, CPU time, against a
   fresh process beside it: ``decision_probe``), the longest its event loop was held since the
   last sample (``LoopLag``), and the journal's and recordings' size. The clients count the
   connections they lost while the server ran, and say why each closed.
2. **The kills.** ``--kills`` more servers, each with its clients, are killed with SIGKILL at a
   random moment; each session left behind is checked with ``smartpack replay --check``.

Writes ``<out>.json`` (every sample, fault and kill, and the targets met) and ``<out>.png`` (memory,
descriptors, threads, decision time and the probe against steps, drawn with OpenCV). The decision
time target (step 2,000 within 10 % of step 200) is judged on the probe's ratio; the journal's
median, which moves with the container's fill and the machine's load, is shown beside it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import platform
import random
import resource
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # run as a script: the repository's packages

from smartpack.cli import run_script  # noqa: E402  (after the path: this checkout's smartpack, not the venv's)

CAMERA_HELLO = {
    "type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [0.0, -1.0, 1.0], "fov": 1.0,
    "near": 0.01, "far": 100.0, "image_height": 480, "image_width": 640, "look_at": [0.0, 0.0, 0.0],
    "up_direction": [0.0, 0.0, 1.0],
}
"""What a browser sends first: viser counts a client as connected from its first camera pose on."""


# --- the server (a child process) -----------------------------------------------------------

def proc_sample(pid: int | str = "self") -> dict:
    """Resident memory (MB), open descriptors and threads of a process, from /proc."""
    status = Path(f"/proc/{pid}/status").read_text()
    fields = dict(line.split(":", 1) for line in status.splitlines() if ":" in line)
    return {"rss_mb": int(fields["VmRSS"].split()[0]) / 1024.0, "threads": int(fields["Threads"]),
            "fds": len(os.listdir(f"/proc/{pid}/fd"))}


class LoopLag:
    """How late the dashboard's event loop runs a 0.1 s timer: the longest wait since the last ``take``.

    Everything a browser gets (updates, keepalive pongs) goes through that loop, so a loop held for
    longer than websockets' keepalive (20 s) drops every browser."""

    def __init__(self, loop):
        import asyncio

        self.worst_s = 0.0

        async def watch() -> None:
            while True:
                t = loop.time()
                await asyncio.sleep(0.1)
                self.worst_s = max(self.worst_s, loop.time() - t - 0.1)

        self.future = asyncio.run_coroutine_threadsafe(watch(), loop)

    def take(self) -> float:
        worst, self.worst_s = self.worst_s, 0.0
        return worst


PROBE_ITEM_M = (0.16, 0.12, 0.08)
"""The probe's item (w, h, d), metres: a mid-sized box of the simulated goods."""
PROBE_REPEATS = 9


def probe_heightmap(config):
    """The probe's fixed height map: the station's container a third full in three steps (0.12, 0.06 and
    0 m high, along x), the same at every sample of every run."""
    import numpy as np

    from smartpack.heightmap import HeightMap, grid_shape

    size = config.container.inner_size_m
    heights = np.zeros(grid_shape(size, config.planning.resolution_m), np.float32)
    third = heights.shape[1] // 3
    heights[:, :third], heights[:, third:2 * third] = 0.12, 0.06
    return HeightMap(heights, config.planning.resolution_m, size)


def probe_plan_s(station) -> float:
    """CPU seconds of this thread (``time.thread_time``) for one plan of the station's planner on the probe's
    height map and item (``probe_heightmap``, ``PROBE_ITEM_M``)."""
    from smartpack.domain import Item
    from smartpack.planning import get_planner

    hm, item, plan = probe_heightmap(station.config), Item(*PROBE_ITEM_M), get_planner(station.planner_name)
    t0 = time.thread_time()
    placement = plan(hm, item, station.config.planning, rng=0, goods=station.knowledge)
    cpu_s = time.thread_time() - t0
    if not placement:
        raise RuntimeError(f"the decision probe found no placement: {placement.reason}")
    return cpu_s


class ProbeControl:
    """The decision probe's control: a fresh process beside the server with the same station (config,
    planner, goods) that runs the same plan when asked, and nothing else.

    On this machine the CPU time of one and the same plan moves with the load too (the other processes
    share the cores' caches: 90-190 ms at a load of 6), so the server's figure alone cannot say whether
    the server got slower. Timed in turn with the server's, under the same load, the control's figure
    can: the ratio of the two moves only with what a shift did to the server (its heap, caches, GC)."""

    def __init__(self, seed: int):
        self.proc = subprocess.Popen([sys.executable, __file__, "--probe-control", "--seed", str(seed)], cwd=REPO,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)

    def plan_s(self) -> float:
        self.proc.stdin.write("plan\n")
        self.proc.stdin.flush()
        return float(self.proc.stdout.readline())

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait(timeout=30)


def probe_control_main(args) -> int:
    """The control process: one plan's CPU seconds on stdout per line on stdin, until stdin closes."""
    from smartpack.session import Station
    from smartpack.sources.sim import SimSource
    from smartpack.station import StationConfig

    config = StationConfig()
    station = Station(config, SimSource(config, rng=args.seed), None, rng=args.seed)
    for _ in sys.stdin:
        print(repr(probe_plan_s(station)), flush=True)
    return 0


def decision_probe(station, control: ProbeControl) -> dict:
    """The same plan ``PROBE_REPEATS`` times here and in ``control``, in turn: the median CPU ms of each,
    and the median of the paired ratios (server / control, each pair timed back to back under the same
    load; 1.0: the server plans as fast as a fresh process).

    The journal's ``decision_s`` is wall time on the container as it is: it moves with the fill and with
    the machine's load. The ratio moves only if the server itself got slower at the same work. Run it on
    the station's worker (``Dashboard._run``), where plans run and while the live view pauses.
    """
    own, fresh = [], []
    for _ in range(PROBE_REPEATS):
        own.append(probe_plan_s(station))
        fresh.append(control.plan_s())
    ratios = sorted(a / b for a, b in zip(own, fresh))
    own_ms, fresh_ms = (1000 * sorted(v)[len(v) // 2] for v in (own, fresh))
    return {"probe_cpu_ms": own_ms, "control_cpu_ms": fresh_ms, "probe_ratio": ratios[len(ratios) // 2]}


def fault_schedule(steps: int, seed: int):
    """Every camera fault on both cameras, spread over the run, at least 3 requests apart on a camera (a
    fault lasts one or two; each camera is asked at least once a step)."""
    from smartpack.sources.faults import CAMERAS, FAULT_KINDS, Fault

    rng = random.Random(seed)
    gap = max(3, (steps - 10) // len(FAULT_KINDS))
    faults = []
    for offset, camera in enumerate(CAMERAS):
        kinds = list(FAULT_KINDS)
        rng.shuffle(kinds)
        faults += [Fault(kind, camera, at=5 + offset + j * gap, requests=rng.choice((1, 2)))
                   for j, kind in enumerate(kinds)]
    return faults


class RecorderFaults:
    """Recording faults at chosen steps: the disk fills (a file size limit), the folder turns read-only
    (``chattr +i``, as root), each cleared once a Retry has failed on it."""

    def __init__(self, recorder, at_steps: dict[str, int]):
        self.recorder, self.at_steps = recorder, dict(at_steps)
        self.active: str | None = None
        self.failures = 0
        self.done: list[dict] = []

    def maybe_arm(self, step: int) -> None:
        if self.active is not None:
            return
        for kind, at in list(self.at_steps.items()):
            if step >= at:
                del self.at_steps[kind]
                if kind == "read_only" and (os.geteuid() != 0 or not self._chattr("+i")):
                    self.done.append({"kind": kind, "step": step, "skipped": "needs root and chattr"})
                    continue
                if kind == "disk_full":
                    size = max(p.stat().st_size for p in self.recorder.path.glob("*.db3"))
                    resource.setrlimit(resource.RLIMIT_FSIZE, (size + 4096, resource.RLIM_INFINITY))
                self.active, self.failures = kind, 0
                self.done.append({"kind": kind, "step": step, "failures": 0, "cleared": False})
                return

    def _chattr(self, flag: str) -> bool:
        return subprocess.run(["chattr", flag, str(self.recorder.path)], capture_output=True).returncode == 0

    def failed(self) -> None:
        """A command failed on the active fault; clear it after the second failure (a Retry on it)."""
        if self.active is None:
            return
        self.failures += 1
        self.done[-1]["failures"] = self.failures
        if self.failures >= 2:
            self.clear()

    def clear(self) -> None:
        if self.active == "disk_full":
            resource.setrlimit(resource.RLIMIT_FSIZE, (resource.RLIM_INFINITY, resource.RLIM_INFINITY))
        elif self.active == "read_only":
            self._chattr("-i")
        if self.active is not None:
            self.done[-1]["cleared"] = True
        self.active = None


def choose(rng: random.Random, state, fails: int):
    """The automatic operator's next command (name, args) for ``state``."""
    from smartpack.session import CAMERA_LOST, MISPLACED, NO_PLACEMENT, PLANNED

    if state.phase == MISPLACED:  # the placement check saw it off its proposal: Accept as placed or Re-check
        return ("accept_placement" if rng.random() < 0.5 else "recheck_placement"), (state.step,)
    if state.phase == PLANNED:
        r = rng.random()
        if r < 0.06 and state.placed:
            return "undo", (state.version,)
        if r < 0.12:
            return "skip", (state.version,)
        if r < 0.16:
            return "new_container", (state.version,)
        return "confirm", (state.step,)
    if state.phase == NO_PLACEMENT:
        return ("new_container", (state.version,)) if rng.random() < 0.7 else ("skip", (state.version,))
    if state.phase == CAMERA_LOST or fails < 3:
        return "retry", ()
    return "skip", (state.version,)  # an item that cannot be measured three times in a row


def child_main(args) -> int:
    """The server: station, dashboard and automatic operator; one JSON line per event on stdout."""
    from app.memory import cap_malloc_arenas

    cap_malloc_arenas()  # as ``smartpack serve`` does, before any thread starts
    from app.dashboard import Dashboard
    from smartpack.recording import SessionRecorder, read_journal
    from smartpack.session import PLANNED, PLAYBACK_ENDED, Station
    from smartpack.sources.faults import FaultySource
    from smartpack.sources.sim import SimSource
    from smartpack.station import StationConfig

    def emit(**record) -> None:
        print(json.dumps(record), flush=True)

    config = StationConfig()
    schedule = fault_schedule(args.steps, args.seed) if args.faults else []
    source = FaultySource(SimSource(config, rng=args.seed), schedule, stall_s=0.2)
    recorder = SessionRecorder(args.recordings, args.session, config)
    station = Station(config, source, recorder, rng=args.seed)
    dash = Dashboard(station, port=0)
    emit(port=dash.port, session=str(recorder.path), pid=os.getpid())
    lag = LoopLag(dash.server.get_event_loop())
    control = ProbeControl(args.seed) if args.faults else None  # the long run's decision probe (not the kills')
    t_end = time.monotonic() + 60
    while len(dash.server.get_clients()) < args.clients and time.monotonic() < t_end:
        time.sleep(0.1)
    rec_faults = RecorderFaults(recorder, {"disk_full": args.steps // 3, "read_only": (2 * args.steps) // 3}
                                if args.faults else {})
    rng = random.Random(args.seed)
    t0, cpu0 = time.monotonic(), time.process_time()  # cpu: every thread of the server, on either core
    deadline = t0 + 60 * args.max_minutes
    state = dash.start()
    emit(started=True)
    commands: dict[str, int] = {}
    confirmed = fails = 0
    next_sample, plans_seen, sampled = 0, [0], -1
    stopped = "steps"

    def probe(control: ProbeControl) -> dict:
        figures = dash._run(decision_probe, station, control).result()  # None: it raised, and said so
        if figures is None:
            raise RuntimeError("the decision probe failed (the server's log says why)")
        return figures

    def sample(step: int) -> None:
        records, _ = read_journal(recorder.path / "journal.jsonl")
        plans = [r["decision_s"] for r in records if r["event"] == "plan" and r.get("decision_s") is not None]
        window = sorted(plans[plans_seen[0]:]) or [float("nan")]
        plans_seen[0] = len(plans)
        emit(sample={"step": step, "elapsed_s": time.monotonic() - t0, **proc_sample(),
                     "decision_ms_median": 1000 * window[len(window) // 2], "plans": len(window),
                     "journal_kb": (recorder.path / "journal.jsonl").stat().st_size / 1024,
                     "recordings_mb": sum(p.stat().st_size for p in recorder.path.glob("*.db3")) / 2**20,
                     "clients": len(dash.server.get_clients()), "loop_lag_ms_max": 1000 * lag.take(),
                     **(probe(control) if control else {})})

    while True:
        # Steps here are confirmed steps: a skip is a step of the session too (docs/architecture.md, "Steps").
        if confirmed >= next_sample:
            sample(confirmed)
            sampled = confirmed
            next_sample += args.sample_every
        if confirmed >= args.steps or state.phase == PLAYBACK_ENDED:
            break
        if time.monotonic() > deadline:
            stopped = "time"
            if sampled != confirmed:  # the last figures of a run stopped between samples
                sample(confirmed)
            break
        rec_faults.maybe_arm(confirmed)
        name, cargs = choose(rng, state, fails)
        commands[name] = commands.get(name, 0) + 1
        before = state.step
        result = dash._run(getattr(station, name), *cargs).result()  # the buttons' path: the station's worker
        state = station.state()
        if result is None:  # the command raised (a recording fault): the dashboard said so
            rec_faults.failed()
        fails = fails + 1 if name == "retry" and state.phase != PLANNED else 0
        # A confirm the station took: it left the proposal (the next step, a misplaced item, a lost camera).
        confirmed += name == "confirm" and (state.step > before or state.phase != PLANNED)
    rec_faults.clear()
    if control:
        control.close()
    emit(stopping=True)  # the browsers' connections end here
    dash.stop()
    recorder.close()
    source_faults = [{"kind": i.fault.kind, "camera": i.fault.camera, "request": i.request} for i in source.injected]
    emit(done={"steps": confirmed, "confirmed": confirmed, "commands": commands, "stopped": stopped,
               "elapsed_s": time.monotonic() - t0, "cpu_s": time.process_time() - cpu0,
               "camera_faults": source_faults, "recorder_faults": rec_faults.done, "notice": dash.last_notice})
    return 0


# --- the driver ---------------------------------------------------------------------------------

class Browsers:
    """``n`` websocket clients of the dashboard on ``port``, each reading every update until ``stop``."""

    def __init__(self, port: int, n: int):
        self.port, self.stop = port, threading.Event()
        self.received = [0] * n
        self.ending = threading.Event()
        """Set once the server said it is stopping: connections lost from then on are its end, not a drop."""
        self.drops = [0] * n
        """Connections each client lost while the server ran (not at its end)."""
        self.closes: list[list[str]] = [[] for _ in range(n)]
        """Every lost connection: when (s since the clients started), why (the close frames received and
        sent, or the error), and whether the server was stopping."""
        self.t0 = time.monotonic()
        self.threads = [threading.Thread(target=self._run, args=(k,), daemon=True) for k in range(n)]
        for t in self.threads:
            t.start()

    def _run(self, k: int) -> None:
        import msgspec
        import viser
        import websockets.sync.client
        from websockets.exceptions import ConnectionClosed

        while not self.stop.is_set():
            connected = False
            try:
                with websockets.sync.client.connect(
                        f"ws://127.0.0.1:{self.port}/", origin=f"http://127.0.0.1:{self.port}", open_timeout=10,
                        subprotocols=[f"viser-v{viser.__version__}"], max_size=None, max_queue=None) as ws:
                    ws.send(msgspec.msgpack.encode(CAMERA_HELLO))
                    connected = True
                    while not self.stop.is_set():
                        with contextlib.suppress(TimeoutError):
                            self.received[k] += len(ws.recv(timeout=0.2))
            except (OSError, ConnectionClosed, TimeoutError) as exc:
                if connected:  # a connection lost (not refused: a server that is gone)
                    ending = self.ending.is_set()
                    self.drops[k] += not ending
                    self.closes[k].append(f"{time.monotonic() - self.t0:.1f} s: {close_reason(exc)}"
                                          + (" (server stopping)" if ending else ""))
                self.stop.wait(0.5)

    def close(self) -> None:
        self.stop.set()
        for t in self.threads:
            t.join(timeout=10)


def close_reason(exc: Exception) -> str:
    """What ended a connection: the close frames of a ConnectionClosed, else the error."""
    from websockets.exceptions import ConnectionClosed

    if isinstance(exc, ConnectionClosed):
        rcvd = f"{exc.rcvd.code} {exc.rcvd.reason!r}" if exc.rcvd else "none"
        sent = f"{exc.sent.code} {exc.sent.reason!r}" if exc.sent else "none"
        return f"received {rcvd}, sent {sent}"
    return f"{type(exc).__name__}: {exc}"


def start_child(args, session: str, steps: int, seed: int, faults: bool) -> tuple[subprocess.Popen, dict]:
    cmd = [sys.executable, __file__, "--child", "--steps", str(steps), "--seed", str(seed), "--session", session,
           "--recordings", str(args.recordings), "--clients", str(args.clients),
           "--sample-every", str(args.sample_every), "--max-minutes", str(args.max_minutes)]
    if faults:
        cmd.append("--faults")
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for line in proc.stdout:
        if line.startswith("{"):
            hello = json.loads(line)
            if "port" in hello:
                return proc, hello
    proc.wait(timeout=30)
    raise RuntimeError(f"soak server did not start: {proc.stderr.read()[-2000:]}")


def replay_check(session: str, timeout_s: float = 1800) -> dict:
    """``smartpack replay <session> --check``: its exit code (None: still running after ``timeout_s``) and last line."""
    try:
        proc = subprocess.run([sys.executable, "-m", "smartpack.cli", "replay", session, "--check"], cwd=REPO,
                              capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return {"exit": None, "last_line": f"replay --check did not finish within {timeout_s:g} s"}
    return {"exit": proc.returncode, "last_line": (proc.stdout.strip().splitlines() or [proc.stderr.strip()])[-1]}


def journal_counts(session: str) -> dict:
    from smartpack.recording import read_journal

    records, warnings = read_journal(Path(session) / "journal.jsonl")
    names = [r["event"] for r in records]
    return {"events": len(records), "confirms": names.count("confirm"), "errors": names.count("error"),
            "undos": names.count("undo"), "warnings": warnings, "ended": bool(names) and names[-1] == "session_end"}


def long_run(args) -> dict:
    proc, hello = start_child(args, f"{args.name}-long", args.steps, args.seed, faults=True)
    browsers = Browsers(hello["port"], args.clients)
    samples, done = [], None
    stderr_tail: list[str] = []
    reader = threading.Thread(target=lambda: stderr_tail.extend(proc.stderr), daemon=True)
    reader.start()
    for line in proc.stdout:
        if not line.startswith("{"):
            continue
        record = json.loads(line)
        if "sample" in record:
            samples.append(record["sample"])
            s = record["sample"]
            print(f"step {s['step']:5d}: {s['rss_mb']:.0f} MB, {s['fds']} fds, {s['threads']} threads, "
                  f"decision {s['decision_ms_median']:.1f} ms (probe {s['probe_cpu_ms']:.1f} / control "
                  f"{s['control_cpu_ms']:.1f} ms CPU = {s['probe_ratio']:.2f}), journal {s['journal_kb']:.0f} kB, "
                  f"recordings {s['recordings_mb']:.0f} MB, {s['clients']} clients, "
                  f"loop lag {s['loop_lag_ms_max']:.0f} ms", flush=True)
        elif "stopping" in record:
            browsers.ending.set()
        elif "done" in record:
            done = record["done"]
    code = proc.wait(timeout=120)
    browsers.close()
    reader.join(timeout=30)
    proc.stdout.close()
    proc.stderr.close()
    if done is None:
        raise RuntimeError(f"soak server exited {code} without finishing: {''.join(stderr_tail)[-2000:]}")
    session = hello["session"]
    check = replay_check(session)
    refusals = [line.strip() for line in stderr_tail if "smartpack: refused" in line]
    return {"session": session, "samples": samples, "done": done, "journal": journal_counts(session),
            "replay_check": check,
            "browser_bytes": browsers.received, "browser_reconnects": browsers.drops,
            "browser_closes": browsers.closes, "refusals": refusals,
            "tracebacks": sum("Traceback" in line for line in stderr_tail)}


def kills(args) -> list[dict]:
    rng = random.Random(args.seed + 1)
    out = []
    for k in range(args.kills):
        proc, hello = start_child(args, f"{args.name}-kill{k:02d}", 10_000, args.seed + 100 + k, faults=False)
        browsers = Browsers(hello["port"], args.clients)
        readers = [threading.Thread(target=proc.stderr.read, daemon=True)]  # keep its pipes drained
        readers[0].start()
        for line in proc.stdout:  # the station is up: its first plan made
            if line.startswith('{"started"'):
                break
        readers.append(threading.Thread(target=proc.stdout.read, daemon=True))
        readers[1].start()
        delay = rng.uniform(args.kill_after_s[0], args.kill_after_s[1])
        time.sleep(delay)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        browsers.close()
        for reader in readers:
            reader.join(timeout=30)
        proc.stdout.close()
        proc.stderr.close()
        counts = journal_counts(hello["session"])
        check = replay_check(hello["session"])
        out.append({"session": hello["session"], "killed_after_s": round(delay, 2), **counts,
                    "replay_check_exit": check["exit"], "replay_last_line": check["last_line"]})
        print(f"kill {k + 1}/{args.kills} {delay:.1f} s after the start: {counts['confirms']} confirms journalled, "
              f"replay --check exit {check['exit']}", flush=True)
    return out


def targets(run: dict, kill_runs: list[dict]) -> dict:
    """The issue's targets, as measured (memory and decision time from step 200 on, or the first sample)."""
    samples = run["samples"]
    # step 200 on (the targets); a run that ends at step 200 or before from its second sample (the
    # first precedes the browsers' load), so that the last sample is not compared with itself
    base = next((s for s in samples[:-1] if s["step"] >= 200), samples[min(1, len(samples) - 1)])
    last = samples[-1]
    done, journal = run["done"], run["journal"]
    faults = done["camera_faults"]
    recorder = [f for f in done["recorder_faults"] if "skipped" not in f]
    return {
        "from_step": base["step"], "to_step": last["step"],
        "rss_growth_mb": round(last["rss_mb"] - base["rss_mb"], 1),
        "rss_growth_ok": last["rss_mb"] - base["rss_mb"] <= 50,
        "fds": [base["fds"], last["fds"]], "fds_flat": last["fds"] <= base["fds"] + 2,
        "threads": [base["threads"], last["threads"]], "threads_flat": last["threads"] <= base["threads"] + 1,
        # judged on the probe: the same plan, server / fresh process (``decision_probe``); the journal's
        # median (wall time, this container's fill, this moment's load) is shown beside it
        "decision_ms": [base["decision_ms_median"], last["decision_ms_median"]],
        "probe_cpu_ms": [base["probe_cpu_ms"], last["probe_cpu_ms"]],
        "probe_ratio": [base["probe_ratio"], last["probe_ratio"]],
        "decision_within_10pct": abs(last["probe_ratio"] - base["probe_ratio"]) <= 0.10 * base["probe_ratio"],
        "journal_decision_within_10pct": abs(last["decision_ms_median"] - base["decision_ms_median"])
        <= 0.10 * base["decision_ms_median"],
        "browser_reconnects": run["browser_reconnects"],
        "camera_faults_injected": len(faults),
        "recorder_faults_injected": len(recorder),
        "recorder_faults_cleared": sum(f.get("cleared", False) for f in recorder),
        "confirmed_vs_journalled": [done["confirmed"], journal["confirms"]],
        "no_step_lost": done["confirmed"] == journal["confirms"] == done["steps"],
        "replay_check_ok": run["replay_check"]["exit"] == 0,
        "kills": len(kill_runs), "kills_survived": sum(k["replay_check_exit"] == 0 for k in kill_runs),
    }


def plot(samples: list[dict], path: Path) -> None:
    """Memory, descriptors, threads, the journal's decision time and the decision probe against steps, one
    panel each, with OpenCV (no matplotlib here)."""
    import cv2
    import numpy as np

    panels = [("resident memory (MB)", "rss_mb"), ("open descriptors", "fds"), ("threads", "threads"),
              ("decision median (ms), journal", "decision_ms_median"),
              ("decision probe, server / fresh process", "probe_ratio")]
    w, h, pad = 640, 150, 46
    img = np.full((h * len(panels), w, 3), 255, np.uint8)
    steps = [s["step"] for s in samples]
    x_max = max(max(steps), 1)
    for k, (title, key) in enumerate(panels):
        y0 = k * h
        values = [s.get(key, math.nan) for s in samples]  # a run before the probe has none
        finite = [v for v in values if v == v]
        lo, hi = (min(finite), max(finite)) if finite else (0.0, 1.0)
        lo, hi = (0.0, hi * 1.1 + 1) if key != "rss_mb" else (lo * 0.95, hi * 1.05 + 1)
        cv2.rectangle(img, (pad, y0 + 20), (w - 10, y0 + h - 24), (200, 200, 200), 1)
        pts = [(int(pad + (w - 10 - pad) * st / x_max), int(y0 + h - 24 - (h - 44) * (v - lo) / (hi - lo)))
               for st, v in zip(steps, values) if v == v]
        if len(pts) > 1:
            cv2.polylines(img, [np.array(pts, np.int32)], False, (40, 120, 200), 2, cv2.LINE_AA)
        for p in pts:
            cv2.circle(img, p, 2, (40, 120, 200), -1, cv2.LINE_AA)
        font = cv2.FONT_HERSHEY_SIMPLEX
        cv2.putText(img, title, (pad, y0 + 15), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        digits = 1 if hi < 10 else 0
        cv2.putText(img, f"{hi:.{digits}f}", (2, y0 + 30), font, 0.38, (80, 80, 80), 1, cv2.LINE_AA)
        cv2.putText(img, f"{lo:.{digits}f}", (2, y0 + h - 26), font, 0.38, (80, 80, 80), 1, cv2.LINE_AA)
        cv2.putText(img, f"step {x_max}", (w - 90, y0 + h - 8), font, 0.38, (80, 80, 80), 1, cv2.LINE_AA)
        cv2.putText(img, "0", (pad, y0 + h - 8), font, 0.38, (80, 80, 80), 1, cv2.LINE_AA)
    cv2.imwrite(str(path), img)


def _cell(sample: dict, key: str, fmt: str) -> str:
    value = sample.get(key)
    return "-" if value is None or value != value else format(value, fmt)


def report(result: dict) -> str:
    """A soak's JSON (``main``'s result, this version's or an earlier one's) as the Markdown of
    docs/reliability.md: the samples' table and the run's figures. Missing figures are "-"."""
    run, t = result["long_run"], result["targets"]
    done, journal = run["done"], run["journal"]
    cols = [("step", "step", "d"), ("resident MB", "rss_mb", ".0f"), ("fds", "fds", "d"),
            ("threads", "threads", "d"), ("decision ms (journal median)", "decision_ms_median", ".0f"),
            ("plans", "plans", "d"), ("probe ms CPU", "probe_cpu_ms", ".0f"),
            ("control ms CPU", "control_cpu_ms", ".0f"), ("probe ratio", "probe_ratio", ".2f"),
            ("loop held ms (max)", "loop_lag_ms_max", ".0f"),
            ("journal kB", "journal_kb", ".0f"), ("recordings MB", "recordings_mb", ".0f"), ("clients", "clients", "d")]
    lines = ["| " + " | ".join(c[0] for c in cols) + " |", "|" + "---:|" * len(cols)]
    lines += ["| " + " | ".join(_cell(s, key, fmt) for _, key, fmt in cols) + " |" for s in run["samples"]]
    cpu = done.get("cpu_s")
    closes = run.get("browser_closes")
    lines += [
        "",
        f"- stopped by: {done['stopped']} after {done['steps']} confirmed steps, {done['elapsed_s'] / 60:.1f} min"
        + (f" ({cpu / 60:.1f} CPU min of the server)" if cpu else "") + f"; wall time with the checks and kills "
        f"{result['wall_s'] / 60:.1f} min; operator's commands {done['commands']}",
        f"- camera faults injected and survived: {t['camera_faults_injected']} failed requests; recorder faults "
        f"{t['recorder_faults_injected']} injected, {t['recorder_faults_cleared']} cleared; "
        f"{journal['errors']} `error` events journalled",
        f"- confirmed steps counted / `confirm` events journalled: {done['confirmed']} / {journal['confirms']} "
        f"({'none lost, none twice' if t['no_step_lost'] else 'NOT EQUAL'})",
        f"- `replay --check`: exit {run['replay_check']['exit']}: {run['replay_check']['last_line']}",
        f"- SIGKILLs: {t['kills_survived']} of {t['kills']} sessions passed `replay --check`",
        f"- browsers: connections lost while the server ran {run['browser_reconnects']}"
        + (f" (each close: {closes})" if closes else " (this version counted the server's own stop too)")
        + f"; bytes read {run['browser_bytes']}",
        f"- tracebacks in the server's log: {run['tracebacks']}; refusals logged: {len(run['refusals'])}",
        f"- targets from step {t['from_step']} to {t['to_step']}: memory {t['rss_growth_mb']:+.1f} MB "
        f"({'met' if t['rss_growth_ok'] else 'NOT met'}: at most +50); descriptors {t['fds']}, threads {t['threads']} "
        f"({'flat' if t['fds_flat'] and t['threads_flat'] else 'NOT flat'}); decision time, journal median "
        f"{t['decision_ms'][0]:.0f} -> {t['decision_ms'][1]:.0f} ms"
        + (f", probe ratio {t['probe_ratio'][0]:.2f} -> {t['probe_ratio'][1]:.2f} "
           f"({'within' if t['decision_within_10pct'] else 'NOT within'} 10 %)" if "probe_ratio" in t else
           f" ({'within' if t['decision_within_10pct'] else 'NOT within'} 10 %, no probe in this version)"),
        f"- load average at the end (1, 5, 15 min): {', '.join(f'{v:.1f}' for v in result['machine']['load_avg'])}",
    ]
    return "\n".join(lines)


def parse(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=2000, help="confirmed steps of the long run (default 2000)")
    ap.add_argument("--kills", type=int, default=20, help="servers killed with SIGKILL (default 20)")
    ap.add_argument("--kill-after-s", type=float, nargs=2, default=(0.0, 20.0), metavar=("MIN", "MAX"),
                    help="a kill comes this long after the station started (uniform; default 0 20)")
    ap.add_argument("--clients", type=int, default=2, help="websocket clients connected throughout (default 2)")
    ap.add_argument("--sample-every", type=int, default=100, help="steps between samples (default 100)")
    ap.add_argument("--max-minutes", type=float, default=120.0, help="the long run stops after this (default 120)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--recordings", type=Path, default=None, help="where the sessions go (default: <out>-sessions)")
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "soak",
                    help="writes <out>.json and <out>.png")
    ap.add_argument("--report", type=Path, default=None, metavar="JSON",
                    help="print a soak's JSON as docs/reliability.md's Markdown, and run nothing")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--probe-control", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--faults", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--session", default="soak", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.steps < 1 or args.kills < 0 or args.clients < 0 or args.sample_every < 1:
        ap.error("--steps and --sample-every must be >= 1, --kills and --clients >= 0")
    args.name = args.out.name
    if args.recordings is None:
        args.recordings = args.out.with_name(args.out.name + "-sessions")
    return args


def main(argv=None) -> dict | int:
    args = parse(argv)
    if args.probe_control:
        return probe_control_main(args)
    if args.report is not None:
        try:
            print(report(json.loads(args.report.read_text())))
        except (OSError, ValueError, KeyError) as exc:
            print(f"soak.py: --report {args.report}: not a soak's JSON ({type(exc).__name__}: {exc})", file=sys.stderr)
            return 2
        return 0
    if args.child:
        return child_main(args)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    run = long_run(args)
    kill_runs = kills(args)
    result = {"machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                          "python": platform.python_version(), "load_avg": os.getloadavg()},
              "args": {"steps": args.steps, "kills": args.kills, "clients": args.clients, "seed": args.seed,
                       "sample_every": args.sample_every},
              "wall_s": round(time.monotonic() - t0, 1), "long_run": run, "kills": kill_runs,
              "targets": targets(run, kill_runs)}
    args.out.with_suffix(".json").write_text(json.dumps(result, indent=1))
    plot(run["samples"], args.out.with_suffix(".png"))
    print(json.dumps(result["targets"], indent=1))
    return result


if __name__ == "__main__":
    sys.exit(run_script(main))
