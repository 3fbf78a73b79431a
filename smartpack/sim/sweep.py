"""Paired sweeps: every planner packs the same containers of each workload, in parallel.

One task is one (workload, container): its arrival sequence is drawn once and every planner of
the sweep packs it in the same task, each with a fresh generator from the same seed, so the
operator's error of the k-th placement and the camera's noise of the k-th frame are the same
draws for every planner (``pack_container`` spawns them in a fixed order). A task's seed follows
from the sweep's seed, the workload's name and the container's index only, so a workload's
containers do not change when other workloads, planners or the number of processes change.

``run_tasks`` runs the tasks in this process, in a process pool (one task at a time per
process), or on a Ray cluster (``ray_address``; the optional ``ray`` extra). Results come back in
task order whichever way they ran.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import re
import zlib
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context

import numpy as np

from smartpack.domain import Placement
from smartpack.planning import PLANNERS
from smartpack.planning.smart import SmartParams, plan_smart
from smartpack.sim.assortments import Workload
from smartpack.sim.compare import paired_difference
from smartpack.sim.packing import NOTHING, SENSING, pack_container, station_for
from smartpack.sim.world import SimulatedOperator
from smartpack.station import StationConfig

KNOWLEDGE = ("none", "assortment", "order")  # what the planner is told (pack_container's knowledge=)
VARIANTS = ("literal", "penalty", "blind", *KNOWLEDGE)  # NAME:VARIANT (``blind`` is ``none``)
RAY_HINT = "ray is not installed: pip install -e '.[ray]'"


@dataclass(frozen=True)
class PlannerSpec:
    """``NAME[:VARIANT]`` as bench_plan.py takes it, plus a knowledge override (``smart:order``), and for
    ``smart`` changed weights: ``smart+k=v+k=v[:VARIANT]`` (``SmartParams.changed``)."""

    spec: str
    planner: str
    variant: str = ""
    params: tuple[str, ...] = ()
    """``smart``'s changed ``SmartParams`` fields, each ``"k=v"``."""

    @classmethod
    def parse(cls, spec: str) -> PlannerSpec:
        """Raises ValueError for an unknown planner, variant or weight."""
        if any(c.isspace() for c in spec.strip()):  # the name is the run's JSON key: one spelling only
            raise ValueError(f"planner {spec!r}: no spaces inside a planner's name")
        head, _, variant = spec.strip().partition(":")
        name, *params = re.split(r"\+(?![\d.])", head)  # not a sign: smart+w_top=+1e+3
        if name not in PLANNERS:
            raise ValueError(f"unknown planner {spec!r} (expected one of: {', '.join(PLANNERS)})")
        if variant and variant not in VARIANTS or variant == "penalty" and name != "de":
            raise ValueError(f"unknown planner variant {spec!r} (expected NAME:{', NAME:'.join(VARIANTS)}; "
                             "penalty for de only)")
        if params and name != "smart":
            raise ValueError(f"planner {spec!r}: only smart takes changed weights (smart+k=v)")
        try:
            SmartParams.changed(params)
        except ValueError as exc:
            raise ValueError(f"planner {spec!r}: {exc}") from None
        return cls(spec.strip(), name, variant, tuple(params))

    def plan(self) -> Callable[..., Placement]:
        """The planner function: ``PLANNERS[planner]``, or ``smart`` with the changed weights."""
        if not self.params:
            return PLANNERS[self.planner]
        return functools.partial(plan_smart, params=self.smart_params())

    def smart_params(self) -> SmartParams | None:
        """The ``SmartParams`` this spec packs with (today's defaults with its changes); None for another planner."""
        return SmartParams.changed(self.params) if self.planner == "smart" else None

    def knowledge(self, default: str) -> str:
        """What this planner is told: its variant's knowledge, else the sweep's ``default``."""
        if self.variant == "blind":
            return "none"
        return self.variant if self.variant in KNOWLEDGE else default

    def config(self, config: StationConfig) -> StationConfig:
        """``config`` with this variant's planning settings (``literal``: eq. (1) without walls;
        ``penalty``: DE with the penalty alone)."""
        p = config.planning
        if self.variant == "literal":
            p = dataclasses.replace(p, eq1_walls="none")
        elif self.variant == "penalty":
            p = dataclasses.replace(p, de_constraint="penalty")
        return dataclasses.replace(config, planning=p)


@dataclass(frozen=True)
class Task:
    """One container of one workload, packed by every planner."""

    workload: Workload
    container: int
    planners: tuple[str, ...]
    knowledge: str = "assortment"
    sensing: str = "ideal"
    seed: int = 0
    resolution_m: float = 0.002

    def entropy(self) -> list[int]:
        """The seed of this container: the sweep's seed, the workload's name and the container's index."""
        return [self.seed, zlib.crc32(self.workload.name.encode()), self.container]


def run_task(task: Task) -> dict:
    """Pack the task's container with each planner: ``{"workload", "container", "items", "planners": {spec:
    {"occupancy", "standing_occupancy", "items_placed", "unstable", "decision_ms_median", "decision_cpu_ms_median",
    "closed", "knowledge"}}}``; the decision times in ms, wall and the decision thread's CPU."""
    import cv2

    cv2.setNumThreads(1)  # one core per task: the pool's processes do not compete inside a task
    w = task.workload
    base = station_for(StationConfig(), w.container_size_m, margin_m=w.margin_m)
    base = dataclasses.replace(base, planning=dataclasses.replace(base.planning, resolution_m=task.resolution_m))
    operator = SimulatedOperator(w.error_m, w.error_rad)
    items = w.container_items(np.random.default_rng([*task.entropy(), 0]))
    told = {"none": NOTHING, "assortment": w.knowledge(), "order": "order"}
    out = {}
    for text in task.planners:
        spec = PlannerSpec.parse(text)
        knowledge = spec.knowledge(task.knowledge)
        r = pack_container(items, spec.config(base), spec.plan(), operator=operator, sensing=w.sensing(task.sensing),
                           rng=np.random.default_rng([*task.entropy(), 1]), seq=f"{w.name}/{task.container}",
                           knowledge=told[knowledge])
        out[spec.spec] = {"occupancy": r.occupancy, "standing_occupancy": r.standing_occupancy,
                          "items_placed": r.items_placed, "unstable": r.unstable,
                          "decision_ms_median": float(np.median(r.decision_s) * 1e3) if r.decision_s else math.nan,
                          "decision_cpu_ms_median": float(np.median(r.decision_cpu_s) * 1e3) if r.decision_cpu_s
                          else math.nan,
                          "closed": r.closed_reason, "knowledge": knowledge}
    return {"workload": w.name, "container": task.container, "items": len(items), "sensing": w.sensing(task.sensing),
            "planners": out}


def _quiet_worker() -> None:
    """Pool initializer: one thread per process for the numeric libraries."""
    for key in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(key, "1")


def default_jobs() -> int:
    """Every core this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover (not Linux)
        return os.cpu_count() or 1


def run_tasks(tasks: Sequence[Task], jobs: int | None = None, ray_address: str | None = None,
              on_result: Callable[[dict], None] | None = None) -> list[dict]:
    """Every task's ``run_task`` result, in task order.

    Raises RuntimeError (one line) when Ray is wanted but not installed or its cluster cannot be reached.

    Args:
        jobs: processes of the local pool; 1 runs in this process; default every core.
        ray_address: run on this Ray cluster instead (``"auto"``: the one this machine belongs
            to); a Ray session already initialised in this process is used as it is.
        on_result: called with each result as it arrives (progress), in completion order.
    """
    tasks = list(tasks)
    for t in tasks:
        if t.sensing not in SENSING:
            raise ValueError(f"sensing must be one of {', '.join(SENSING)}, got {t.sensing!r}")
        if t.knowledge not in KNOWLEDGE:
            raise ValueError(f"knowledge must be one of {', '.join(KNOWLEDGE)}, got {t.knowledge!r}")
        for p in t.planners:
            PlannerSpec.parse(p)
    if ray_address is not None:
        return _run_on_ray(tasks, ray_address, on_result)
    return map_in_processes(run_task, tasks, jobs, on_result)


def map_in_processes(fn: Callable, items: Sequence, jobs: int | None = None,
                     on_result: Callable | None = None, initializer: Callable = _quiet_worker) -> list:
    """``[fn(item) for item in items]``, in ``items``' order, on a pool of spawned processes.

    Args:
        fn: a module-level function (the pool pickles it by name), or a ``functools.partial`` of one.
        jobs: processes; 1 (or a single item) runs in this process; default every core.
        on_result: called with each result as it arrives (progress), in completion order.
        initializer: run once in each worker (default: one thread for the numeric libraries).
    """
    items = list(items)
    jobs = default_jobs() if jobs is None else jobs
    if jobs < 1:
        raise ValueError(f"jobs must be at least 1, got {jobs}")
    results: list = [None] * len(items)
    if jobs == 1 or len(items) <= 1:
        for i, item in enumerate(items):
            results[i] = fn(item)
            if on_result:
                on_result(results[i])
        return results
    from concurrent.futures import as_completed

    with ProcessPoolExecutor(min(jobs, len(items)), mp_context=get_context("spawn"),
                             initializer=initializer) as pool:
        futures = {pool.submit(fn, item): i for i, item in enumerate(items)}
        for f in as_completed(futures):
            results[futures[f]] = f.result()
            if on_result:
                on_result(results[futures[f]])
    return results


def _resolved(address: str) -> str:
    """``auto`` as Ray resolves it (``RAY_ADDRESS``, else the last ``ray start`` on this machine), or ``address``."""
    if address != "auto":
        return address
    try:
        from ray._private.services import canonicalize_bootstrap_address
    except ImportError:  # a private helper: where it moves, Ray alone decides
        return address
    try:
        return canonicalize_bootstrap_address(address) or address
    except Exception:  # whatever it raises, ray.init says it better
        return address


def _check_reachable(address: str, given: str, timeout_s: float = 5.0) -> None:
    """Raises RuntimeError when ``host:port`` (or ``ray://host:port``) takes no connection: ``ray.init``
    would retry for minutes (also for ``auto`` when the last ``ray start`` here has stopped)."""
    import socket

    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit() or not host:
        return
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
    except OSError as exc:
        where = repr(given) if given == address else f"{given!r} ({address})"
        raise RuntimeError(f"cannot reach the Ray cluster at {where}: {exc}") from None


def _run_on_ray(tasks: list[Task], address: str, on_result) -> list[dict]:
    try:
        import ray
    except ImportError:
        raise RuntimeError(RAY_HINT) from None
    if not ray.is_initialized():
        _check_reachable(_resolved(address), address)
        try:
            ray.init(address=address, log_to_driver=False)
        except (ConnectionError, ValueError, RuntimeError) as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise RuntimeError(f"cannot reach the Ray cluster at {address!r}: {first}") from None
    remote = ray.remote(num_cpus=1)(run_task)
    refs = [remote.remote(t) for t in tasks]
    index = {ref: i for i, ref in enumerate(refs)}
    results: list[dict | None] = [None] * len(tasks)
    pending = list(refs)
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        for ref in done:
            results[index[ref]] = ray.get(ref)
            if on_result:
                on_result(results[index[ref]])
    return results  # type: ignore[return-value]


def _median_of(values) -> float:
    """Median of the values that are not nan; nan, without ``np.nanmedian``'s warning, when none is (a planner
    that decided nothing, or results stored before the field existed)."""
    v = [x for x in values if not math.isnan(x)]
    return float(np.median(v)) if v else math.nan


def summarise(results: Sequence[dict], baseline: str, measure: str = "occupancy") -> dict:
    """Per workload (in first-seen order), per planner: occupancy mean / std and the paired difference to
    ``baseline`` over the workload's containers (``diff_mean``, ``diff_low``, ``diff_high``: 95% t-interval),
    of each container's ``measure`` (``"occupancy"``, or ``"standing_occupancy"``)."""
    by_workload: dict[str, list[dict]] = {}
    for r in results:
        by_workload.setdefault(r["workload"], []).append(r)
    out = {}
    for name, rows in by_workload.items():
        rows = sorted(rows, key=lambda r: r["container"])
        planners = list(rows[0]["planners"])
        base = [r["planners"][baseline][measure] for r in rows]
        per = {}
        for p in planners:
            occ = [r["planners"][p][measure] for r in rows]
            d = paired_difference(occ, base)
            per[p] = {"occupancy_mean": float(np.mean(occ)), "occupancy_std": float(np.std(occ, ddof=1))
                      if len(occ) > 1 else math.nan, "diff_mean": d.mean, "diff_low": d.low, "diff_high": d.high,
                      "items_placed_mean": float(np.mean([r["planners"][p]["items_placed"] for r in rows])),
                      "decision_ms_median": _median_of(r["planners"][p]["decision_ms_median"] for r in rows),
                      "decision_cpu_ms_median": _median_of(r["planners"][p].get("decision_cpu_ms_median", math.nan)
                                                           for r in rows),
                      "unstable": int(sum(r["planners"][p]["unstable"] for r in rows)),
                      # NaN for a stored run without standing_occupancy
                      "standing_mean": float(np.mean([r["planners"][p].get("standing_occupancy", math.nan)
                                                      for r in rows])),
                      "knowledge": rows[0]["planners"][p]["knowledge"],
                      "occupancy_per_container": occ}
        out[name] = {"containers": len(rows), "sensing": rows[0].get("sensing", ""), "planners": per}
    return out
